"""The NMF basis refitted in the data space (fit/basis.refit_basis_in_data_space) and the pipeline's Gram data.

Synthetic problem: 400 points, each with its own system ``A_p`` (60 samples x
12 strongly correlated non-negative columns, like gathered basis BRDFs) and
data ``y_p = A_p H*^T w_p* + noise`` from a rank-3 truth. The paper's path
(full NNLS per point, NMF of the coefficients) leaves a basis whose data
objective is measurably above the truth's; the data-space refit closes most
of that gap and moves ``H`` towards ``H*``.
"""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.fit.basis import nmf, refit_basis_in_data_space
from faceskin.fit.diffuse import albedo_from_tile, interface_reflection
from faceskin.fit.nnls import batched_nnls
from faceskin.fit.specular import fit_lumitexels, fit_lumitexels_csr
from faceskin.model.brdf import disk_filter

P, N, K, k = 400, 60, 12, 3
NOISE = 0.01


@pytest.fixture(scope="module")
def problem():
    rng = np.random.default_rng(7)
    # correlated columns: smooth non-negative "lobes" over the samples, different per point
    t = np.linspace(0.0, 1.0, N)
    centres = np.linspace(0.0, 1.0, K)
    A = np.empty((P, N, K))
    for p in range(P):
        shift = rng.uniform(-0.15, 0.15)
        A[p] = np.exp(-((t[:, None] + shift - centres[None, :]) / 0.18) ** 2) * rng.uniform(0.5, 1.5, (N, 1))
    H = rng.gamma(0.4, 1.0, (k, K))
    H /= H.sum(axis=1, keepdims=True)
    W = rng.gamma(1.0, 1.0, (P, k))
    clean = np.einsum("pnK,pK->pn", A, W @ H)
    y = clean + NOISE * clean.std() * rng.standard_normal(clean.shape)
    G = np.einsum("pna,pnb->pab", A, A)
    b = np.einsum("pna,pn->pa", A, y)
    yy = np.einsum("pn,pn->p", y, y)
    return A, y, G, b, yy, H, W


def _objective(A, y, H, W):
    return float(np.sum((np.einsum("pnK,pK->pn", A, W @ H) - y) ** 2))


def _w_fit(A, y, H):
    """Independent W step: every point's NNLS on the dense system A_p H^T (batched_nnls)."""
    return batched_nnls(np.einsum("pnK,jK->pnj", A, H), y).x


def _match_error(H, H_true):
    """Largest row difference after matching rows (each true row to its nearest fitted row)."""
    d = np.abs(H_true[:, None, :] - H[None, :, :]).sum(axis=2)
    return float(d.min(axis=1).max())


def test_data_space_refit_beats_the_coefficient_nmf(problem):
    A, y, G, b, yy, H_true, W_true = problem
    X = batched_nnls(A, y).x  # the full-basis fit (59 in the pipeline, 12 here)
    f0 = nmf(X, k, seed=0, max_iter=2000, tol=1e-8)
    ref = refit_basis_in_data_space(G, b, f0.H, y_sq=yy, n_iter=60)
    obj_coef = _objective(A, y, f0.H, _w_fit(A, y, f0.H))
    obj_data = _objective(A, y, ref.H, _w_fit(A, y, ref.H))
    obj_true = _objective(A, y, H_true, W_true)
    print("objective: coefficient NMF", obj_coef, "data space", obj_data, "truth", obj_true)
    print("H row error: coefficient NMF", _match_error(f0.H, H_true), "data space", _match_error(ref.H, H_true))
    # the reported objective is the objective of the returned factors (the Gram form equals the dense one)
    assert ref.objective[-1] == pytest.approx(_objective(A, y, ref.H, ref.W), rel=1e-9)
    assert ref.objective[0] == pytest.approx(obj_coef, rel=1e-6)  # its first W step is the refit of f0.H
    assert np.all(np.diff(ref.objective) <= 1e-9 * ref.objective[0])  # every iteration lowers f
    # the coefficient NMF is far from the truth's objective; the data-space fit gets within 10 % of it
    assert obj_coef > 1.5 * obj_true
    assert obj_data < 1.10 * obj_true
    # and it recovers the basis better
    assert _match_error(ref.H, H_true) < 0.5 * _match_error(f0.H, H_true)
    assert (ref.H >= 0).all() and (ref.W >= 0).all()
    np.testing.assert_allclose(ref.H.sum(axis=1), 1.0, rtol=1e-12)
    assert np.all(np.diff(ref.W.sum(axis=0)) <= 0)
    assert ref.relative_residual == pytest.approx(np.sqrt(ref.objective[-1] / yy.sum()))


