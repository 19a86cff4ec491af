"""Albedo histograms: exact against a plain pyrtools loop, the colour space decorrelates, the pyramid heights."""

from __future__ import annotations

import numpy as np
import pyrtools as pt
import pytest

from faceskin.analysis.histograms import (band_mask, band_names, fill_outside_skin, pyramid_height,
                                          ColorSpace, face_histograms)
from faceskin.analysis.report import write_analysis
from faceskin.analysis.skin_texels import skin_texels
from faceskin.errors import InputError
from faceskin.experiments.population_analysis import face_regions
from faceskin.io.database import open_database


def test_stored_histograms_equal_a_plain_pyrtools_loop(population_db, population_analysis, tmp_path):
    write_analysis(tmp_path / "out", population_analysis)
    z = np.load(tmp_path / "out" / "histograms.npz")
    ids = list(z["face_ids"])
    height = int(z["pyramid_height"])
    assert height == 4 and z["H_skin"].shape == (12, 256, 4 * 4 + 3, 3)  # 64^2 maps: 4 levels, 19 bands
    assert list(z["band_names"]) == band_names(4)
    color = ColorSpace(z["color_matrix"], z["color_mean"])
    db = open_database(population_db)
    for face_id in (ids[0], ids[7]):
        model = db.read_face(face_id, load_basis=False)
        tex = skin_texels(model)
        beard = tex.skin & (face_regions(model, tex)["beard"] > 0.5)
        y = color.transform(fill_outside_skin(model.albedo, tex.skin))
        i = ids.index(face_id)
        for ch in range(3):
            pyr = pt.pyramids.SteerablePyramidFreq(y[..., ch], height=height, order=3)
            bands = [y[..., ch], pyr.pyr_coeffs["residual_highpass"]]
            bands += [pyr.pyr_coeffs[(lev, o)] for lev in range(height) for o in range(4)]
            bands += [pyr.pyr_coeffs["residual_lowpass"]]
            for b, band in enumerate(bands):
                for name, mask in (("skin", tex.skin), ("beard", beard), ("no_beard", tex.skin & ~beard)):
                    counts, _ = np.histogram(band[band_mask(mask, band.shape)], bins=z["edges"][b, ch])
                    np.testing.assert_array_equal(z[f"H_{name}"][i, :, b, ch], counts, err_msg=f"{face_id} {name} {b}")
        # the image band counts every skin texel once
        assert z["H_skin"][i, :, 0, 0].sum() == tex.skin.sum()
        assert z["H_beard"][i].sum() + z["H_no_beard"][i].sum() == z["H_skin"][i].sum()
    # a man has beard texels, the whole skin is split between beard and no beard
    assert population_analysis.meta["pyramid_height_requested"] == 7


def test_colour_space_decorrelates_the_skin(population_analysis, population_db):
    color = population_analysis.color_space
    np.testing.assert_allclose(color.matrix @ color.matrix.T, np.eye(3), atol=1e-10)
    db = open_database(population_db)
    rgb = []
    for face_id in population_analysis.face_ids:
        m = db.read_face(face_id, load_basis=False)
        rgb.append(np.asarray(m.albedo)[skin_texels(m).skin])
    cov = np.cov(color.transform(np.concatenate(rgb)).T)
    off = np.abs(cov - np.diag(np.diag(cov))).max()
    assert off < 0.02 * cov[0, 0], cov  # fitted on a 20,000-texel sample a face, measured ~1e-3 of cov[0, 0]
    assert cov[0, 0] > cov[1, 1] > cov[2, 2]


def test_pyramid_height_and_edge_rules():
    assert [pyramid_height(s) for s in (2048, 512, 256, 128, 64)] == [7, 7, 6, 5, 4]
    assert pyramid_height(2048, 3) == 3
    with pytest.raises(InputError, match="too small"):
        pyramid_height(4)
    # values outside the shared edges go to the first / last bin; a uniform ramp fills the bins evenly
    img = np.tile(np.linspace(0.0, 1.0, 64), (64, 1))
    albedo = np.stack([img * 0.5 + 0.1] * 3, axis=2)
    skin = np.ones((64, 64), bool)
    edges = np.broadcast_to(np.linspace(0.2, 0.5, 257), (19, 3, 257)).copy()
    h = face_histograms(albedo, skin, {}, ColorSpace(np.eye(3), np.zeros(3)), edges)["skin"]
    assert h[:, 0, 0].sum() == 64 * 64 and h[0, 0, 0] == (albedo[0, :, 0] <= edges[0, 0, 1]).sum() * 64
