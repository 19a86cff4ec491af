"""Batched NNLS against scipy.optimize.nnls, and the per-lumitexel surface BRDF fit (PAPER.md §4)."""

import numpy as np
import pytest
from scipy.optimize import nnls

from faceskin.errors import InputError
from faceskin.fit.nnls import batched_nnls
from faceskin.fit.specular import fit_lumitexels, iter_fit_lumitexels
from faceskin.io.basis_cache import cached_default_basis
from faceskin.model.fresnel import fresnel_reflectance

OBJ_RTOL = 1e-6  # the brief: same optimum as scipy to 1e-6 relative in the objective


def _hemisphere(rng, shape, z_min=0.05):
    """Unit directions, uniform in projected solid angle (cosine-weighted) with z >= z_min."""
    n = int(np.prod(shape))
    u = rng.uniform(0.0, 1.0 - z_min**2, n)
    phi = rng.uniform(0.0, 2 * np.pi, n)
    r = np.sqrt(u)
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(1.0 - u)], axis=1).reshape(*shape, 3)


def _scipy(A, b):
    out = [nnls(A[p], b[p]) for p in range(A.shape[0])]
    return np.array([o[0] for o in out]), np.array([o[1] ** 2 for o in out])


def _objective(A, b, x):
    r = np.einsum("pnk,pk->pn", A, x) - b
    return np.einsum("pn,pn->p", r, r)


def _assert_same_optimum(A, b, res, f_ref):
    """Objective within OBJ_RTOL of scipy's (absolute floor 1e-13 ||b||^2 for zero-residual problems)."""
    assert (res.x >= 0).all()
    f = _objective(A, b, res.x)
    floor = 1e-13 * np.einsum("pn,pn->p", b, b)
    assert np.all(np.abs(f - f_ref) <= OBJ_RTOL * f_ref + floor), np.max((f - f_ref) / (f_ref + floor))
    # the reported residual norm is the residual of the returned x
    np.testing.assert_allclose(res.rnorm**2, f, rtol=1e-9, atol=1e-12 * floor.max())


def _conditioned(rng, P, n, K, cond):
    """Random (P, n, K) matrices with singular values logspaced from 1 to 1/cond."""
    A = np.empty((P, n, K))
    s = np.logspace(0, -np.log10(cond), K)
    for p in range(P):
        q, _ = np.linalg.qr(rng.standard_normal((n, K)))
        v, _ = np.linalg.qr(rng.standard_normal((K, K)))
        A[p] = (q * s) @ v
    return A


# ------------------------------------------------------------------ solver ---

@pytest.mark.parametrize("kind", ["positive", "cond1e4", "cond1e7", "cond1e9", "underdetermined"])
def test_batched_nnls_matches_scipy(kind):
    """cond(A) up to 1e9 (cond(A^T A) 1e18, past float64: the least-squares fallback takes over)."""
    rng = np.random.default_rng({"positive": 0, "cond1e4": 1, "cond1e7": 2, "cond1e9": 13, "underdetermined": 3}[kind])
    P, n, K = 60, 80, 15
    if kind == "positive":
        A = rng.random((P, n, K))
        b = A @ rng.uniform(-0.5, 1.0, K) + 0.1 * rng.standard_normal((P, n))
    elif kind.startswith("cond"):
        A = _conditioned(rng, P, n, K, float(kind[4:]))
        b = rng.standard_normal((P, n))
    else:
        n = 10  # n < K: rank 10, infinitely many optima
        A = rng.random((P, n, K))
        b = rng.standard_normal((P, n)) + 1.0
    res = batched_nnls(A, b)
    x_ref, f_ref = _scipy(A, b)
    _assert_same_optimum(A, b, res, f_ref)
    assert set(np.unique(res.status)) <= {0, 1}
    if kind == "cond1e9":
        assert (res.status == 1).any()  # the normal equations were not trusted somewhere
    if kind in ("positive", "cond1e4"):  # full column rank, well enough conditioned: x is unique
        np.testing.assert_allclose(res.x, x_ref, rtol=0, atol=1e-8 * max(1.0, np.abs(x_ref).max()))


