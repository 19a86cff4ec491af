"""NMF of the per-point BRDF coefficients, the error curve (Figure 15), the NMF basis tables and the refit."""

import imageio.v3 as iio
import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.fit.basis import NMFCurve, choose_k, nmf, nmf_basis, nmf_error_curve, plot_error_curve, refit
from faceskin.fit.specular import fit_lumitexels
from faceskin.io.basis_cache import cached_default_basis
from faceskin.model.fresnel import fresnel_reflectance


def _low_rank(rng, P=800, K=59, k=4):
    W = rng.gamma(0.5, 1.0, (P, k))
    H = rng.gamma(0.3, 1.0, (k, K))
    return W @ H


def _hemisphere(rng, shape, z_min=0.05):
    n = int(np.prod(shape))
    u = rng.uniform(0.0, 1.0 - z_min**2, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    r = np.sqrt(u)
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - u)], axis=1).reshape(*shape, 3)


def test_exact_low_rank_is_recovered_and_chosen():
    X = _low_rank(np.random.default_rng(0))
    curve = nmf_error_curve(X, [1, 2, 3, 4, 5, 6], max_iter=1000, tol=1e-8)
    err = curve.relative_error
    assert err[3] < 1e-4  # k = 4, the true rank: measured 1.9e-6
    assert np.all(np.diff(err[:4]) < -0.02)  # strictly better up to the true rank
    assert err[2] > 0.1  # one basis short is far off (measured 0.21)
    assert np.all(err[4:] < 1e-3)  # more bases cannot do worse than ~0
    assert choose_k(curve, tol=0.01) == 4
    assert choose_k(curve, rule="elbow") == 4


def test_error_decreases_with_k_on_noisy_data():
    rng = np.random.default_rng(1)
    X = _low_rank(rng, P=600, k=5)
    X = np.maximum(X + 0.02 * X.std() * rng.standard_normal(X.shape), 0.0)
    curve = nmf_error_curve(X, range(1, 9), max_iter=400, tol=1e-6)
    assert np.all(np.diff(curve.relative_error) <= 1e-4)  # non-increasing (up to the solver's tolerance)
    assert curve.relative_error[0] > 0.3 and curve.relative_error[-1] < 0.03
    # the reported error is the error of the returned factors
    for f in curve.factors:
        rel = np.linalg.norm(X - f.W @ f.H) / np.linalg.norm(X)
        assert abs(rel - f.relative_error) < 1e-12


def test_factors_are_normalised_ordered_and_deterministic():
    X = _low_rank(np.random.default_rng(2), P=300)
    a = nmf(X, 3, seed=5, max_iter=300)
    b = nmf(X, 3, seed=5, max_iter=300)
    np.testing.assert_array_equal(a.W, b.W)
    np.testing.assert_array_equal(a.H, b.H)
    assert (a.W >= 0).all() and (a.H >= 0).all()
    np.testing.assert_allclose(a.H.sum(axis=1), 1.0, rtol=1e-12)
    assert np.all(np.diff(a.W.sum(axis=0)) <= 0)  # ordered by total weight
    # subsampling: the seed picks the rows, reproducibly
    s1 = nmf(X, 2, seed=1, max_points=100)
    s2 = nmf(X, 2, seed=1, max_points=100)
    s3 = nmf(X, 2, seed=2, max_points=100)
    np.testing.assert_array_equal(s1.rows, s2.rows)
    assert s1.rows.size == 100 and not np.array_equal(s1.rows, s3.rows)


def test_choose_k_rules_on_a_handmade_curve():
    curve = NMFCurve(np.arange(1, 9), np.array([0.5, 0.3, 0.12, 0.06, 0.05, 0.045, 0.043, 0.042]), ())
    assert choose_k(curve, tol=0.01) == 5  # first within 0.01 of 0.042
    assert choose_k(curve, tol=0.02) == 4
    assert choose_k(curve, tol=0.0) == 8
    assert choose_k(curve, rule="elbow") == 3
    with pytest.raises(InputError, match="rule"):
        choose_k(curve, rule="knee")
    with pytest.raises(InputError, match="three points"):
        choose_k(NMFCurve(np.arange(1, 3), np.array([0.5, 0.1]), ()), rule="elbow")


