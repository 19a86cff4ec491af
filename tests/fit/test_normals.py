"""Normals from lumitexels: exact on synthetic lobes, measured against the virtual capture's normal map."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.fit.normals import NormalOptions, angular_error_deg, estimate_normals, normals_from_tile
from faceskin.model.fresnel import fresnel_transmittance

RNG = np.random.default_rng(7)


def _tilted(n, max_deg, rng):
    """n unit normals within max_deg of +z (the face's direction)."""
    theta = np.radians(rng.uniform(0, max_deg, n))
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)


def _diffuse(rd=0.5, eta=1.3):
    def fr_cos(wi, wo, n, *_):
        ci = np.einsum("ij,ij->i", wi, n)
        co = np.einsum("ij,ij->i", wo, n)
        value = rd / np.pi * fresnel_transmittance(ci, eta) * fresnel_transmittance(co, eta) * ci
        return np.repeat(value[:, None], 3, axis=1)

    return fr_cos


def _mirror(sigma_deg=3.0):
    """A sharp specular lobe around the mirror direction (normal = half vector), no diffuse term."""

    def fr_cos(wi, wo, n, *_):
        h = wi + wo
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        ang = np.arccos(np.clip(np.einsum("ij,ij->i", h, n), -1, 1))
        value = np.exp(-0.5 * (ang / np.radians(sigma_deg)) ** 2) + 1e-4
        return np.repeat(value[:, None], 3, axis=1)

    return fr_cos


def test_photometric_stereo_is_exact_on_the_diffuse_model(make_tile):
    n_true = _tilted(20, 30, RNG)
    geo = _tilted(20, 30, RNG)  # the scan's normal: only the starting point and the horizon
    geo = n_true + 0.15 * (geo - n_true)
    tile = make_tile(n_true, geo, _diffuse())
    r = normals_from_tile(tile)
    err = angular_error_deg(r.normal, n_true)
    assert not r.fallback.any()
    assert err.max() < 0.05, err.max()  # Fresnel-corrected: exact up to float32 storage and the iterations


def test_paper_estimator_recovers_a_sharp_highlight(make_tile):
    n_true = _tilted(20, 25, RNG)
    tile = make_tile(n_true, None, _mirror(3.0), n_lights=150, n_cameras=16)
    r = normals_from_tile(tile, method="paper")
    err = angular_error_deg(r.normal, n_true)
    # the four brightest of 150 lights ~15 deg apart interpolate the mirror direction to a few degrees
    assert np.median(err) < 2.0 and err.max() < 5.0, (np.median(err), err.max())
    # on a purely diffuse surface the maximum lies along n, not along the mirror direction: every camera's
    # half-way vector leans towards that camera, and the cameras disagree
    rd = normals_from_tile(make_tile(n_true, None, _diffuse()), method="paper", outlier_deg=180.0)
    assert np.median(rd.spread_deg) > 2.0 * np.median(r.spread_deg), (np.median(rd.spread_deg), np.median(r.spread_deg))


def test_outlier_camera_is_rejected(make_tile):
    n_true = _tilted(10, 20, RNG)
    bad_normal = np.array([0.6, 0.0, 0.8])
    base = _diffuse()

    def corrupted(wi, wo, n, surf, cam, light):
        v = base(wi, wo, n)
        m = cam == 2  # camera 2 sees a surface tilted the wrong way (e.g. a calibration error)
        v[m] = base(wi[m], wo[m], np.broadcast_to(bad_normal, wi[m].shape))
        return np.clip(v, 0, None)

    tile = make_tile(n_true, None, corrupted)
    robust = normals_from_tile(tile, outlier_deg=15.0)
    naive = normals_from_tile(tile, outlier_deg=180.0)
    assert angular_error_deg(robust.normal, n_true).max() < 0.05
    assert angular_error_deg(naive.normal, n_true).max() > 1.0
    assert (robust.n_cameras == robust.n_estimates - 1).all()


def test_fallback_to_the_scan_normal(make_tile):
    n_true = _tilted(6, 20, RNG)
    tile = make_tile(n_true, None, _diffuse(), n_cameras=16)
    r = normals_from_tile(tile, min_cameras=50)  # more than there are cameras
    assert r.fallback.all() and np.array_equal(r.normal, tile.normal) and (r.n_cameras == 0).all()
    assert np.isnan(r.spread_deg).all()


def test_normals_on_the_virtual_capture(lumitexels, normals, gt_texels):
    """Measured: photometric (chromatic) median 0.59 deg, 95th percentile 4.52; on the RGB mean 1.08; the
    paper's estimator 15.8 (its four brightest samples need a strong highlight).

    The capture's subject (4 mm mesh, 128^2 maps) has no normal detail above its texels: its normal map
    is the scan's interpolated normal within 0.13 deg (95th percentile). Until the ground truth's bump
    map was fixed (it was flat per triangle: ``synth.maps._bump_normals``) the map departed from the scan
    by 1.3 deg at the median, and this test asked the estimate to follow those facets; recovering normals
    that depart from the scan's is the synthetic tiles' test above (``_tilted``)."""
    seen3 = lumitexels.counts.n_cameras >= 3
    truth = gt_texels["normal"]
    err = angular_error_deg(normals.normal, truth)[seen3]
    err_scan = angular_error_deg(lumitexels.surfels.normal, truth)[seen3]
    err_paper = angular_error_deg(estimate_normals(lumitexels, method="paper").normal, truth)[seen3]
    err_mean = angular_error_deg(estimate_normals(lumitexels, channel="mean").normal, truth)[seen3]
    assert np.median(err) <= 1.2 and np.percentile(err, 95) <= 9.0
    assert np.percentile(err_scan, 95) < 0.3  # the subject's normal map is its scan's (no facets, no detail)
    # the specular-free signal matters (the white surface term bends a fit of the RGB mean), and the
    # paper's half-way estimator is far behind on this broad, sparsely sampled lobe
    assert np.median(err_mean) > 1.1 * np.median(err)  # measured 1.08 / 0.59 deg
    assert np.median(err_paper) > 3 * np.median(err) and np.median(err_paper) < 30.0  # measured 15.8
    # bookkeeping: fallback exactly where fewer than 2 cameras gave an estimate
    assert np.array_equal(normals.fallback, normals.n_estimates < 2)
    assert (normals.n_cameras <= normals.n_estimates).all()
    assert np.array_equal(normals.normal[normals.fallback], lumitexels.surfels.normal[normals.fallback])
    np.testing.assert_allclose(np.linalg.norm(normals.normal, axis=1), 1.0, atol=1e-9)


