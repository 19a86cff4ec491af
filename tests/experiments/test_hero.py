"""The demo's opening pictures (faceskin.experiments.hero), at a tiny size."""

import shutil

import imageio.v3 as iio
import numpy as np
import pytest

from faceskin.experiments.demo import HEAD_DIR, HEAD_SCALE_MM
from faceskin.experiments.hero import HeroConfig, hero_html, hero_pictures
from faceskin.render.cameras import light_from_text

pytestmark = pytest.mark.skipif(not (HEAD_DIR / "LeePerrySmith_converted.obj").is_file(),
                                reason="the head scan of ../shared/refdata is missing")


@pytest.fixture(scope="module")
def hero(tmp_path_factory):
    out = tmp_path_factory.mktemp("hero")
    cfg = HeroConfig(map_size=128, render_size=96, irradiance_size=128, env_samples=8, disk_samples=2, spp=1,
                     adaptive_spp=None, viewer_map_size=64, viewer_size=96)
    return out, cfg, hero_pictures(out, HEAD_DIR, head_scale_mm=HEAD_SCALE_MM, config=cfg,
                                   key_light=light_from_text("250,200,650"))


def test_every_picture_is_written_and_shows_the_face(hero):
    out, cfg, res = hero
    for key in ("studio", "environment", "key"):
        img = iio.imread(res["paths"][key])
        assert img.shape == (cfg.render_size, cfg.render_size, 3)
        lit = img.sum(axis=2) > 30
        assert 0.2 < lit.mean() < 0.95  # the face fills the frame, the background stays black
    comp = iio.imread(res["paths"]["components"])
    assert comp.shape == (cfg.render_size, 4 * cfg.render_size, 3)
    page = hero_html(res, out, cfg)
    assert "hero_studio.png" in page and "hero_environment.png" in page and "hero_components.png" in page


def test_components_share_one_exposure_and_add_up(hero):
    """Full = surface + subsurface, in the same exposure: the panels' linear values add (8-bit codes, sRGB)."""
    from faceskin.model.color import srgb_decode

    _, cfg, res = hero
    comp = srgb_decode(iio.imread(res["paths"]["components"]).astype(np.float64) / 255.0)
    w = cfg.render_size
    full, surface, subsurface = comp[:, :w], comp[:, w:2 * w], comp[:, 2 * w:3 * w]
    unclipped = full.max(axis=2) < 0.95
    err = np.abs(full - surface - subsurface)[unclipped]
    assert np.percentile(err, 99) < 0.02  # 8-bit quantisation of three images
    assert subsurface[unclipped].mean() > 2 * surface[unclipped].mean()  # skin: mostly subsurface light


@pytest.mark.skipif(shutil.which("chromium") is None, reason="Debian's chromium is not installed (make chromium)")
def test_threejs_frame_of_the_same_head(hero):
    _, cfg, res = hero
    img = iio.imread(res["paths"]["threejs"])
    assert img.shape[:2] == (cfg.viewer_size, cfg.viewer_size)
    studio = iio.imread(res["paths"]["studio"])
    # the same camera framing (scaled): the lit silhouettes overlap
    a, b = img[..., :3].sum(axis=2) > 30, studio.sum(axis=2) > 30
    assert (a & b).sum() / (a | b).sum() > 0.8