def test_plot_writes_a_png(tmp_path):
    X = _low_rank(np.random.default_rng(3), P=200)
    curve = nmf_error_curve(X, [1, 2, 3, 4], max_iter=200)
    out = tmp_path / "fig15" / "nmf_error.png"
    plot_error_curve(curve, out, chosen_k=choose_k(curve))
    img = iio.imread(out)
    assert img.shape[:2] == (432, 600) and img.dtype == np.uint8  # 5 x 3.6 in at 120 dpi
    assert img.std() > 5  # not blank
    assert not list(out.parent.glob("*.tmp*"))  # written atomically, nothing left behind


def test_bad_input():
    with pytest.raises(InputError, match="non-negative"):
        nmf(-np.ones((4, 3)), 1)
    with pytest.raises(InputError, match="k must be"):
        nmf(np.ones((4, 3)), 4)
    with pytest.raises(InputError, match="NaN"):
        nmf_error_curve(np.full((4, 3), np.nan), [1])
    with pytest.raises(InputError, match="all zeros"):
        nmf(np.zeros((4, 3)), 1)


# ------------------------------------------------------ tables and refit ---

@pytest.fixture(scope="module")
def basis12():
    """12 of the default basis BRDFs (every fifth), cube-root tables."""
    return cached_default_basis("cube-root").subset(range(0, 59, 5))


def test_nmf_basis_tables_are_the_combination_in_the_fit_space(basis12):
    rng = np.random.default_rng(4)
    H = rng.gamma(0.5, 1.0, (3, 12))
    H /= H.sum(axis=1, keepdims=True)
    nb = nmf_basis(H, basis12)
    assert nb.names == ("nmf0", "nmf1", "nmf2") and nb.space == "cube-root"
    rows = rng.choice(basis12.tables.shape[0], 5000, replace=False)
    expect = basis12.tables[rows].astype(np.float64) @ H.T
    np.testing.assert_allclose(nb.tables[rows], expect, rtol=2e-6, atol=1e-30)
    # the model with W over the NMF tables is the model with W H over the originals, in the fit space
    wi, wo = _hemisphere(rng, (400,)), _hemisphere(rng, (400,))
    w = np.array([0.3, 0.5, 0.2])
    np.testing.assert_allclose(nb.evaluate(w, wi, wo, interpolation="trilinear"),
                               basis12.evaluate(w @ H, wi, wo, interpolation="trilinear"), rtol=2e-5)
    with pytest.raises(InputError, match="shape"):
        nmf_basis(H[:, :5], basis12)


def test_refit_error_lies_between_the_full_fit_and_the_nmf_reconstruction(basis12):
    """f_full <= f_refit <= f(W_nmf H): the refit optimises over the cone the NMF reconstruction lies in."""
    rng = np.random.default_rng(5)
    P, n, k = 120, 400, 3
    H_true = np.where(rng.random((k, 12)) < 0.4, rng.uniform(0.1, 1.0, (k, 12)), 0.0)
    W_true = rng.gamma(1.0, 0.3, (P, k))
    wi, wo = _hemisphere(rng, (P, n)), _hemisphere(rng, (P, n))
    X_true = W_true @ H_true
    fs = np.stack([basis12.evaluate(X_true[p], wi[p], wo[p], interpolation="trilinear") for p in range(P)])
    R = fresnel_reflectance(wi[..., 2], 1.3) * fs * (1 + 0.01 * rng.standard_normal((P, n)))
    full = fit_lumitexels(wi, wo, R, None, basis12)
    fac = nmf(full.coeffs, k, max_iter=2000, tol=1e-8)
    small, re = refit(wi, wo, R, None, basis12, fac.H)
    assert small.n_basis == k and re.coeffs.shape == (P, k)
    # the full system's objective at x = W_p H (the documented cube-root system)
    t = basis12.gather(wi.reshape(-1, 3), wo.reshape(-1, 3), interpolation="trilinear").reshape(P, n, -1)
    cos = wi[..., 2]
    A = np.cbrt(cos * fresnel_reflectance(cos, 1.3))[..., None] * t.astype(np.float64)
    y = np.cbrt(cos * R)
    r_nmf = np.einsum("pnk,pk->pn", A, fac.W @ fac.H) - y
    f_nmf = np.einsum("pn,pn->p", r_nmf, r_nmf)
    f_full, f_refit = full.residual**2, re.residual**2
    assert np.all(f_refit >= f_full * (1 - 1e-6))
    assert np.all(f_refit <= f_nmf * (1 + 1e-5) + 1e-12)
    # the data are rank 3 in coefficient space: the refit is nearly as good as the full fit
    assert np.median(re.relative_residual / full.relative_residual) < 1.02
