"""A small per-face BRDF basis by NMF of the fitted coefficients (PAPER.md §4, Weyrich et al. 2006 §7).

Every surface point's coefficient vector ``x_p`` over the ``K`` = 59 basis
BRDFs (:func:`faceskin.fit.specular.fit_lumitexels`) is factored as

    X ≈ W H,   X (P, K) >= 0,   W (P, k) >= 0,   H (k, K) >= 0,

with non-negative matrix factorisation (scikit-learn's coordinate-descent
NMF, Frobenius loss, ``init="nndsvda"``, a fixed ``random_state``). The rows
of ``H`` define ``k`` new basis BRDFs (the paper: typically 4 per face), and
every point is refitted by NNLS against them.

The NMF basis tables, and why the space is preserved
----------------------------------------------------
The fit space's model is linear in its stored tables ``t_K``: ``fs = sum_K
x_K b_K`` (linear, ``t = b``) or ``fs = (sum_K x_K t_K)^3`` with ``t_K =
b_K^(1/3)`` (cube-root; ARCHITECTURE.md "The model"). Substituting
``x ≈ W H``:

    sum_K x_K t_K ≈ sum_j W_j (sum_K H_jK t_K) = sum_j W_j t'_j,   t'_j = sum_K H_jK t_K,

so the new tables are the same linear combination of the stored tables in
either space: ``b'_j = sum_K H_jK b_K`` (linear) and ``t'_j = sum_K H_jK
b_K^(1/3)`` (cube-root; the NMF basis BRDF itself is ``t'^3``). The model
keeps its form and its space; nothing is cubed or cube-rooted. In the fit
system the columns are ``cbrt(s_i) t_K`` (or ``s_i b_K``), also linear in the
tables, so the refit matrix is exactly ``A H^T`` (up to float32 rounding of
the combined tables and trilinear interpolation, which is linear in the table
values): the refit optimum lies between the full fit's objective and the
objective at ``x = W_p H`` (the bound the tests check). Each row of ``H`` is
scaled to unit sum (``W`` scaled inversely), so every new table is a
weighted average of the originals and keeps their magnitude.

Build the tables from the *disk-filtered* basis for the refit (the same
columns as the first fit) and from the unfiltered basis for the SkinModel
that is rendered (:func:`nmf_basis` takes either; in the linear space the
disk filter commutes with the combination).

The basis refitted in the data space (beyond the paper)
-------------------------------------------------------
The NMF factors the coefficient vectors, a proxy: two coefficient vectors
that are far apart can predict nearly the same radiance (the basis BRDFs are
strongly correlated, the systems' condition numbers ~1e4), and the
Frobenius loss weights every coefficient alike whatever it contributes to
the data. :func:`refit_basis_in_data_space` then minimises the fit
objective itself over ``H`` and the weights ``w_p``,

    f(W, H) = sum_p ||A_p H^T w_p - y_p||^2,

by alternating exact block minimisations (each lowers ``f``), with the
systems ``A_p`` (``n_p x K``) and data ``y_p`` of
:mod:`faceskin.fit.specular` entering only through ``G_p = A_p^T A_p``,
``b_p = A_p^T y_p`` and ``||y_p||^2``:

* ``W`` step, ``H`` fixed: per point the ``k``-variable NNLS with Gram
  ``H G_p H^T`` and right-hand side ``H b_p`` (the refit of
  :func:`refit`, on the normal equations);
* ``H`` step, ``W`` fixed: ``f`` is a convex quadratic in ``vec(H)``
  (``k K`` variables; ``A_p H^T w_p = (w_p^T (x) A_p) vec(H^T)``) with the
  normal matrix ``sum_p (w_p w_p^T) (x) G_p`` and right-hand side
  ``sum_p w_p (x) b_p``: one NNLS of ``k K`` variables, solved on the
  Cholesky factor of the (slightly regularised) normal matrix.

After every ``H`` step the rows of ``H`` are scaled to unit sum (``W``
inversely), as :func:`nmf` does. Started from the coefficient-space NMF.

Choosing ``k``
--------------
:func:`nmf_error_curve` gives the relative reconstruction error
``||X - W H||_F / ||X||_F`` against ``k`` (the paper's Figure 15);
:func:`choose_k` picks the smallest ``k`` whose error is within ``tol`` of the
best on the curve (``rule="within-tol"``), or the elbow (``rule="elbow"``:
largest distance below the chord from the first to the last point, both axes
normalised to [0, 1]).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass

import numpy as np

from faceskin.errors import InputError
from faceskin.fit.specular import LumitexelFit, fit_lumitexels
from faceskin.model.brdf import N_SAMPLES, SPACES, BRDFBasis

__all__ = [
    "DataRefit",
    "NMFCurve",
    "NMFFactors",
    "choose_k",
    "nmf",
    "nmf_basis",
    "nmf_error_curve",
    "plot_error_curve",
    "refit",
    "refit_basis_in_data_space",
]

_TABLE_ROWS = 1 << 17  # rows per block when combining tables (keeps temporaries ~ 30 MB)


@dataclass
class NMFFactors:
    """One NMF ``X ≈ W H``.

    Attributes
    ----------
    W : (P, k) float64, >= 0
        Weights of the points the NMF was fitted on.
    H : (k, K) float64, >= 0
        NMF basis over the original basis BRDFs; rows sum to 1 (a zero row
        only for a component NMF left empty). Rows are ordered by decreasing
        total weight ``sum_p W_pj``.
    relative_error : float
        ``||X - W H||_F / ||X||_F`` on those points.
    n_iter : int
    converged : bool
        False when the iteration limit was reached before ``tol``.
    rows : (P,) int64
        Which rows of the input ``X`` were used (all, or a random subset).
    """

    W: np.ndarray
    H: np.ndarray
    relative_error: float
    n_iter: int
    converged: bool
    rows: np.ndarray

    @property
    def k(self) -> int:
        return int(self.H.shape[0])


@dataclass
class NMFCurve:
    """Reconstruction error against the number of NMF bases (Weyrich et al. 2006, Figure 15).

    Attributes
    ----------
    ks : (m,) int64, increasing
    relative_error : (m,) float64
    factors : tuple of NMFFactors, one per ``k``
    """

    ks: np.ndarray
    relative_error: np.ndarray
    factors: tuple


# ---------------------------------------------------------------- checks ---

def _as_coefficients(X) -> np.ndarray:
    try:
        X = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"X must be a real array: {exc}") from None
    if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] < 1:
        raise InputError(f"X must have shape (P, K) with P, K >= 1, got {X.shape}")
    if not np.isfinite(X).all():
        raise InputError("X contains NaN or Inf")
    if (X < 0).any():
        raise InputError("X must be non-negative (NNLS coefficients)")
    if not (X > 0).any():
        raise InputError("X is all zeros: nothing to factor")
    return X


def _subsample(n_rows: int, max_points, seed) -> np.ndarray:
    if max_points is None or int(max_points) >= n_rows:
        return np.arange(n_rows, dtype=np.int64)
    m = int(max_points)
    if m < 1:
        raise InputError(f"max_points must be >= 1, got {max_points}")
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n_rows, m, replace=False)).astype(np.int64)


def _check_k(k, X: np.ndarray) -> int:
    try:
        k = int(k)
    except (TypeError, ValueError):
        raise InputError(f"k must be a positive integer, got {k!r}") from None
    if not 1 <= k <= min(X.shape):
        raise InputError(f"k must be in [1, min(P, K)] = [1, {min(X.shape)}], got {k}")
    return k


# ------------------------------------------------------------------- NMF ---

def _one_blas_thread(func):
    """Run ``func`` with BLAS on one thread: the same bits wherever it runs.

    BLAS splits its reductions by thread count (a Dask worker runs with
    ``OMP_NUM_THREADS=1``, this process with one thread a core), and the NMF
    and its refit are iterations that carry the last bits on: a factor fitted
    on a worker differed from the same fit here by ~1e-12 (measured). The
    products here are small (k x K blocks); one thread costs little.
    """
    import functools

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        from threadpoolctl import threadpool_limits

        with threadpool_limits(limits=1, user_api="blas"):
            return func(*args, **kwargs)

    return wrapper


@_one_blas_thread
def _nmf_kernel(X: np.ndarray, k: int, seed: int, max_iter: int, tol: float):
    from sklearn.decomposition import NMF
    from sklearn.exceptions import ConvergenceWarning

    model = NMF(n_components=k, init="nndsvda", solver="cd", beta_loss="frobenius", tol=tol, max_iter=max_iter,
                random_state=seed)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        W = model.fit_transform(X)
    converged = not any(issubclass(w.category, ConvergenceWarning) for w in caught)
    H = model.components_.astype(np.float64)
    W = W.astype(np.float64)
    # scale: rows of H sum to 1 (W absorbs the scale); order by total weight
    scale = H.sum(axis=1)
    live = scale > 0
    H[live] /= scale[live, None]
    W[:, live] *= scale[live]
    W[:, ~live] = 0.0
    order = np.argsort(-W.sum(axis=0), kind="stable")
    return W[:, order], H[order], int(model.n_iter_), converged


def nmf(X, k: int, *, seed: int = 0, max_points: int | None = None, max_iter: int = 1000,
        tol: float = 1e-6) -> NMFFactors:
    """Non-negative factorisation ``X ≈ W H`` of per-point BRDF coefficients (PAPER.md §4).

    Parameters
    ----------
    X : (P, K) array_like, >= 0
        Coefficient vectors (rows: surface points; :attr:`LumitexelFit.coeffs`).
    k : int
        Number of NMF bases, ``1 <= k <= min(P, K)``.
    seed : int, keyword-only
        ``random_state`` of the NMF and of the subsampling: same seed, same bytes.
    max_points : int, optional, keyword-only
        Fit on this many random rows (the paper: 5,000 / 2,000 points per
        face); the others get their weights from :func:`refit`.
    max_iter, tol : keyword-only
        scikit-learn's coordinate-descent limits (relative change of the
        error between iterations).

    Returns
    -------
    NMFFactors

    Notes
    -----
    ``min_{W, H >= 0} ||X - W H||_F^2`` by cyclic coordinate descent (Cichocki
    & Phan 2009; scikit-learn's ``solver="cd"``), initialised by NNDSVDa
    (Boutsidis & Gallopoulos 2008). Coordinate descent reaches ~1e-5 relative
    error on exactly rank-k data where multiplicative updates stall near
    ~1e-3 in the same iteration budget.
    """
    X = _as_coefficients(X)
    rows = _subsample(X.shape[0], max_points, seed)
    Xs = X[rows]
    k = _check_k(k, Xs)
    max_iter = int(max_iter)
    if max_iter < 1:
        raise InputError(f"max_iter must be >= 1, got {max_iter}")
    tol = float(tol)
    if not tol > 0:
        raise InputError(f"tol must be > 0, got {tol}")
    W, H, n_iter, converged = _nmf_kernel(Xs, k, int(seed), max_iter, tol)
    err = float(np.linalg.norm(Xs - W @ H) / np.linalg.norm(Xs))
    return NMFFactors(W, H, err, n_iter, converged, rows)


def nmf_error_curve(X, ks, *, seed: int = 0, max_points: int | None = 5000, max_iter: int = 1000,
                    tol: float = 1e-6) -> NMFCurve:
    """Relative NMF reconstruction error for each number of bases in ``ks`` (Figure 15).

    Parameters
    ----------
    X : (P, K) array_like, >= 0
    ks : iterable of int
        Numbers of bases (sorted, duplicates removed).
    seed, max_points, max_iter, tol : keyword-only
        As :func:`nmf`; every ``k`` uses the same points (default: 5,000
        random points, as the paper's dataset A).

    Returns
    -------
    NMFCurve
    """
    X = _as_coefficients(X)
    try:
        ks = sorted({int(k) for k in ks})
    except (TypeError, ValueError):
        raise InputError(f"ks must be integers, got {ks!r}") from None
    if not ks:
        raise InputError("ks is empty")
    rows = _subsample(X.shape[0], max_points, seed)
    Xs = X[rows]
    factors = []
    for k in ks:
        f = nmf(Xs, k, seed=seed, max_iter=max_iter, tol=tol)
        f.rows = rows
        factors.append(f)
    return NMFCurve(np.array(ks, dtype=np.int64), np.array([f.relative_error for f in factors]), tuple(factors))


def choose_k(curve: NMFCurve, *, tol: float = 0.01, rule: str = "within-tol") -> int:
    """Number of NMF bases from an error curve.

    Parameters
    ----------
    curve : NMFCurve
    tol : float, keyword-only
        ``rule="within-tol"``: the smallest ``k`` with
        ``error(k) <= min_k error + tol`` (absolute, in units of relative
        error: 0.01 = one percent of ``||X||_F``).
    rule : "within-tol" or "elbow", keyword-only
        ``"elbow"``: the ``k`` farthest below the chord joining the curve's
        first and last points, both axes scaled to [0, 1] (the "knee"); ties
        go to the smaller ``k``. Needs at least three points.

    Returns
    -------
    int
    """
    ks = np.asarray(curve.ks)
    err = np.asarray(curve.relative_error, dtype=np.float64)
    if ks.size == 0 or ks.size != err.size:
        raise InputError("curve has no points or mismatched ks / errors")
    if rule == "within-tol":
        tol = float(tol)
        if not (tol >= 0 and math.isfinite(tol)):
            raise InputError(f"tol must be finite and >= 0, got {tol}")
        return int(ks[np.flatnonzero(err <= err.min() + tol)[0]])
    if rule == "elbow":
        if ks.size < 3:
            raise InputError("the elbow rule needs at least three points on the curve")
        x = (ks - ks[0]) / (ks[-1] - ks[0])
        span = err[0] - err[-1]
        y = (err - err[-1]) / span if span > 0 else np.zeros_like(err)
        # chord from (0, 1) to (1, 0): y = 1 - x; distance below it
        below = (1.0 - x) - y
        return int(ks[int(np.argmax(below))])
    raise InputError(f"rule must be 'within-tol' or 'elbow', got {rule!r}")


def plot_error_curve(curve: NMFCurve, out_png, *, chosen_k: int | None = None, title: str | None = None,
                     label: str = "coefficients") -> None:
    """Write a PNG of relative reconstruction error against the number of NMF bases (Figure 15).

    Parameters
    ----------
    curve : NMFCurve
    out_png : str or os.PathLike
        Output file, written atomically.
    chosen_k : int, optional, keyword-only
        Marked with a vertical line.
    title : str, optional, keyword-only
    label : str, keyword-only
        Legend entry of the curve.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from faceskin.io.atomic import atomic_file

    fig = Figure(figsize=(5.0, 3.6), dpi=120, facecolor="white")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ax.plot(curve.ks, curve.relative_error, "o-", color="tab:blue", label=label)
    if chosen_k is not None:
        ax.axvline(int(chosen_k), color="tab:red", ls="--", lw=1, label=f"chosen k = {int(chosen_k)}")
    ax.set_xlabel("number of NMF basis BRDFs k")
    ax.set_ylabel(r"relative error $\|X - WH\|_F / \|X\|_F$")
    ax.set_ylim(bottom=0.0)
    ax.set_xticks(curve.ks if len(curve.ks) <= 16 else curve.ks[:: max(1, len(curve.ks) // 12)])
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(title or "NMF reconstruction error (cf. Weyrich et al. 2006, Fig. 15)", fontsize=9)
    fig.tight_layout()
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", facecolor="white")


# ---------------------------------------------------- data-space refit ---

@dataclass
class DataRefit:
    """The NMF basis refitted against the data (:func:`refit_basis_in_data_space`).

    Attributes
    ----------
    W : (P, k) float64, >= 0
        Weights of the points (the last ``W`` step, against ``H``).
    H : (k, K) float64, >= 0
        Rows sum to 1 (a zero row only for a component without weight).
    objective : (n_iter + 1,) float64
        ``f(W, H) = sum_p ||A_p H^T w_p - y_p||^2`` of the starting ``H``
        (with its own ``W`` step) and after every iteration; non-increasing.
    relative_residual : float
        ``sqrt(f / sum_p ||y_p||^2)`` at the end.
    """

    W: np.ndarray
    H: np.ndarray
    objective: np.ndarray
    relative_residual: float


_BETA_MAX = 4.0  # largest extrapolation step of the data-space refit


def _gram_nnls(Q, b):
    """``argmin_{w >= 0} w^T Q w - 2 b^T w`` of every problem: Q (P, k, k) PSD, b (P, k)."""
    from faceskin.fit.nnls import batched_nnls

    k = Q.shape[1]
    ridge = 1e-12 * np.maximum(np.trace(Q, axis1=1, axis2=2), 1e-300) / k
    R = np.linalg.cholesky(Q + ridge[:, None, None] * np.eye(k)).transpose(0, 2, 1)  # Q = R^T R
    rhs = np.linalg.solve(R.transpose(0, 2, 1), b[..., None])[..., 0]  # R^T z = b
    return batched_nnls(R, rhs, workers=1).x


def _h_step(W, G, b, K):
    """``argmin_{H >= 0} f(W, H)``: the ``k K``-variable NNLS on the normal matrix (module docstring)."""
    from scipy.optimize import nnls

    P, k = W.shape
    ww = (W[:, :, None] * W[:, None, :]).reshape(P, k * k)
    M = (ww.T @ G.reshape(P, K * K)).reshape(k, k, K, K).transpose(0, 2, 1, 3).reshape(k * K, k * K)
    M = 0.5 * (M + M.T)
    r = (W.T @ b).reshape(k * K)  # blocks j: sum_p w_pj b_p
    ridge = 1e-12 * max(float(np.trace(M)), 1e-300) / (k * K)
    L = np.linalg.cholesky(M + ridge * np.eye(k * K))
    z = np.linalg.solve(L, r)
    x, _ = nnls(L.T, z, maxiter=50 * k * K)
    return x.reshape(k, K)


def refit_basis_in_data_space(gram, rhs, H, *, y_sq=None, n_iter: int = 8, extrapolate: float = 0.5) -> DataRefit:
    """Refit the NMF basis ``H`` against the fit's data instead of the coefficients (module docstring).

    Parameters
    ----------
    gram : (P, K, K) array_like
        ``G_p = A_p^T A_p`` of each point's fit system (symmetric PSD).
    rhs : (P, K) array_like
        ``b_p = A_p^T y_p``.
    H : (k, K) array_like, >= 0
        Starting basis (:attr:`NMFFactors.H`).
    y_sq : (P,) array_like, optional, keyword-only
        ``||y_p||^2`` (only for the reported objective; default 0).
    n_iter : int, keyword-only
        Alternations of an ``H`` step and a ``W`` step (8).

    Returns
    -------
    DataRefit
    """
    try:
        G = np.asarray(gram, dtype=np.float64)
        b = np.asarray(rhs, dtype=np.float64)
        H = np.array(H, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"gram, rhs and H must be real arrays: {exc}") from None
    if G.ndim != 3 or G.shape[1] != G.shape[2] or G.shape[0] < 1:
        raise InputError(f"gram must have shape (P, K, K), got {G.shape}")
    P, K = G.shape[:2]
    if b.shape != (P, K):
        raise InputError(f"rhs must have shape {(P, K)}, got {b.shape}")
    if H.ndim != 2 or H.shape[1] != K or not 1 <= H.shape[0] <= K:
        raise InputError(f"H must have shape (k, {K}) with 1 <= k <= {K}, got {H.shape}")
    for name, a in (("gram", G), ("rhs", b), ("H", H)):
        if not np.isfinite(a).all():
            raise InputError(f"{name} contains NaN or Inf")
    if (H < 0).any():
        raise InputError("H must be non-negative")
    yy = np.zeros(P) if y_sq is None else np.asarray(y_sq, dtype=np.float64)
    if yy.shape != (P,) or not np.isfinite(yy).all():
        raise InputError(f"y_sq must be a finite array of shape ({P},), got {yy.shape}")
    if isinstance(n_iter, bool) or int(n_iter) != n_iter or int(n_iter) < 0:
        raise InputError(f"n_iter must be an integer >= 0, got {n_iter!r}")
    extrapolate = float(extrapolate)
    if not (math.isfinite(extrapolate) and extrapolate >= 0):
        raise InputError(f"extrapolate must be finite and >= 0, got {extrapolate}")
    return _data_refit_kernel(G, b, H, yy, int(n_iter), extrapolate)


@_one_blas_thread
def _data_refit_kernel(G, b, H, yy, n_iter, extrapolate):
    K = G.shape[1]

    def w_step(H):
        """``argmin_W f(W, H)`` and ``f`` there (from the k x k Grams, one pass over G)."""
        live = H.sum(axis=1) > 0
        W = np.zeros((G.shape[0], H.shape[0]))
        if not live.any():  # every row vanished (an extrapolated step can do that): W = 0
            return W, float(yy.sum())
        Hl = H[live]
        P, kl = G.shape[0], Hl.shape[0]
        GH = (G.reshape(P * K, K) @ Hl.T).reshape(P, K, kl)  # G_p H^T as one matrix product
        Q = (GH.transpose(0, 2, 1).reshape(P * kl, K) @ Hl.T).reshape(P, kl, kl)  # (P, k, k): H G_p H^T
        Q = 0.5 * (Q + Q.transpose(0, 2, 1))
        r = b @ Hl.T
        w = _gram_nnls(Q, r)
        W[:, live] = w
        f = float(np.einsum("pj,pjl,pl->", w, Q, w) - 2.0 * np.einsum("pj,pj->", w, r) + yy.sum())
        return W, f

    def unit_rows(H):
        scale = H.sum(axis=1)
        live = scale > 0
        H[live] /= scale[live, None]
        return H

    W, f = w_step(H)
    obj = [f]
    beta, beta_max = extrapolate, min(1.0, _BETA_MAX)
    for _ in range(n_iter):
        h_new = unit_rows(_h_step(W, G, b, K))
        w_new, f_new = w_step(h_new)
        if beta > 0:
            # extrapolation along the last step (Ang & Gillis 2019), kept only where it lowers f
            h_ex = unit_rows(np.maximum(h_new + beta * (h_new - H), 0.0))
            w_ex, f_ex = w_step(h_ex)
            if f_ex < f_new:
                h_new, w_new, f_new = h_ex, w_ex, f_ex
                beta = min(beta_max, 1.5 * beta)
                beta_max = min(_BETA_MAX, 1.1 * beta_max)
            else:
                beta_max = beta
                beta /= 2.0
        H, W = h_new, w_new
        obj.append(f_new)
    order = np.argsort(-W.sum(axis=0), kind="stable")  # as nmf: by decreasing total weight
    W, H = W[:, order], H[order]
    ysum = float(yy.sum())
    rel = float(np.sqrt(max(obj[-1], 0.0) / ysum)) if ysum > 0 else float("nan")
    return DataRefit(W=W, H=H, objective=np.array(obj), relative_residual=rel)


# ------------------------------------------------------------ new tables ---

def nmf_basis(H, basis: BRDFBasis, *, prefix: str = "nmf") -> BRDFBasis:
    """Tables of the NMF basis BRDFs: ``t'_j = sum_K H_jK t_K`` in the basis's own space (module docstring).

    Parameters
    ----------
    H : (k, K) array_like, >= 0
        NMF basis (:attr:`NMFFactors.H`), over the BRDFs of ``basis``.
    basis : BRDFBasis
        The original tables, stored in the fit space that produced the
        coefficients (disk-filtered for a refit, unfiltered for the model).
    prefix : str, keyword-only
        Names ``prefix0``, ``prefix1``, ...

    Returns
    -------
    BRDFBasis
        ``(1458000, k)`` float32 tables in ``basis.space``; ``metadata``
        records ``H`` and the source names.
    """
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    try:
        H = np.asarray(H, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"H must be a real array: {exc}") from None
    if H.ndim != 2 or H.shape[1] != basis.n_basis or H.shape[0] < 1:
        raise InputError(f"H must have shape (k, {basis.n_basis}) to match the basis, got {H.shape}")
    if not np.isfinite(H).all() or (H < 0).any():
        raise InputError("H must be finite and non-negative")
    out = np.empty((N_SAMPLES, H.shape[0]), dtype=np.float32)
    Ht = np.ascontiguousarray(H.T.astype(np.float32))
    for r0 in range(0, N_SAMPLES, _TABLE_ROWS):
        r1 = min(N_SAMPLES, r0 + _TABLE_ROWS)
        np.matmul(basis.tables[r0:r1], Ht, out=out[r0:r1])
    np.maximum(out, 0.0, out=out)  # float32 rounding of sums of non-negative terms stays >= 0; -0.0 -> 0
    meta = {"nmf_H": H.tolist(), "nmf_source_names": list(basis.names),
            "nmf_source_metadata_keys": sorted(basis.metadata)}
    if "disk_filter_sr" in basis.metadata:
        meta["disk_filter_sr"] = list(basis.metadata["disk_filter_sr"])
    return BRDFBasis(out, tuple(f"{prefix}{j}" for j in range(H.shape[0])), basis.space, meta)


def refit(wi_local, wo_local, reflectance, valid, basis: BRDFBasis, H, *, space: str = "cube-root",
          **fit_options) -> tuple[BRDFBasis, LumitexelFit]:
    """Refit every lumitexel by NNLS against the ``k`` NMF basis BRDFs (PAPER.md §4).

    Parameters
    ----------
    wi_local, wo_local, reflectance, valid
        The lumitexels, as :func:`faceskin.fit.specular.fit_lumitexels`.
    basis : BRDFBasis
        The (disk-filtered) basis the coefficients were fitted over;
        converted to ``space`` first if stored in the other one.
    H : (k, K) array_like
        NMF basis over ``basis`` (:attr:`NMFFactors.H`).
    space : "cube-root" or "linear", keyword-only
        The fit space of the coefficients that were factored.
    **fit_options
        Keyword options of :func:`~faceskin.fit.specular.fit_lumitexels`
        (``interpolation``, ``eta``, ``cosine_in_data``, ``weights``,
        ``chunk_size``, ``tol``, ``max_iter``, ``workers``, ``progress``).

    Returns
    -------
    nmf_fit_basis : BRDFBasis
        The ``k`` combined tables used (names ``nmf0..``).
    fit : LumitexelFit
        ``coeffs`` (P, k): the per-point weights over them.
    """
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    if space not in SPACES:
        raise InputError(f"space must be one of {SPACES}, got {space!r}")
    small = nmf_basis(H, basis.to_space(space))
    fit = fit_lumitexels(wi_local, wo_local, reflectance, valid, small, space=space, **fit_options)
    return small, fit
