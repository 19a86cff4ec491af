"""Every render path against its brute-force reference (issue 17): global and worst-16x16-block relative RMSE.

A procedural face (2 mm triangles, 128^2 maps with texel-scale albedo detail and a tilted-normal patch)
under one key light that casts the nose's and the chin's shadows, rendered at 128^2 with the picture
settings (spp 4, adaptive 16 at edge pixels, the irradiance texture at 256^2), against
:func:`faceskin.experiments.convergence.reference_options` (spp 16 everywhere, eps / 4, irradiance 512^2).
Bounds: the issue's 1 % / 3 %, or twice the figure measured here where the small scene's differs (each
test says which). ``benchmarks/convergence.py`` gives the 512^2 and 1024^2 figures.
"""

import numpy as np
import pytest

from faceskin.experiments.convergence import convergence_case, image_errors
from faceskin.model.brdf import BRDFBasis
from faceskin.model.skin import SkinModel
from faceskin.render.cameras import default_camera, light_from_text
from faceskin.render.renderer import Renderer, RenderOptions, edge_pixels

SIZE = 128
# (global, worst block) bounds per path. Measured here: none 0.007 % / 0.018 %, brdf 0.06 % / 0.13 %, texture
# 0.35 % / 0.97 % (0.50 % / 1.58 % with point-sampled irradiance texels), texture with the narrow Gaussians gathered
# at the samples (gather_sigma_texels 1.5) 0.36 % / 0.85 %: the bounds, >= 2x. Hierarchical 0.98 % / 3.12 %
# (1.10 % / 3.24 % with the near field over the surfels, 1.20 % / 3.52 % point-sampled): the 1 mm surfels of this
# coarse scene, 2x measured (the 512^2 head: 0.51 % / 2.70 %, benchmarks/convergence.py).
BOUNDS = {"none": (0.01, 0.03), "brdf": (0.01, 0.03), "texture": (0.01, 0.03), "texture-gather": (0.01, 0.03),
          "hierarchical": (0.02, 0.063)}


@pytest.fixture(scope="module")
def scene():
    from faceskin.synth.face import procedural_face

    mesh, _ = procedural_face(resolution_mm=2.0, seed=0, max_faces=20000)
    size = 128
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:size, 0:size] / size
    albedo = np.stack([0.55 + 0.1 * np.sin(40 * xx), 0.40 + 0.1 * np.cos(33 * yy), 0.33 + 0 * xx], -1)
    albedo = np.clip(albedo + 0.02 * rng.standard_normal((size, size, 3)), 0.05, 0.9).astype(np.float32)
    normal = np.zeros((size, size, 3), np.float32)  # empty map: smooth normals
    basis = BRDFBasis(np.full((1458000, 1), 0.05, np.float32), ("flat",))
    model = SkinModel(mesh=mesh, albedo=albedo, translucency=np.full((size, size, 3), [3.0, 1.5, 0.8], np.float32),
                      normal=normal, coeffs=np.full((size, size, 1), 1.0, np.float32), basis=basis, eta=1.3)
    return model, default_camera(model, SIZE), [light_from_text("250,200,650")]


@pytest.mark.parametrize("mode", ["none", "brdf", "texture", "texture-gather", "hierarchical"])
def test_render_path_agrees_with_its_brute_force_reference(scene, mode):
    model, cam, lights = scene
    opts = RenderOptions(subsurface=mode.split("-")[0], spp=4, adaptive_spp=16, irradiance_size=256,
                         gather_sigma_texels=1.5 if mode.endswith("gather") else 0.0,
                         near_sub_texels=mode == "hierarchical", near_core=mode == "hierarchical")
    err, _, _ = convergence_case(model, cam, lights, opts)
    g, b = BOUNDS[mode]
    assert err.n_blocks > 20
    assert err.global_rmse <= g and err.worst_block <= b, (mode, err)


def test_one_pass_at_spp_4_misses_the_block_bound_that_the_adaptive_pass_meets(scene):
    """The check can fail: without the edge pass the silhouettes and shadow edges break the block bound."""
    model, cam, lights = scene
    err, _, _ = convergence_case(model, cam, lights, RenderOptions(subsurface="brdf", spp=4))
    assert err.worst_block > 0.03, err


def test_texture_path_draws_shadow_edges_finer_than_its_irradiance_texels(scene):
    """Irradiance texels (64^2: ~2 px) coarser than the pixels: the sharp Gaussians at the samples keep the bound.

    Measured: 2.11 % / 4.07 % with the sharp split, 3.97 % / 11.5 % without (every Gaussian on the texture).
    """
    from dataclasses import replace

    model, cam, lights = scene
    opts = RenderOptions(subsurface="texture", spp=4, adaptive_spp=16, irradiance_size=64)
    err, _, _ = convergence_case(model, cam, lights, opts)
    assert err.global_rmse <= 0.042 and err.worst_block <= 0.081, err
    err, _, _ = convergence_case(model, cam, lights, replace(opts, sharp_sigma_texels=0.0))
    assert err.worst_block > 0.081, err