def test_extrapolation_and_plain_alternation_agree(problem):
    A, y, G, b, yy, H_true, _ = problem
    X = batched_nnls(A, y).x
    h0 = nmf(X, k, seed=0, max_iter=2000, tol=1e-8).H
    plain = refit_basis_in_data_space(G, b, h0, y_sq=yy, n_iter=200, extrapolate=0.0)
    fast = refit_basis_in_data_space(G, b, h0, y_sq=yy, n_iter=40)
    # 40 extrapolated iterations reach the objective of 200 plain ones (within 1 %)
    assert fast.objective[-1] <= 1.01 * plain.objective[-1]
    again = refit_basis_in_data_space(G, b, h0, y_sq=yy, n_iter=40)
    np.testing.assert_array_equal(fast.H, again.H)  # deterministic


def test_bad_input_is_a_typed_error(problem):
    _, _, G, b, yy, H, _ = problem
    with pytest.raises(InputError, match="gram must have shape"):
        refit_basis_in_data_space(G[0], b, H)
    with pytest.raises(InputError, match="rhs must have shape"):
        refit_basis_in_data_space(G, b[:, :3], H)
    with pytest.raises(InputError, match="H must have shape"):
        refit_basis_in_data_space(G, b, H[:, :4])
    with pytest.raises(InputError, match="non-negative"):
        refit_basis_in_data_space(G, b, -H)
    with pytest.raises(InputError, match="NaN"):
        refit_basis_in_data_space(np.where(G > 0, np.nan, G), b, H)
    with pytest.raises(InputError, match="n_iter"):
        refit_basis_in_data_space(G, b, H, n_iter=-1)
    with pytest.raises(InputError, match="y_sq"):
        refit_basis_in_data_space(G, b, H, y_sq=yy[:5])
    with pytest.raises(InputError, match="extrapolate"):
        refit_basis_in_data_space(G, b, H, extrapolate=-1.0)


def test_gram_data_are_the_fit_system(make_tile, small_basis):
    """The normal equations ``fit_lumitexels_csr(gram=True)`` returns give the fit's own residual, lumitexel by
    lumitexel, and the CSR fit is the padded-layout fit bit for bit."""
    rng = np.random.default_rng(3)
    n = rng.normal(size=(40, 3)) * [0.2, 0.2, 1.0] + [0.0, 0.0, 2.0]

    def fr_cos(wi, wo, nrm, surfel, cam, light):
        ci = np.clip(np.einsum("ij,ij->i", wi, nrm), 0, None)
        h = wi + wo
        h /= np.linalg.norm(h, axis=1, keepdims=True)
        spec = 0.2 * np.exp(-(1 - np.einsum("ij,ij->i", h, nrm)) / 0.02)
        return (np.array([0.5, 0.35, 0.25])[None] / np.pi + spec[:, None]) * ci[:, None]

    tile = make_tile(n, fr_cos_fn=fr_cos, n_lights=60, n_cameras=6)
    albedo = albedo_from_tile(tile, eta=1.3)
    fit_basis = disk_filter(small_basis.to_space("cube-root"), 0.002)
    ir = interface_reflection(tile, albedo)
    fit, (G, b, yy) = fit_lumitexels_csr(ir.wi_local, ir.wo_local, ir.r_cos, ir.offsets, fit_basis, valid=ir.valid,
                                         cosine_in_data=True, chunk_size=7, gram=True)
    rows = np.flatnonzero(fit.n_samples >= 20)[[0, 3, 4, 17, -1]]
    x = fit.coeffs[rows]
    r2 = np.einsum("pa,pab,pb->p", x, G[rows], x) - 2 * np.einsum("pa,pa->p", x, b[rows]) + yy[rows]
    np.testing.assert_allclose(np.sqrt(np.maximum(r2, 0.0)), fit.residual[rows], rtol=1e-6,
                               atol=1e-9 * np.sqrt(yy).max())
    assert np.all(yy[rows] > 0) and np.allclose(G, G.transpose(0, 2, 1))
    pad = ir.padded()
    padded = fit_lumitexels(pad["wi_local"], pad["wo_local"], pad["reflectance"], pad["valid"], fit_basis,
                            cosine_in_data=True)
    assert np.array_equal(fit.coeffs, padded.coeffs) and np.array_equal(fit.residual, padded.residual)
