"""Baking per-surfel estimates into maps: exact where measured, push-pull filled elsewhere; flags."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.fit.bake import (
    COVERAGE_EMPTY,
    COVERAGE_FILLED,
    COVERAGE_MEASURED,
    FLAG_FEW_SAMPLES,
    FLAG_ILL_CONDITIONED,
    FLAG_NO_ESTIMATE,
    bake_maps,
    flag_lumitexels,
    lumitexel_conditioning,
)
from faceskin.fit.diffuse import estimate_albedo
from faceskin.fit.normals import angular_error_deg


def test_measured_texels_keep_their_values_exactly(lumitexels):
    rng = np.random.default_rng(0)
    values = rng.random((lumitexels.n_surfels, 2))
    b = bake_maps(lumitexels, {"x": values})
    r, c = lumitexels.texels[:, 0], lumitexels.texels[:, 1]
    np.testing.assert_array_equal(b.maps["x"][r, c], values.astype(np.float32))
    assert (b.coverage[r, c] == COVERAGE_MEASURED).all()
    assert b.maps["x"].shape == (lumitexels.size, lumitexels.size, 2) and np.isfinite(b.maps["x"]).all()
    assert np.count_nonzero(b.coverage == COVERAGE_EMPTY) == lumitexels.size**2 - lumitexels.n_surfels


def test_flagged_surfels_are_filled_by_push_pull(lumitexels):
    """A smooth function of uv, 20 % of the surfels flagged: their texels are interpolated from the others."""
    uv = lumitexels.surfels.uv
    f = np.stack([np.sin(3 * uv[:, 0]) + uv[:, 1], np.cos(2 * uv[:, 1])], axis=1)
    rng = np.random.default_rng(1)
    good = rng.random(lumitexels.n_surfels) > 0.2
    b = bake_maps(lumitexels, {"f": f}, good=good)
    r, c = lumitexels.texels[:, 0], lumitexels.texels[:, 1]
    assert (b.coverage[r[~good], c[~good]] == COVERAGE_FILLED).all()
    assert (b.coverage[r[good], c[good]] == COVERAGE_MEASURED).all()
    err = np.abs(b.maps["f"][r[~good], c[~good]] - f[~good])
    # the function moves ~0.03 per texel: a filled texel is within about one texel's change of it
    assert np.median(err) < 0.01 and err.max() < 0.1
    np.testing.assert_array_equal(b.maps["f"][r[good], c[good]], f[good].astype(np.float32))
    assert np.array_equal(b.weight[r, c] > 0, good)


def test_unit_vectors_are_renormalised(lumitexels):
    n = lumitexels.surfels.normal
    good = np.ones(lumitexels.n_surfels, bool)
    good[::3] = False
    b = bake_maps(lumitexels, {"normal": n}, good=good)
    np.testing.assert_allclose(np.linalg.norm(b.maps["normal"], axis=2), 1.0, atol=1e-5)


def test_conditioning_against_numpy(lumitexels):
    rc = lumitexel_conditioning(lumitexels)
    t = lumitexels.tile(0)
    for j in np.random.default_rng(2).choice(t.n_surfels, 20, replace=False):
        s = slice(t.offsets[j], t.offsets[j + 1])
        if s.stop - s.start == 0:
            assert rc[j] == 0.0
            continue
        ev = np.linalg.eigvalsh(t.wi[s].T @ t.wi[s])
        assert rc[t.start + j] == pytest.approx(ev[0] / ev[2], rel=1e-9, abs=1e-12)
    assert ((rc >= 0) & (rc <= 1)).all()


def test_flags_and_a_baked_albedo_on_the_capture(lumitexels, normals, ground_truth):
    """Measured: 0 ill-conditioned lumitexels with samples; baked albedo median |error| ~1 % on measured texels."""
    al = estimate_albedo(lumitexels, normals=normals)
    fl = flag_lumitexels(lumitexels, estimates={"albedo": al.rd})
    few = lumitexels.counts.n_samples < 8
    assert np.array_equal((fl.reason & FLAG_FEW_SAMPLES) > 0, few)
    assert np.array_equal((fl.reason & FLAG_NO_ESTIMATE) > 0, ~al.valid)
    assert np.array_equal(fl.good, fl.reason == 0)
    assert np.array_equal((fl.reason & FLAG_ILL_CONDITIONED) > 0, fl.rcond < 0.02)
    c = fl.counts()
    assert c["flagged"] == int((~fl.good).sum()) and 0 < c["flagged"] < 0.1 * lumitexels.n_surfels
    b = bake_maps(lumitexels, {"albedo": al.rd, "normal": normals.normal}, good=fl.good)
    assert np.isfinite(b.maps["albedo"]).all()
    meas = b.coverage == COVERAGE_MEASURED
    filled = b.coverage == COVERAGE_FILLED
    assert meas.sum() == fl.good.sum() and filled.sum() == c["flagged"]
    rel = np.abs(b.maps["albedo"][meas] / ground_truth.albedo[meas] - 1.0)
    assert (np.median(rel, axis=0) < 0.03).all()
    rel_f = np.abs(b.maps["albedo"][filled] / ground_truth.albedo[filled] - 1.0)
    assert (np.median(rel_f, axis=0) < 0.25).all()  # filled from neighbours: no measurement, but plausible
    e = angular_error_deg(b.maps["normal"][meas].reshape(-1, 3), ground_truth.normal[meas].reshape(-1, 3))
    assert np.median(e) < 2.0


def test_bad_inputs(lumitexels):
    n = lumitexels.n_surfels
    with pytest.raises(InputError, match="non-empty"):
        bake_maps(lumitexels, {})
    with pytest.raises(InputError, match="rows"):
        bake_maps(lumitexels, {"x": np.zeros(n + 1)})
    with pytest.raises(InputError, match="good"):
        bake_maps(lumitexels, {"x": np.zeros(n)}, good=np.ones(n))
    with pytest.raises(InputError, match="no trusted"):
        bake_maps(lumitexels, {"x": np.full(n, np.nan)})
    with pytest.raises(InputError, match="size"):
        bake_maps(lumitexels, {"x": np.zeros(n)}, size=0)
    with pytest.raises(InputError, match="LumitexelStore or SurfelSet"):
        bake_maps(np.zeros(3), {"x": np.zeros(3)})
    with pytest.raises(InputError, match="min_rcond"):
        flag_lumitexels(lumitexels, min_rcond=2.0)
    with pytest.raises(InputError, match="rows"):
        flag_lumitexels(lumitexels, estimates={"x": np.zeros(3)})


def test_surface_albedo_matches_the_directional_albedo(small_basis):
    """One-hot coefficients: the per-lumitexel albedo equals model.brdf.directional_albedo (same quadrature family)."""
    from faceskin.fit.bake import surface_albedo
    from faceskin.model.brdf import directional_albedo

    K = small_basis.n_basis
    theta = np.radians([0.0, 60.0, 80.0])
    # the same half-vector quadrature (6 polar nodes): equal to rounding; 6 nodes are within 6 % of 32
    want = directional_albedo(small_basis, theta, n=6, interpolation="nearest").max(axis=0)  # (K,)
    got = surface_albedo(2.0 * np.eye(K), small_basis, eta=None, n_polar=6)
    np.testing.assert_allclose(got, 2.0 * want, rtol=1e-9)
    fine = directional_albedo(small_basis, theta, n=32, interpolation="nearest").max(axis=0)
    np.testing.assert_allclose(got, 2.0 * fine, rtol=0.06)
    # Fresnel lowers it; NaN rows stay NaN; a combination is the sum of its lobes (linear basis)
    fr = surface_albedo(np.eye(K), small_basis, eta=1.3)
    assert (fr < 0.5 * want).all()
    mixed = surface_albedo(np.array([[1.0] * K, [np.nan] * K]), small_basis, eta=None)
    assert np.isnan(mixed[1]) and mixed[0] <= want.sum() * 1.03 and mixed[0] >= want.max()


def test_pool_map_pools_covered_neighbours_only():
    from faceskin.fit.bake import pool_map
    from faceskin.experiments.recovery import map_quilting

    rng = np.random.default_rng(0)
    size = 48
    covered = np.zeros((size, size), bool)
    covered[4:40, 6:44] = True
    truth = np.full((size, size, 2), [0.3, 0.1])
    noisy = truth + 0.05 * rng.standard_normal(truth.shape)  # per-texel noise: quilting
    noisy[~covered] = 100.0  # the gutter: must not leak in
    pooled = pool_map(noisy, covered, 1.5)
    texels = np.argwhere(covered)
    assert np.abs(pooled[covered] - truth[covered]).max() < 0.05  # no gutter value leaked in
    assert np.all(pooled[~covered] == 100.0)
    # a Gaussian of 1.5 texels averages ~4 pi 1.5^2 = 28 texels: the noise's neighbour differences drop >= 3x
    assert map_quilting(pooled, texels, size) < map_quilting(noisy, texels, size) / 3
    flat = np.where(covered[..., None], truth, 0.0)
    assert np.allclose(pool_map(flat, covered, 1.5)[covered], truth[covered])  # a constant map stays itself
    assert np.array_equal(pool_map(noisy, covered, 0.0), noisy)


def test_pool_map_with_confidence_keeps_determined_texels_and_fills_the_others():
    """Normalised convolution weighted by confidence: c = 1 unchanged, c = 0 the confident neighbours' mean."""
    from faceskin.errors import InputError
    from faceskin.fit.bake import pool_map

    rng = np.random.default_rng(1)
    size = 32
    covered = np.zeros((size, size), bool)
    covered[4:28, 4:28] = True
    values = 0.4 + 0.05 * rng.standard_normal((size, size, 3))
    conf = np.ones((size, size))
    conf[10:14, 10:14] = 0.0          # four texels no camera determined
    values[10:14, 10:14] = 5.0        # and their (wrong) estimate
    conf[20, 20] = 0.5
    out = pool_map(values, covered, 1.5, confidence=conf)
    sure = covered & (conf == 1.0)
    assert np.array_equal(out[sure], values[sure])  # determined texels keep their detail exactly
    assert np.all(np.abs(out[10:14, 10:14] - 0.4) < 0.06)  # the wrong ones take their neighbours' value
    from scipy import ndimage  # c = 0.5: half its own value, half the confidence-weighted pool

    w = np.where(covered, conf, 0.0)
    pool = ndimage.gaussian_filter(w * values[..., 0], 1.5, mode="constant")[20, 20] / \
        ndimage.gaussian_filter(w, 1.5, mode="constant")[20, 20]
    assert out[20, 20, 0] == pytest.approx(0.5 * values[20, 20, 0] + 0.5 * pool, rel=1e-12)
    with pytest.raises(InputError, match="confidence"):
        pool_map(values, covered, 1.5, confidence=np.full((size, size), 2.0))