def test_exact_zero_optimum_coordinates_and_zero_residual():
    """b = A x_true with zeros in x_true: degenerate KKT (x_j = 0 and gradient 0), f* = 0."""
    rng = np.random.default_rng(4)
    P, n, K = 50, 60, 12
    A = rng.random((P, n, K))
    x_true = np.where(rng.random((P, K)) < 0.5, 0.0, rng.uniform(0.1, 2.0, (P, K)))
    b = np.einsum("pnk,pk->pn", A, x_true)
    res = batched_nnls(A, b)
    np.testing.assert_allclose(res.x, x_true, atol=1e-9)
    assert (res.x[x_true == 0] == 0).mean() > 0.9  # zeros come out exactly zero, not 1e-17
    assert np.all(res.rnorm <= 1e-9 * np.linalg.norm(b, axis=1))


def test_rank_deficient_columns():
    """Duplicated, linearly dependent and all-zero columns: same optimum as scipy."""
    rng = np.random.default_rng(5)
    P, n, K = 60, 70, 12
    A = rng.random((P, n, K))
    A[:, :, 5] = A[:, :, 3]
    A[:, :, 7] = 0.3 * A[:, :, 1] + 0.7 * A[:, :, 2]
    A[:, :, 9] = 0.0
    b = np.einsum("pnk,k->pn", A, rng.uniform(-0.2, 1.0, K)) + 0.05 * rng.standard_normal((P, n))
    res = batched_nnls(A, b)
    _, f_ref = _scipy(A, b)
    _assert_same_optimum(A, b, res, f_ref)
    assert np.all(res.x[:, 9] == 0.0)