def test_image_errors_of_a_known_difference():
    ref = np.ones((32, 32, 3))
    img = ref.copy()
    img[:16, :16] *= 1.1  # one block 10 % off: global sqrt(1/4) * 10 %
    e = image_errors(img, ref, np.ones((32, 32)))
    assert e.global_rmse == pytest.approx(0.05) and e.worst_block == pytest.approx(0.1) and e.worst_at == (0, 0)
    assert e.n_blocks == 4


def test_edge_pixels_marks_silhouettes_and_steps_only():
    rad = np.ones((8, 8, 3))
    cov = np.ones((8, 8))
    assert not edge_pixels(rad, cov).any()
    rad[:, 4:] = 0.5  # a shadow edge between columns 3 and 4
    m = edge_pixels(rad, cov)
    assert m[:, 2:6].all() and not m[:, :2].any() and not m[:, 6:].any()


def test_a_fresh_renderers_dome_path_includes_the_sharp_gaussians(scene):
    """``shade_radiance`` first on a fresh renderer (the virtual dome's order) equals ``shade_views``."""
    model, cam, lights = scene
    opts = RenderOptions(subsurface="texture", irradiance_size=64)
    ren = Renderer(model, opts)
    got = ren.shade_radiance([ren.view(cam)], lights)[0]
    assert ren._reuses_irradiance()  # the scene has sharp Gaussians at 64^2 irradiance
    other = Renderer(model, opts)
    want = other.shade_views([other.view(cam)], lights)[0].radiance
    assert got.tobytes() == want.tobytes()


def test_a_texels_irradiance_is_its_area_mean(scene):
    """``irradiance_supersampling``: each texel's ``E_t`` is the area-weighted mean of its sub-texels' values.

    Equal to the centre's value where the light is smooth across the texel (the lit interior, to the
    curvature: 1 %), fractional where a shadow edge cuts it (the centre's value is lit or not).
    """
    model, _, lights = scene
    from faceskin.render.renderer import emitter_samples

    point = Renderer(model, RenderOptions(subsurface="texture", irradiance_size=64, irradiance_supersampling=1))
    mean = Renderer(model, RenderOptions(subsurface="texture", irradiance_size=64, irradiance_supersampling=4))
    em = emitter_samples(lights, point.options)
    e1, e4 = point.transmitted_irradiance(em)[:, 0], mean.transmitted_irradiance(em)[:, 0]
    sub = mean.irradiance_points()["sub"]
    assert np.allclose(np.bincount(sub["parent"], weights=sub["weight"], minlength=e1.size)[e4 > 0], 1.0)
    lit = e1 > 0.2 * e1.max()
    assert np.median(np.abs(e4[lit] / e1[lit] - 1.0)) < 0.01
    edge = (e1 == 0) & (e4 > 0.02 * e1.max())  # centre in shadow, part of the texel lit
    assert edge.sum() > 10, edge.sum()


@pytest.mark.parametrize("sharp", [0.5, 0.0])
def test_the_adaptive_pass_reuses_the_first_pass_irradiance_bit_for_bit(scene, sharp):
    """``render`` with ``adaptive_spp`` equals its two passes made by hand (each tracing and blurring ``E_t``)."""
    model, cam, lights = scene
    opts = RenderOptions(subsurface="texture", spp=4, adaptive_spp=16, irradiance_size=64, sharp_sigma_texels=sharp)
    got = Renderer(model, opts).render(cam, lights).radiance
    ren = Renderer(model, opts)
    first = ren._render_once(cam, lights)
    mask = edge_pixels(first.radiance, first.coverage, threshold=opts.adaptive_threshold)
    fine = ren.shade(ren.view(cam, spp=16, pixels=mask), lights)
    want = first.radiance.copy()
    want[mask] = fine.radiance[mask]
    assert mask.any() and ren._source_memo is None
    assert got.tobytes() == want.tobytes()


def test_supersampling_none_takes_sub_texels_only_where_a_texel_spans_more_than_a_pixel(scene):
    """``irradiance_supersampling=None``: 2x2 sub-texels where an irradiance texel is larger than a pixel of the
    finest view made, none where it is smaller (that render equals ``irradiance_supersampling=1``'s bit for bit),
    and 2x2 before any view."""
    model, _, lights = scene
    opts = RenderOptions(subsurface="texture", irradiance_size=64, irradiance_supersampling=None)
    probe = Renderer(model, opts)
    texel_mm = float(np.median(np.sqrt(probe.irradiance_points()["surfels"].area)))
    assert probe.irradiance_points()["supersampling"] == 2  # no view yet
    cam = default_camera(model, 256)
    pixel_mm = float(np.linalg.norm(cam.center - probe.caster.shift)) / cam.K[0, 0]
    # a texel spanning 0.5 px (a small image) and 2 px (a large one): default_camera's focal length is ~ its size
    small, large = (default_camera(model, max(8, int(round(256 * pixel_mm / texel_mm * r)))) for r in (0.5, 2.0))
    for camera, want in ((small, 1), (large, 2)):
        ren = Renderer(model, opts)
        got = ren.render(camera, lights).radiance
        assert ren.irradiance_points()["supersampling"] == want
        if want == 1:
            ref = Renderer(model, RenderOptions(subsurface="texture", irradiance_size=64, irradiance_supersampling=1))
            assert got.tobytes() == ref.render(camera, lights).radiance.tobytes()
