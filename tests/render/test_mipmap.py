"""Mip-mapped map lookups (faceskin.render.mipmap): the chain, the level of detail, the renderer's use of them.

Figures measured at the seeds here (``benchmarks/README.md``, "Mip-mapped maps", for the full-size ones);
tolerances about twice those.
"""

import numpy as np
import pytest
from scipy import ndimage

from faceskin.model.brdf import BRDFBasis
from faceskin.model.calibration import Camera, Light
from faceskin.model.skin import SkinModel
from faceskin.model.texture import sample_bilinear
from faceskin.render.mipmap import LOD_BIAS, build_mipmap
from faceskin.render.renderer import Renderer, RenderOptions
from faceskin.rig.dome import look_at


def test_chain_levels_are_area_means():
    """Sizes halve (rounded up) to 1 x 1; a power-of-two level is the 2 x 2 means; every level keeps the mean."""
    rng = np.random.default_rng(0)
    for n in (64, 37):
        tex = rng.random((n, n, 3)).astype(np.float32)
        mip = build_mipmap(tex)
        sizes = [int(s) for s in mip.levels[:, 2]]
        assert sizes[0] == n and sizes[-1] == 1
        assert all(b == (a + 1) // 2 for a, b in zip(sizes, sizes[1:]))
        np.testing.assert_array_equal(mip.atlas[:n, :n], tex)
        for r, c, s in mip.levels:
            np.testing.assert_allclose(mip.atlas[r:r + s, c:c + s].mean(axis=(0, 1)), tex.mean(axis=(0, 1)),
                                       rtol=1e-5)
    tex = rng.random((64, 64, 3)).astype(np.float32)
    r, c, s = build_mipmap(tex).levels[1]
    np.testing.assert_allclose(build_mipmap(tex).atlas[r:r + s, c:c + s],
                               tex.reshape(32, 2, 32, 2, 3).mean(axis=(1, 3)), rtol=1e-6)


def test_level_zero_below_a_texel_is_the_bilinear_lookup():
    """A footprint of at most one texel (the magnified case) reads level 0 alone: sample_bilinear bit for bit."""
    rng = np.random.default_rng(1)
    tex = rng.random((32, 32)).astype(np.float32)
    uv = rng.random((500, 2))
    fp = rng.uniform(0.0, 2.0 ** -LOD_BIAS / 32, 500)
    np.testing.assert_array_equal(build_mipmap(tex).lookup(uv, fp), sample_bilinear(tex, uv))
    np.testing.assert_array_equal(build_mipmap(tex, levels=1).lookup(uv, np.full(500, 0.5)), sample_bilinear(tex, uv))


def test_trilinear_lookup_approximates_the_footprints_box_mean():
    """White noise seen through an 8-texel footprint: the trilinear lookup is near the 8 x 8 box mean, the point
    lookup is not. Measured: RMS error 0.091 (trilinear) against 0.48 (bilinear) of a unit-variance map."""
    rng = np.random.default_rng(2)
    n, k = 256, 8
    tex = rng.standard_normal((n, n)).astype(np.float32)
    rows, cols = rng.integers(8, n - 16, 400), rng.integers(8, n - 16, 400)
    box = ndimage.uniform_filter(tex.astype(np.float64), k, mode="nearest")
    uv = np.stack([(cols + 0.0) / n, (rows + 0.0) / n], axis=1)  # box centred at a texel corner, k even
    want = box[rows, cols]  # uniform_filter's even window covers [i - k/2, i + k/2 - 1]
    got = build_mipmap(tex).lookup(uv, np.full(400, k / n))
    point = sample_bilinear(tex, uv)
    err_mip, err_point = np.sqrt(np.mean((got - want) ** 2)), np.sqrt(np.mean((point - want) ** 2))
    assert err_mip < 0.18, err_mip
    assert err_point > 0.24, err_point


def _camera(eye, target, size, fov_deg):
    r, t = look_at(np.asarray(eye, float), np.asarray(target, float))
    f = size / 2 / np.tan(np.radians(fov_deg / 2))
    return Camera(K=[[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], R=r, t=t, width=size, height=size)


@pytest.fixture(scope="module")
def face():
    from faceskin.synth.face import procedural_face

    mesh, lm = procedural_face(resolution_mm=2.0, seed=0, max_faces=20000)
    target = lm.nose_tip - np.array([0.0, 0.0, 50.0])
    light = Light(position=target + np.array([350.0, 220.0, 450.0]), intensity=[3e5, 2.5e5, 2e5])
    return mesh, target, light


def _model(mesh, size, seed=0):
    """Per-texel noise in every map: detail at the texel scale (the worst case for point sampling)."""
    rng = np.random.default_rng(seed)
    albedo = np.clip(0.45 + 0.2 * rng.standard_normal((size, size, 3)), 0.05, 0.95).astype(np.float32)
    normal = np.array([0.0, 0.0, 1.0]) + 0.4 * rng.standard_normal((size, size, 3))
    normal = (normal / np.linalg.norm(normal, axis=2, keepdims=True)).astype(np.float32)
    basis = BRDFBasis(rng.uniform(0.0, 1.0, (1458000, 2)).astype(np.float32), ("a", "b"))
    coeffs = rng.uniform(0.0, 0.6, (size, size, 2)).astype(np.float32)
    tr = rng.uniform(0.5, 1.5, (size, size, 3)).astype(np.float32)
    return SkinModel(mesh=mesh, albedo=albedo, translucency=tr, normal=normal, coeffs=coeffs, basis=basis, eta=1.3)


def _rel_rmse(a, b, mask):
    a, b = np.asarray(a, np.float64)[mask], np.asarray(b, np.float64)[mask]
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def test_minified_maps_alias_less(face):
    """512^2 maps of per-texel noise at 64^2 (several texels a pixel), spp 1, against 8 x 8 spp without mips.

    Measured relative RMSE of the radiance over skin pixels: 0.380 without mip-mapping, 0.126 with it (a third).
    """
    mesh, target, light = face
    model = _model(mesh, 512)
    cam = _camera(target + np.array([70.0, 30.0, 500.0]), target, 64, 28)
    ref = Renderer(model, RenderOptions(subsurface="brdf", spp=64, mipmap=False)).render(cam, [light])
    skin = ndimage.binary_erosion(ref.coverage >= 1.0, iterations=1)
    assert skin.sum() > 1000
    plain = Renderer(model, RenderOptions(subsurface="brdf", spp=1, mipmap=False)).render(cam, [light])
    mip = Renderer(model, RenderOptions(subsurface="brdf", spp=1)).render(cam, [light])
    before, after = _rel_rmse(plain.radiance, ref.radiance, skin), _rel_rmse(mip.radiance, ref.radiance, skin)
    assert after < 0.67 * before, (before, after)
    assert after < 0.25, after


def test_magnified_maps_read_level_zero(face):
    """32^2 maps at 128^2 (a texel about 6 pixels wide): every sample reads level 0, silhouettes included (the
    footprint's minor axis), and the render is the one without mip chains bit for bit. Measured: lambda median
    -2.65, 99th percentile -2.23."""
    mesh, target, light = face
    model = _model(mesh, 32)
    cam = _camera(target + np.array([70.0, 30.0, 500.0]), target, 128, 28)
    ren = Renderer(model, RenderOptions(subsurface="brdf", spp=1))
    lam = np.log2(ren.view(cam).footprint * 32) + LOD_BIAS
    assert np.all(lam <= 0.0), lam.max()
    got = ren.render(cam, [light])
    want = Renderer(model, RenderOptions(subsurface="brdf", spp=1, mipmap=False)).render(cam, [light])
    np.testing.assert_array_equal(got.radiance, want.radiance)


def test_footprint_is_the_uv_step_to_the_neighbouring_pixels(face):
    """The ray-differential footprint against the minor singular value of the uv differences to the
    neighbouring pixels' hits (same mesh, smooth surface). Measured: median ratio 0.9996 (10-90 %: 0.965-1.031).
    Filtered normals stay unit."""
    mesh, target, _ = face
    model = _model(mesh, 512)
    cam = _camera(target + np.array([70.0, 30.0, 500.0]), target, 64, 28)
    view = Renderer(model, RenderOptions(subsurface="brdf", spp=1)).view(cam)
    h, w = cam.height, cam.width
    uv = np.full((h * w, 2), np.nan)
    uv[view.pixel] = view.uv
    fp = np.full(h * w, np.nan)
    fp[view.pixel] = view.footprint
    uv, fp = uv.reshape(h, w, 2), fp.reshape(h, w)
    jac = np.stack([uv[:-1, 1:] - uv[:-1, :-1], uv[1:, :-1] - uv[:-1, :-1]], axis=-1)  # (h-1, w-1, 2, 2)
    ok = np.isfinite(jac).all(axis=(2, 3)) & np.isfinite(fp[:-1, :-1])
    minor = np.linalg.svd(jac[ok], compute_uv=False)[:, 1]
    ratio = fp[:-1, :-1][ok] / minor
    assert ratio.size > 1000
    assert abs(np.median(ratio) - 1.0) < 0.01, np.median(ratio)
    np.testing.assert_allclose(np.linalg.norm(view.normal, axis=1), 1.0, atol=1e-12)


def test_hierarchical_view_reads_the_translucency_chain(face):
    """The hierarchical mode's per-sample dipole constants come from the translucency's trilinear lookup at the
    samples' footprints (a minified 512^2 map at 64^2: most samples above level 0)."""
    from faceskin.model.dipole import coefficients_from_rd_translucency
    from faceskin.render.subsurface import dipole_constants

    mesh, target, _ = face
    model = _model(mesh, 512)
    cam = _camera(target + np.array([70.0, 30.0, 500.0]), target, 64, 28)
    view = Renderer(model, RenderOptions(subsurface="hierarchical", spp=1)).view(cam)
    assert np.mean(np.log2(view.footprint * 512) + LOD_BIAS > 1.0) > 0.5
    tr = np.maximum(build_mipmap(model.translucency).lookup(view.uv, view.footprint), 1e-3)
    want = dipole_constants(*coefficients_from_rd_translucency(np.clip(view.rd, 1e-4, 0.999), tr, model.eta),
                            eta=model.eta)
    point = np.maximum(sample_bilinear(model.translucency, view.uv), 1e-3)
    assert not np.allclose(tr, point)
    for got, exp in zip(np.atleast_1d(view.constants), np.atleast_1d(want)):
        np.testing.assert_array_equal(got, exp)