def test_negative_data_gives_zero():
    """b in the negative cone of A: x = 0 and rnorm = ||b|| (scipy's second docstring example)."""
    A = np.array([[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    res = batched_nnls(A, np.array([[-1.0, -1.0, -1.0]]))
    np.testing.assert_array_equal(res.x, [[0.0, 0.0]])
    np.testing.assert_allclose(res.rnorm, [np.sqrt(3.0)])
    res = batched_nnls(A, np.array([[2.0, 1.0, 1.0]]))
    np.testing.assert_allclose(res.x, [[1.5, 1.0]], rtol=1e-14)


def test_weights_and_masks_are_row_scaling_and_row_removal():
    rng = np.random.default_rng(6)
    P, n, K = 40, 50, 10
    A = rng.random((P, n, K))
    b = rng.standard_normal((P, n)) + 2.0
    w = rng.uniform(0.1, 3.0, (P, n))
    valid = rng.random((P, n)) > 0.3
    A_bad = A.copy()
    A_bad[~valid] = np.nan  # invalid samples may hold anything
    b_bad = b.copy()
    b_bad[~valid] = np.inf
    res = batched_nnls(A_bad, b_bad, weights=w, valid=valid)
    sw = np.sqrt(w)
    for p in range(P):
        m = valid[p]
        x_ref, r_ref = nnls(A[p][m] * sw[p][m, None], b[p][m] * sw[p][m])
        f = np.sum(w[p][m] * (A[p][m] @ res.x[p] - b[p][m]) ** 2)
        assert abs(f - r_ref**2) <= OBJ_RTOL * r_ref**2
        np.testing.assert_allclose(res.x[p], x_ref, atol=1e-9)
    np.testing.assert_array_equal(res.n_samples, valid.sum(axis=1))
    # weight 0 is the same as invalid
    res0 = batched_nnls(A, b, weights=np.where(valid, w, 0.0))
    np.testing.assert_array_equal(res0.x, res.x)


def test_chunks_threads_and_dtypes_give_the_same_bytes():
    rng = np.random.default_rng(7)
    P, n, K = 150, 40, 9
    A = rng.random((P, n, K))
    b = rng.standard_normal((P, n)) + 1.0
    whole = batched_nnls(A, b, workers=1)
    threaded = batched_nnls(A, b, workers=2)
    chunked = batched_nnls(((A[i:i + 37], b[i:i + 37]) for i in range(0, P, 37)), workers=2)
    for r in (threaded, chunked):
        np.testing.assert_array_equal(r.x, whole.x)
        np.testing.assert_array_equal(r.rnorm, whole.rnorm)
    # float32 A is solved as given (the same problem as its float64 copy)
    A32 = A.astype(np.float32)
    np.testing.assert_array_equal(batched_nnls(A32, b).x, batched_nnls(A32.astype(np.float64), b).x)


def test_mixed_precision_path_and_float64_fallback():
    """The float32 active set is verified in float64; where it cannot be trusted the float64 Gram path runs.

    * well-conditioned problems: no fallback, same optimum as the pure float64 solver (objective to 1e-12);
    * cond(A) = 1e9: the float64 Gram path (and its least-squares fallback) is used where the float64 check
      fails; elsewhere the mixed-precision answer has the float64 solver's objective;
    * entries ~1e20 (finite, but their squares overflow float32): the float64 path, still scipy's optimum.
    """
    from faceskin.fit.nnls import dense_problems, solve_rows

    rng = np.random.default_rng(14)
    P, n, K = 40, 90, 14
    A = rng.random((P, n, K))
    b = A @ rng.uniform(-0.5, 1.0, K) + 0.1 * rng.standard_normal((P, n))
    mixed = batched_nnls(A, b)
    assert not mixed.float64_gram.any()
    T, rows, s, y, off, K_ = dense_problems(A, b, None, None)
    pure = solve_rows(T, rows, s, y, off, K_, 1e-10, 3 * K, 1, mixed=False)
    assert pure.float64_gram.all()
    np.testing.assert_allclose(mixed.rnorm**2, pure.rnorm**2, rtol=1e-12)
    np.testing.assert_allclose(mixed.x, pure.x, atol=1e-10)

    A9 = _conditioned(rng, 20, 80, 15, 1e9)
    b9 = rng.standard_normal((20, 80))
    res9 = batched_nnls(A9, b9)
    pure9 = solve_rows(*dense_problems(A9, b9, None, None), 1e-10, 45, 1, mixed=False)
    f64 = res9.float64_gram
    assert 0 < f64.sum() < 20  # some, not all (measured 3 of 20)
    np.testing.assert_array_equal(res9.x[f64], pure9.x[f64])  # the fallback is the float64 solver, bit for bit
    np.testing.assert_allclose(res9.rnorm**2, pure9.rnorm**2, rtol=1e-9)  # measured 5e-13

    big = 1e20 * A[:10]
    res_big = batched_nnls(big, 1e20 * b[:10])
    assert res_big.float64_gram.all() and set(res_big.status) == {0}
    _assert_same_optimum(big, 1e20 * b[:10], res_big, _scipy(big, 1e20 * b[:10])[1])


def test_float64_stage_repairs_a_wrong_float32_active_set():
    """Step 2 of the mixed-precision solver, started from deliberately wrong active sets, still reaches scipy's optimum.

    Warm starts: the optimum's passive set with half its columns removed and three wrong ones added
    (positive values), and an all-positive start; the float64 stage must add, drop and verify.
    """
    from faceskin.fit.nnls import warm_started_nnls

    rng = np.random.default_rng(15)
    P, n, K = 30, 120, 12
    A = _conditioned(rng, P, n, K, 1e3) + 0.02 * rng.random((P, n, K))
    b = np.einsum("pnk,pk->pn", A, np.where(rng.random((P, K)) < 0.5, 0.0, rng.uniform(0.1, 1.0, (P, K))))
    b += 0.05 * rng.standard_normal((P, n))
    x_ref, f_ref = _scipy(A, b)
    n_added = n_dropped = 0
    for p in range(P):
        for start in ("wrong", "all"):
            x = np.where(x_ref[p] > 0, x_ref[p], 0.0)
            if start == "wrong":
                on = np.flatnonzero(x > 0)
                x[on[: len(on) // 2]] = 0.0
                off_ = np.flatnonzero(x_ref[p] == 0)
                x[off_[:3]] = 0.5
            else:
                x = np.full(K, 0.3)
            n_added += int(np.sum((x == 0) & (x_ref[p] > 0)))
            n_dropped += int(np.sum((x > 0) & (x_ref[p] == 0)))
            r = warm_started_nnls(A[p], b[p], x)
            assert not r.hit_limit
            assert r.kkt_violation <= 1e-8
            assert (r.x >= 0).all()
            f_true = np.sum((A[p] @ r.x - b[p]) ** 2)
            np.testing.assert_allclose(r.objective, f_true, rtol=1e-10)
            assert abs(f_true - f_ref[p]) <= 1e-9 * f_ref[p]
    assert n_added > 30 and n_dropped > 30  # the starts really were wrong
    with pytest.raises(InputError, match="x0"):
        warm_started_nnls(A[0], b[0], -np.ones(K))
    with pytest.raises(InputError, match="shape"):
        warm_started_nnls(A[0], b[0, :-1], np.ones(K))


def test_bad_input_raises_typed_errors():
    A = np.ones((2, 5, 3))
    b = np.ones((2, 5))
    with pytest.raises(InputError, match="shape"):
        batched_nnls(A[0], b)
    with pytest.raises(InputError, match="b must have shape"):
        batched_nnls(A, b[:, :4])
    A_nan = A.copy()
    A_nan[1, 2, 0] = np.nan
    with pytest.raises(InputError, match="problem 1"):
        batched_nnls(A_nan, b)
    with pytest.raises(InputError, match="NaN"):
        batched_nnls(A, np.where(np.eye(2, 5, dtype=bool), np.nan, b))
    with pytest.raises(InputError, match="non-negative"):
        batched_nnls(A, b, weights=-np.ones((2, 5)))
    with pytest.raises(InputError, match="boolean"):
        batched_nnls(A, b, valid=np.ones((2, 5)))
    with pytest.raises(InputError, match="b is required"):
        batched_nnls(A)
    with pytest.raises(InputError, match="tol"):
        batched_nnls(A, b, tol=0.0)
    with pytest.raises(InputError, match="workers"):
        batched_nnls(A, b, workers=0)


# --------------------------------------------------------- real basis data ---

@pytest.fixture(scope="module")
def basis():
    """The default 59-BRDF basis, cube-root tables (the paper's fit space)."""
    return cached_default_basis("cube-root")


def _lumitexels(rng, basis, P, n):
    """Random realistic lumitexels: cosine-weighted directions, 3 non-zero coefficients each."""
    wi = _hemisphere(rng, (P, n))
    wo = _hemisphere(rng, (P, n))
    X = np.zeros((P, basis.n_basis))
    for p in range(P):
        X[p, rng.choice(basis.n_basis, 3, replace=False)] = rng.uniform(0.2, 1.0, 3) / 3
    fs = np.stack([basis.evaluate(X[p], wi[p], wo[p], interpolation="trilinear") for p in range(P)])
    R = fresnel_reflectance(wi[..., 2], 1.3) * fs  # the interface reflection of the model (PAPER.md §1)
    return wi, wo, R, X


def test_batched_nnls_matches_scipy_on_basis_gathers(basis):
    """900 samples x 59 basis BRDFs, real gathers (condition numbers ~1e5), noisy data."""
    rng = np.random.default_rng(8)
    P, n = 24, 900
    wi, wo, R, _ = _lumitexels(rng, basis, P, n)
    t = basis.gather(wi.reshape(-1, 3), wo.reshape(-1, 3), interpolation="trilinear").reshape(P, n, -1)
    A = np.cbrt(wi[..., 2:3]) * t.astype(np.float64)
    b = np.cbrt(wi[..., 2] * R * (1 + 0.03 * rng.standard_normal((P, n))))
    assert np.median([np.linalg.cond(A[p]) for p in range(4)]) > 1e4  # the conditioning the brief warns of
    res = batched_nnls(A, b)
    _, f_ref = _scipy(A, b)
    _assert_same_optimum(A, b, res, f_ref)
    assert np.all(res.n_active >= 3)


def test_fit_recovers_known_coefficients_without_noise(basis):
    rng = np.random.default_rng(9)
    wi, wo, R, X = _lumitexels(rng, basis, 20, 900)
    fit = fit_lumitexels(wi, wo, R, None, basis)
    assert set(np.unique(fit.status)) <= {0, 1}
    assert fit.relative_residual.max() < 1e-6  # consistent data: only float32 table rounding is left
    np.testing.assert_allclose(fit.coeffs, X, atol=2e-5 * X.max())  # measured 1.1e-6
    np.testing.assert_array_equal(fit.n_samples, 900)
    assert fit.names == basis.names and fit.space == "cube-root"


def test_fit_with_noise_reproduces_the_brdf_better_than_the_noise(basis):
    """2% multiplicative noise (0.67% in the cube-root space): the fitted fs^(1/3) is within 0.5% RMS of the truth."""
    rng = np.random.default_rng(10)
    P = 20
    wi, wo, R, X = _lumitexels(rng, basis, P, 900)
    fit = fit_lumitexels(wi, wo, R * (1 + 0.02 * rng.standard_normal(R.shape)), None, basis)
    wi2, wo2 = _hemisphere(rng, (P, 300)), _hemisphere(rng, (P, 300))  # held-out direction pairs
    for p in range(P):
        true = np.cbrt(basis.evaluate(X[p], wi2[p], wo2[p], interpolation="trilinear"))
        got = np.cbrt(basis.evaluate(fit.coeffs[p], wi2[p], wo2[p], interpolation="trilinear"))
        assert np.sqrt(np.mean((got - true) ** 2) / np.mean(true**2)) < 0.005  # measured max 0.0028
    assert np.all(fit.relative_residual < 0.012)  # ~ the noise level, 0.0067-0.008


def test_fit_with_noise_recovers_coefficients_of_distinct_lobes(basis):
    """Six distinct families (sharp / broad GGX, forward HG, retro, sheen, Lambert): identifiable under 2% noise."""
    small = basis.subset([3, 7, 32, 41, 45, 49])
    rng = np.random.default_rng(13)
    P, n = 40, 900
    wi, wo = _hemisphere(rng, (P, n)), _hemisphere(rng, (P, n))
    X = rng.uniform(0.05, 0.4, (P, 6)) * (rng.random((P, 6)) < 0.6)
    fs = np.stack([small.evaluate(X[p], wi[p], wo[p], interpolation="trilinear") for p in range(P)])
    R = fresnel_reflectance(wi[..., 2], 1.3) * fs * (1 + 0.02 * rng.standard_normal((P, n)))
    fit = fit_lumitexels(wi, wo, R, None, small)
    err = np.abs(fit.coeffs - X)
    assert err.max() < 0.04  # measured 0.022 (coefficients 0.05-0.4)
    assert np.max(err.sum(axis=1) / X.sum(axis=1)) < 0.08  # L1, measured 0.047
    assert fit.condition.max() < 1e3  # well-conditioned sub-basis (measured 89)


def test_fit_is_the_documented_system(basis):
    """cube-root: cbrt(cos R) ≈ cbrt(cos Fr) sum x t; linear: cos R ≈ cos Fr sum x b.

    Also cosine_in_data, and eta=None with weights.
    """
    rng = np.random.default_rng(11)
    P, n = 6, 200
    wi, wo = _hemisphere(rng, (P, n)), _hemisphere(rng, (P, n))
    R = rng.uniform(-0.05, 3.0, (P, n))
    small = basis.subset(range(0, 59, 6))
    t = small.gather(wi.reshape(-1, 3), wo.reshape(-1, 3), interpolation="trilinear").astype(np.float64)
    t = t.reshape(P, n, -1)
    cos = wi[..., 2]
    s = cos * fresnel_reflectance(cos, 1.3)
    cube = fit_lumitexels(wi, wo, R, None, small, space="cube-root")
    ref = batched_nnls(np.cbrt(s)[..., None] * t, np.cbrt(cos * R))
    np.testing.assert_allclose(cube.coeffs, ref.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cube.residual, ref.rnorm, rtol=1e-9)
    lin = fit_lumitexels(wi, wo, R, None, small, space="linear")
    b_lin = small.to_space("linear").gather(wi.reshape(-1, 3), wo.reshape(-1, 3), interpolation="trilinear")
    ref = batched_nnls(s[..., None] * b_lin.astype(np.float64).reshape(P, n, -1), cos * R)
    np.testing.assert_allclose(lin.coeffs, ref.x, rtol=1e-9, atol=1e-12)
    pre = fit_lumitexels(wi, wo, cos * R, None, small, cosine_in_data=True)
    np.testing.assert_allclose(pre.coeffs, cube.coeffs, rtol=1e-9, atol=1e-12)
    # eta=None leaves Fr out of the columns: dividing it out of R and weighting the rows by Fr^(2/3)
    # (row scale sqrt(w) = cbrt(Fr)) is the same system
    fr = fresnel_reflectance(cos, 1.3)
    no_fr = fit_lumitexels(wi, wo, R / fr, None, small, eta=None, weights=fr ** (2 / 3))
    np.testing.assert_allclose(no_fr.coeffs, cube.coeffs, rtol=1e-6, atol=1e-9)


def test_invalid_samples_chunking_and_flags(basis):
    rng = np.random.default_rng(12)
    P, n = 9, 300
    small = basis.subset(range(0, 59, 4))
    wi, wo = _hemisphere(rng, (P, n)), _hemisphere(rng, (P, n))
    R = rng.uniform(0.0, 2.0, (P, n))
    valid = rng.random((P, n)) > 0.2
    valid[3] = False  # no samples at all
    valid[5] = False
    valid[5, :6] = True  # too few samples
    R_bad = np.where(valid, R, np.nan)  # invalid samples are never read
    wo[1, 0] = (0.0, 0.6, -0.8)  # below the horizon: left out even though flagged valid
    fit = fit_lumitexels(wi, wo, R_bad, valid, small, chunk_size=4)
    expected = valid.sum(axis=1)
    expected[1] -= int(valid[1, 0])
    np.testing.assert_array_equal(fit.n_samples, expected)
    assert fit.status[3] == 4 and np.all(fit.coeffs[3] == 0)
    flags = fit.badly_conditioned(min_samples=20)
    assert flags[3] and flags[5] and not flags[[0, 2, 4, 6, 7, 8]].any()
    # chunk size changes nothing; the streaming form gives the same bytes
    whole = fit_lumitexels(wi, wo, R_bad, valid, small, chunk_size=100)
    np.testing.assert_array_equal(whole.coeffs, fit.coeffs)
    parts = list(iter_fit_lumitexels([(wi[:5], wo[:5], R_bad[:5], valid[:5]), (wi[5:], wo[5:], R_bad[5:], valid[5:])],
                                     small))
    np.testing.assert_array_equal(np.concatenate([q.coeffs for q in parts]), fit.coeffs)


def test_fit_bad_input(basis):
    small = basis.subset([0, 1])
    wi = np.tile([0.0, 0.0, 1.0], (2, 4, 1))
    R = np.ones((2, 4))
    with pytest.raises(InputError, match="space"):
        fit_lumitexels(wi, wi, R, None, small, space="log")
    with pytest.raises(InputError, match="wi_local"):
        fit_lumitexels(wi[:, :3], wi, R, None, small)
    with pytest.raises(InputError, match="unit vectors"):
        fit_lumitexels(2 * wi, wi, R, None, small)
    with pytest.raises(InputError, match="reflectance"):
        fit_lumitexels(wi, wi, np.full((2, 4), np.nan), None, small)
    with pytest.raises(InputError, match="BRDFBasis"):
        fit_lumitexels(wi, wi, R, None, small.tables)
    with pytest.raises(InputError, match="eta"):
        fit_lumitexels(wi, wi, R, None, small, eta=-1.0)