def test_chromatic_signal_removes_a_white_highlight(make_tile):
    """fr_cos = D rho + S with a white S: the chromatic photometric stereo is as exact as without S."""
    n_true = _tilted(15, 30, RNG)
    rho = np.array([0.55, 0.38, 0.30])
    diffuse = _diffuse(1.0)
    lobe = _mirror(12.0)

    def coloured(wi, wo, n, *_):
        return diffuse(wi, wo, n) * rho + 0.2 * lobe(wi, wo, n)

    tile = make_tile(n_true, None, coloured)
    chroma = normals_from_tile(tile)
    mean = normals_from_tile(tile, channel="mean")
    assert angular_error_deg(chroma.normal, n_true).max() < 0.05
    assert np.median(angular_error_deg(mean.normal, n_true)) > 1.0


def test_bad_options(lumitexels, make_tile):
    tile = make_tile(_tilted(2, 10, RNG), None, _diffuse())
    for kw, msg in [({"method": "sfs"}, "method"), ({"outlier_deg": 0}, "outlier_deg"),
                    ({"min_cameras": 0}, "min_cameras"), ({"n_brightest": 0}, "n_brightest"),
                    ({"min_cos": 1.0}, "min_cos"), ({"iterations": 0}, "iterations"),
                    ({"channel": "alpha"}, "channel"), ({"eta": -1.0}, "eta")]:
        with pytest.raises(InputError, match=msg):
            normals_from_tile(tile, **kw)
    with pytest.raises(InputError, match="LumitexelStore"):
        estimate_normals(tile)
    with pytest.raises(InputError, match="no option 'sigma'"):
        normals_from_tile(tile, sigma=1.0)
    with pytest.raises(InputError, match="NormalOptions"):
        normals_from_tile(tile, {"method": "paper"})


def test_options_object_and_keywords_agree(make_tile):
    tile = make_tile(_tilted(20, 10, RNG), None, _diffuse())
    opts = NormalOptions(method="paper", n_brightest=3)
    a, b = normals_from_tile(tile, opts), normals_from_tile(tile, method="paper", n_brightest=3)
    assert np.array_equal(a.normal, b.normal) and a.method == "paper"
    # keywords override the object's fields; the channel default follows the method
    c = normals_from_tile(tile, opts, method="photometric")
    assert np.array_equal(c.normal, normals_from_tile(tile).normal)
    assert NormalOptions(method="paper").channel_index == -1 and NormalOptions().channel_index == -2


def _diffuse_and_lobe(rd=0.5, eta=1.3, ks=2.0, alpha=0.05):
    """Diffuse term plus a white Fr-weighted lobe around the half vector; returns (fr_cos_fn, surface_cos_fn)."""
    from faceskin.model.fresnel import fresnel_reflectance

    def surface(wi, wo, n):
        ci = np.clip(np.einsum("ij,ij->i", wi, n), 0, None)
        h = wi + wo
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        return ks * fresnel_reflectance(ci, eta) * np.exp(-(1 - np.einsum("ij,ij->i", h, n)) / alpha) * ci

    diffuse = _diffuse(rd, eta)

    def fr_cos(wi, wo, n, *_):
        return diffuse(wi, wo, n) + surface(wi, wo, n)[:, None]

    return fr_cos, surface


def test_refined_normals_recover_the_truth_with_the_surface_term_removed(make_tile):
    from faceskin.fit.normals import refine_normals

    rng = np.random.default_rng(11)
    n_true = _tilted(30, 30, rng)
    fr_cos, surface = _diffuse_and_lobe()
    tile = make_tile(n_true, None, fr_cos, n_lights=80, n_cameras=8)
    start = n_true + 0.04 * rng.normal(size=n_true.shape)  # ~3 deg off: a photometric estimate's error
    start /= np.linalg.norm(start, axis=1, keepdims=True)
    js = tile.sample_surfel
    s_cos = surface(tile.wi, tile.wo, n_true[js])  # the fitted surface term (exact here)
    new = refine_normals(tile, start, s_cos, eta=1.3)
    ignored = refine_normals(tile, start, np.zeros_like(s_cos), eta=1.3)  # the lobe left in the data
    e0, e1, e2 = (angular_error_deg(v, n_true) for v in (start, new, ignored))
    print("start / refined / lobe not removed, median deg:", np.median(e0), np.median(e1), np.median(e2),
          "max", e0.max(), e1.max())
    assert np.median(e0) > 2.0
    # exact model: exact up to float32 storage and the Fresnel factors (two passes from the start)
    assert np.median(e1) < 0.1 and e1.max() < 0.25
    assert np.median(e2) > 5 * np.median(e1)
    with pytest.raises(InputError, match="surface_cos"):
        refine_normals(tile, start, s_cos[:-1])
    with pytest.raises(InputError, match="normal must be"):
        refine_normals(tile, start[:-1], s_cos)
