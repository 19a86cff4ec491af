"""Batched non-negative least squares: many small independent problems ``min ||A_p x - y_p||^2, x >= 0``.

The solver of the surface BRDF fit (:mod:`faceskin.fit.specular` builds the lumitexel systems; the
data-space NMF refit of :mod:`faceskin.fit.basis` solves its W steps here too).

Algorithm
---------
:func:`batched_nnls` solves many small independent problems
``min ||A_p x - y_p||^2, x >= 0`` (``A_p`` ``(n, K)``, ``n`` ~ 900, ``K`` = 59):
the Lawson-Hanson active-set algorithm [1]_ run on the normal equations (as in
Bro & de Jong's FNNLS [2]_): with ``G = A^T A`` (``K x K``) and ``c = A^T y``
formed once per problem (``n K (K + 1)`` flops, the dominant cost), each
active-set step costs ``O(|P|^2)`` instead of ``O(n |P|)``. Conditioning: the
basis matrices have condition numbers ~1e5, so ``G`` has ~1e10 -- fine in
float64 (relative precision of the normal equations ~1e-6; the Cholesky is
backward stable, so the normal-equation residual, and with it the objective,
stays at rounding level: ``f(x) - f* <= eps^2 ||G||^2 ||x||^2 / lambda_min``).
Safeguards:

1. The Cholesky factor of ``G_PP`` is grown one column at a time; a column
   whose new pivot ``d = G_jj - ||L^-1 G_Pj||^2`` is below ``1e-12 G_jj``
   (sine of its angle to the span of the passive columns below 1e-6: rank
   deficiency) is rejected for this step, as Lawson-Hanson's column test does;
   a column whose first least-squares value is not positive is rejected too.
2. One step of corrected semi-normal equations (Björck [3]_) refines the
   solution on the final passive set from the float64 ``A`` (``4 n |P|`` flops).
3. The Karush-Kuhn-Tucker conditions are checked on ``g = A^T (y - A x)``
   computed from ``A`` itself: ``g_j / ||a_j|| <= 1e-8 ||y||`` off the passive
   set and ``|g_j| / ||a_j|| <= 1e-8 ||y||`` on it, and the condition number
   of the passive columns is estimated (power / inverse-power iteration on
   ``G_PP``). A problem that fails the check, or whose passive columns have a
   condition estimate above 1e6 (the normal equations' relative accuracy
   ``eps cond^2`` would be worse than ~1e-4), is solved again from scratch by
   the same active-set algorithm with every subproblem solved on ``A_P`` by
   LAPACK least squares (SVD; the "QR form", rank revealing), which needs no
   normal equations; the lower of the two objectives (both computed from
   ``A``) is kept. On the default basis's systems (condition estimates of the
   passive columns ~1e2-1e4) the fallback is practically never taken; tests
   match scipy.optimize.nnls's objective to 1e-6 up to ``cond(A) = 1e9``.

Mixed precision (the default path)
----------------------------------
Every problem is first tried by :func:`faceskin.fit.nnls_mixed.solve_mixed`:
the active set found on a float32 Gram matrix, then completed and verified
in float64 from ``A``; a problem that fails that verification (or whose data
do not fit float32) is solved again by the float64 path above
(``NNLSResult.float64_gram``).

The input check is free: a NaN, Inf or overflowing entry makes a diagonal of
``G`` (or ``||y||^2``, computed as one more row of the Gram matrix) non-finite.

Problems run in parallel on Python threads over the problem index (the
kernels release the GIL), like :mod:`faceskin.model.brdf`.

Modules
-------
The kernels it runs live in three modules below this one:
:mod:`faceskin.fit.normal_equations` (the Gram matrix, the passive set's
Cholesky factor, the corrected semi-normal-equations step, the exact
gradient, the condition estimate), :mod:`faceskin.fit.active_set`
(Lawson-Hanson on the normal equations and on ``A``, the KKT test) and
:mod:`faceskin.fit.nnls_mixed` (the mixed-precision stage). This module holds
the float64 path of one problem, the loop over a batch, the results and the
public API.

References
----------
.. [1] C. L. Lawson, R. J. Hanson, "Solving Least Squares Problems", SIAM
   1995, ch. 23 (algorithm NNLS).
.. [2] R. Bro, S. de Jong, "A fast non-negativity-constrained least squares
   algorithm", J. Chemometrics 11 (1997) 393-401.
.. [3] Å. Björck, "Stability analysis of the method of seminormal equations
   for linear least squares problems", Linear Algebra Appl. 88/89 (1987).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass

import numba
import numpy as np

from faceskin._parallel import parallel_for, positive_int, resolve_workers
from faceskin.errors import InputError
from faceskin.fit.active_set import KKT_TOL, kkt_violation, lh_lstsq, lh_normal
from faceskin.fit.nnls_mixed import lh_exact, solve_mixed
from faceskin.fit.normal_equations import (
    COND_MAX,
    DEP_TOL,
    chol_rebuild,
    condition_estimate,
    csne_step,
    gram,
    residual_gradient,
)
from faceskin.model.checks import as_real, finite, nonnegative

__all__ = ["NNLSResult", "STATUS", "WarmStart", "batched_nnls", "check_tolerance", "dense_problems", "gram",
           "load_transposed", "solve_rows", "warm_started_nnls"]  # gram: faceskin.fit.normal_equations's

STATUS = {
    0: "converged (normal equations)",
    1: "converged (least-squares fallback)",
    2: "iteration limit reached",
    3: "KKT conditions not met to tolerance",
    4: "no usable samples (x = 0)",
    5: "non-finite or overflowing input (x = 0)",
}
"""Meaning of the per-problem ``status`` codes."""

_PARALLEL_MIN = 64  # fewer problems than this run on the calling thread


# ------------------------------------------------------------------ threads ---

def _parallel_problems(kernel, n_problems: int, args: tuple, workers: int) -> None:
    """Run ``kernel(*args, start, stop)`` over problems ``[0, n_problems)`` on threads (nogil kernels)."""
    parallel_for(kernel, n_problems, args, workers, min_items=_PARALLEL_MIN)


# ---------------------------------------------------- one problem, float64 ---

@numba.njit(cache=True, nogil=True)
def _solve_one(At, yv, nv, K, tol, max_iter, G, c, x, pidx, inpass, rejected, L, z, w, g, col_norm, r, v, u):
    """Solve one problem: ``At`` (Kp, nv) holds ``A^T`` in rows ``0..K-1`` and ``y`` (also ``yv``) in row ``K``.

    Returns ``(rnorm, status, n_iter, n_active, cond)``.
    """
    # row K of At is y: the Gram of the augmented matrix holds c = A^T y in column K and ||y||^2
    gram(At, G)
    for k in range(K):
        c[k] = G[k, K]
    y_norm = math.sqrt(G[K, K]) if G[K, K] > 0.0 else 0.0
    if not math.isfinite(G[K, K]):
        y_norm = math.nan
    # a NaN / Inf (or an overflowing) entry anywhere makes a diagonal of G or ||y|| non-finite:
    # the input check costs no extra pass over A
    finite = math.isfinite(y_norm)
    for k in range(K):
        finite = finite and math.isfinite(G[k, k])
    if not finite:
        for k in range(K):
            x[k] = 0.0
        return math.nan, 5, 0, 0, 0.0
    for k in range(K):
        col_norm[k] = math.sqrt(G[k, k]) if G[k, k] > 0.0 else 0.0
    npass, n_iter, limit = lh_normal(G, c, K, y_norm, tol, max_iter, x, pidx, inpass, rejected, L, z, w,
                                      col_norm, DEP_TOL)
    # one corrected semi-normal-equations step on the passive set (Björck 1987):
    # r = y - A_P x_P, dz = (R^T R)^-1 A_P^T r with the Cholesky factor R = L^T
    if npass > 0:
        csne_step(At, yv, nv, x, pidx, npass, L, z, r)
    f = residual_gradient(At, yv, nv, K, x, r, g)
    cond = condition_estimate(G, pidx, npass, L, v, u)
    kkt_ok = kkt_violation(g, x, K, col_norm, y_norm) <= KKT_TOL
    status = 0 if kkt_ok and not limit else (2 if limit else 3)
    if status != 0 or cond > COND_MAX:
        # the normal equations are not trusted: the active-set algorithm again on A itself
        x2 = z[K:]
        _, n_iter2, limit2 = lh_lstsq(At, yv, nv, K, y_norm, tol, max_iter, x2, pidx, inpass, rejected, z, w,
                                       col_norm, r)
        f2 = residual_gradient(At, yv, nv, K, x2, r, g)
        n_iter += n_iter2
        kkt2_ok = kkt_violation(g, x2, K, col_norm, y_norm) <= KKT_TOL
        if f2 <= f or limit:  # the lower objective wins (both are computed from A)
            for k in range(K):
                x[k] = x2[k]
            f = f2
            status = 1 if kkt2_ok and not limit2 else (2 if limit2 else 3)
        # passive set and factor of the final x, for the condition estimate
        npass = 0
        for k in range(K):
            if x[k] > 0.0:
                pidx[npass] = k
                npass += 1
        npass = chol_rebuild(G, pidx, npass, L, DEP_TOL)
        cond = condition_estimate(G, pidx, npass, L, v, u)
    n_active = 0
    for k in range(K):
        if x[k] > 0.0:
            n_active += 1
    return math.sqrt(max(f, 0.0)), status, n_iter, n_active, cond


# ------------------------------------------------------------------- batch ---

@numba.njit(cache=True, nogil=True)
def load_transposed(T, rows, s, yall, o0, nv, K, At):
    """``At[:K, :nv] = (s_q T[rows[q]])^T``, ``At[K] = y``, rows ``K+1..`` zero (float32 or float64 ``At``).

    ``rows`` empty: sample ``q`` is row ``q`` of ``T``; ``s`` empty: no row scale.
    """
    ident = rows.size == 0
    unit = s.size == 0
    dt = At.dtype.type
    for i in range(nv):
        q = o0 + i
        row = q if ident else rows[q]
        sq = 1.0 if unit else s[q]
        for k in range(K):
            At[k, i] = dt(sq * T[row, k])
        At[K, i] = dt(yall[q])
    for k in range(K + 1, At.shape[0]):
        for i in range(nv):
            At[k, i] = dt(0.0)


@numba.njit(cache=True, nogil=True)
def _solve_range(T, rows, s, yall, off, K, tol, max_iter, mixed, x_out, rnorm, status, n_iter, n_active, cond,
                 f64_gram, start, stop):
    """Problems ``start..stop``: problem ``p`` has samples ``off[p]..off[p+1]``.

    Sample ``q`` is the row ``T[rows[q]]`` (float32 or float64, ``K`` values;
    ``rows`` empty: row ``q``) scaled by ``s[q]`` (``s`` empty: 1), with
    right-hand side ``yall[q]``. ``mixed``: try the mixed-precision solver
    first (:func:`solve_mixed`); ``f64_gram[p]`` records where the float64
    Gram matrix was used.
    """
    if stop <= start:
        return
    kp = (K + 1 + 3) // 4 * 4  # K columns, then y, padded to the Gram kernel's 4 x 4 blocks
    nmax = 1
    for p in range(start, stop):
        nmax = max(nmax, off[p + 1] - off[p])
    buf = np.zeros(kp * nmax)
    buf32 = np.zeros(kp * nmax, dtype=np.float32)
    r = np.empty(nmax)
    G = np.empty((kp, kp))
    G32 = np.empty((kp, kp), dtype=np.float32)
    G64 = np.empty((K, K))
    c = np.empty(K)
    c64 = np.empty(K)
    x = np.empty(K)
    pidx = np.empty(K, dtype=np.int64)
    hv = np.empty(K + 1, dtype=np.int64)
    inpass = np.empty(K, dtype=np.bool_)
    rejected = np.empty(K, dtype=np.bool_)
    have = np.empty(K, dtype=np.bool_)
    L = np.zeros((K + 1, K))  # factor, then the reciprocal pivots (chol_append)
    z = np.empty(2 * K)
    w = np.empty(K)
    g = np.empty(K)
    col_norm = np.empty(K)
    v = np.empty(K)
    u = np.empty(K)
    for p in range(start, stop):
        o0 = off[p]
        nv = off[p + 1] - o0
        f64_gram[p] = False
        if nv == 0:
            for k in range(K):
                x_out[p, k] = 0.0
            rnorm[p] = 0.0
            status[p] = 4
            n_iter[p] = 0
            n_active[p] = 0
            cond[p] = 0.0
            continue
        At = buf[:kp * nv].reshape(kp, nv)
        load_transposed(T, rows, s, yall, o0, nv, K, At)
        ok = False
        if mixed:
            ok, rn, it, na, cn = solve_mixed(At, nv, K, tol, max_iter, buf32[:kp * nv].reshape(kp, nv), G32, G, c,
                                              x, pidx, inpass, rejected, L, z, w, g, col_norm, r, v, u, G64, c64,
                                              have, hv)
            st = 0
        if not ok:
            f64_gram[p] = True
            rn, st, it, na, cn = _solve_one(At, At[K], nv, K, tol, max_iter, G, c, x, pidx, inpass, rejected, L, z,
                                            w, g, col_norm, r, v, u)
        for k in range(K):
            x_out[p, k] = x[k]
        rnorm[p] = rn
        status[p] = st
        n_iter[p] = it
        n_active[p] = na
        cond[p] = cn


# ----------------------------------------------------------------- results ---

@dataclass
class NNLSResult:
    """Solutions of a batch of NNLS problems ``min ||W^(1/2) (A_p x - b_p)||, x >= 0``.

    Attributes
    ----------
    x : (P, K) float64, >= 0
    rnorm : (P,) float64
        Residual 2-norm ``||W^(1/2) (A_p x - b_p)||`` over the used samples
        (scipy's ``rnorm``); the objective is ``rnorm**2``.
    status : (P,) int8
        :data:`STATUS` codes.
    n_iter : (P,) int32
        Active-set iterations (normal-equation pass plus any fallback).
    n_active : (P,) int32
        Number of positive coefficients (the passive set).
    condition : (P,) float64
        Estimated 2-norm condition number of the weighted passive columns
        ``A_P`` (power / inverse-power iteration on ``A_P^T A_P``; a lower
        bound, typically within a factor 2). 0 when ``x = 0``.
    n_samples : (P,) int32
        Samples used (valid, positive weight).
    float64_gram : (P,) bool
        The problem was solved with the float64 Gram matrix: the
        mixed-precision solver's float64 verification failed (KKT violation,
        iteration limit, condition estimate above 1e6) or the data do not fit
        float32 (:mod:`faceskin.fit.nnls_mixed`). False: its float32 active set, completed
        and verified in float64, was the answer.
    """

    x: np.ndarray
    rnorm: np.ndarray
    status: np.ndarray
    n_iter: np.ndarray
    n_active: np.ndarray
    condition: np.ndarray
    n_samples: np.ndarray
    float64_gram: np.ndarray

    @property
    def objective(self) -> np.ndarray:
        """(P,) float64 ``rnorm**2``."""
        return self.rnorm * self.rnorm

    @classmethod
    def concatenate(cls, parts) -> NNLSResult:
        parts = list(parts)
        if not parts:
            raise InputError("no NNLS problems were given")
        return cls(*(np.concatenate([getattr(q, name) for q in parts]) for name in cls.__dataclass_fields__))


def _empty_results(P: int, K: int):
    return (np.empty((P, K)), np.empty(P), np.empty(P, dtype=np.int8), np.empty(P, dtype=np.int32),
            np.empty(P, dtype=np.int32), np.empty(P))


def solve_rows(T, rows, s, y, off, K, tol, max_iter, workers, what="A", mixed=True) -> NNLSResult:
    """Solve problem ``p`` on samples ``off[p]..off[p+1]``: rows ``T[rows[q]] * s[q]`` (empty ``rows`` / ``s``:
    row ``q`` / scale 1), right-hand sides ``y[q]``."""
    P = off.size - 1
    x, rnorm, status, n_iter, n_active, cond = _empty_results(P, K)
    f64 = np.empty(P, dtype=np.bool_)
    _parallel_problems(_solve_range, P, (T, rows, s, y, off, int(K), float(tol), int(max_iter), bool(mixed), x,
                                         rnorm, status, n_iter, n_active, cond, f64), workers)
    bad = np.flatnonzero(status == 5)
    if bad.size:
        raise InputError(f"{what} contains NaN or Inf (or values whose squares overflow) in {bad.size} problem(s), "
                         f"first: problem {int(bad[0])}")
    return NNLSResult(x, rnorm, status, n_iter, n_active, cond, np.diff(off).astype(np.int32), f64)


# ------------------------------------------------------------ batched NNLS ---

def check_tolerance(tol, max_iter, K):
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        raise InputError(f"tol must be a number, got {tol!r}") from None
    if not (0.0 < tol < 1.0):
        raise InputError(f"tol must be in (0, 1), got {tol}")
    if max_iter is None:
        max_iter = 3 * K
    return tol, positive_int(max_iter, "max_iter")


def dense_problems(A, b, weights=None, valid=None):
    """A dense batch ``(A, b, weights, valid)`` of :func:`batched_nnls`, validated, in :func:`solve_rows`'s layout.

    Returns ``(T, rows, s, y, off, K)``, the first six arguments of
    :func:`solve_rows`: problem ``p`` is rows ``T[rows[q]] * s[q]`` with
    right-hand sides ``y[q]`` for ``q`` in ``off[p]..off[p+1]`` (``rows`` and
    ``s`` empty when every sample is used unscaled).
    """
    A = as_real(A, "A", keep_float32=True)
    b = as_real(b, "b")
    if A.ndim != 3:
        raise InputError(f"A must have shape (P, n, K), got {A.shape}")
    P, n, K = A.shape
    if K < 1:
        raise InputError(f"A must have at least one column (K >= 1), got shape {A.shape}")
    if b.shape != (P, n):
        raise InputError(f"b must have shape {(P, n)} to match A {A.shape}, got {b.shape}")
    T = np.ascontiguousarray(A.reshape(P * n, K))
    if valid is None and weights is None:  # every sample, unscaled: no index / scale arrays
        y = np.ascontiguousarray(b.reshape(P * n))
        if not np.isfinite(y).all():
            raise InputError("b contains NaN or Inf in used samples")
        off = np.arange(0, P * n + 1, n, dtype=np.int64) if n > 0 else np.zeros(P + 1, dtype=np.int64)
        return T, np.empty(0, dtype=np.int64), np.empty(0), y, off, K
    use = np.ones((P, n), dtype=bool)
    if valid is not None:
        valid = np.asarray(valid)
        if valid.shape != (P, n) or valid.dtype != np.bool_:
            raise InputError(f"valid must be a boolean array of shape {(P, n)}, got {valid.dtype} {valid.shape}")
        use &= valid
    wts = None
    if weights is not None:
        wts = as_real(weights, "weights")
        if wts.shape != (P, n):
            raise InputError(f"weights must have shape {(P, n)}, got {wts.shape}")
        if not np.isfinite(wts[use]).all() or (wts[use] < 0).any():
            raise InputError("weights must be finite and non-negative (in valid samples)")
        use &= wts > 0
    rows = np.flatnonzero(use.ravel())
    counts = use.sum(axis=1)
    off = np.zeros(P + 1, dtype=np.int64)
    np.cumsum(counts, out=off[1:])
    s = np.sqrt(wts.ravel()[rows]) if wts is not None else np.ones(rows.size)
    y = b.ravel()[rows] * s
    if not np.isfinite(y).all():
        raise InputError("b contains NaN or Inf in used samples")
    return T, rows.astype(np.int64), np.ascontiguousarray(s), np.ascontiguousarray(y), off, K


def batched_nnls(A, b=None, *, weights=None, valid=None, tol: float = 1e-10, max_iter: int | None = None,
                 workers=None) -> NNLSResult:
    """Solve many small independent non-negative least-squares problems.

    ``x_p = argmin_{x >= 0} sum_i w_pi (A_p x - b_p)_i^2`` for every problem
    ``p``: Lawson-Hanson on the normal equations with a least-squares fallback
    (module docstring). The optimum is scipy.optimize.nnls's (to rounding).

    Parameters
    ----------
    A : (P, n, K) array_like, or an iterable of chunks
        Problem matrices (float32 is used as it is, anything else as float64).
        With ``b=None``, an iterable of tuples ``(A_c, b_c)``,
        ``(A_c, b_c, weights_c)`` or ``(A_c, b_c, weights_c, valid_c)``
        (``weights_c``/``valid_c`` may be None), each a dense batch of
        ``(P_c, n_c, K)``: the chunks are solved one after another (only one
        chunk in memory) and the results concatenated.
    b : (P, n) array_like
        Right-hand sides.
    weights : (P, n) array_like, optional, keyword-only
        Non-negative per-sample weights (the rows are scaled by ``sqrt(w)``);
        weight 0 drops the sample.
    valid : (P, n) bool array, optional, keyword-only
        Samples to use (False: flagged invalid, left out).
    tol : float, keyword-only
        Optimality tolerance: the active set stops growing when every free
        variable's gradient satisfies ``a_j^T r <= tol ||a_j|| ||b||`` (the
        objective then cannot drop by more than ``tol^2 ||b||^2`` per
        variable).
    max_iter : int, optional, keyword-only
        Active-set iterations per problem (default ``3 K``, as scipy).
    workers : int or None, keyword-only
        Threads (None: all cores).

    Returns
    -------
    NNLSResult
        ``x`` (P, K), ``rnorm``, ``status``, ``n_iter``, ``n_active``,
        ``condition``, ``n_samples``.

    Raises
    ------
    InputError
        Bad shapes, NaN / Inf, negative weights, bad options.

    Examples
    --------
    >>> import numpy as np
    >>> A = np.array([[[1.0, 0.0], [1.0, 0.0], [0.0, 1.0]]])
    >>> batched_nnls(A, np.array([[2.0, 1.0, 1.0]])).x
    array([[1.5, 1. ]])
    """
    workers = resolve_workers(workers)
    if b is None:
        if isinstance(A, np.ndarray):
            raise InputError("b is required when A is an array (pass chunks as an iterable of (A_c, b_c) tuples)")
        if weights is not None or valid is not None:
            raise InputError("with chunks, pass weights / valid inside each chunk tuple")
        return NNLSResult.concatenate(_iter_chunks(A, tol, max_iter, workers))
    T, rows, s, y, off, K = dense_problems(A, b, weights, valid)
    tol, max_iter = check_tolerance(tol, max_iter, K)
    return solve_rows(T, rows, s, y, off, K, tol, max_iter, workers)


def _iter_chunks(chunks, tol, max_iter, workers) -> Iterator[NNLSResult]:
    if not isinstance(chunks, Iterable):
        raise InputError(f"A must be an array or an iterable of (A_c, b_c, ...) chunks, got {type(chunks).__name__}")
    K0 = None
    for i, chunk in enumerate(chunks):
        if not isinstance(chunk, tuple) or not 2 <= len(chunk) <= 4:
            raise InputError(f"chunk {i} must be a tuple (A_c, b_c[, weights_c[, valid_c]])")
        a_c, b_c, w_c, v_c = (*chunk, None, None)[:4]
        T, rows, s, y, off, K = dense_problems(a_c, b_c, w_c, v_c)
        if K0 is not None and K != K0:
            raise InputError(f"chunk {i} has {K} columns, earlier chunks {K0}")
        K0 = K
        tl, mi = check_tolerance(tol, max_iter, K)
        yield solve_rows(T, rows, s, y, off, K, tl, mi, workers, what=f"A (chunk {i})")


@dataclass(frozen=True)
class WarmStart:
    """The result of :func:`warm_started_nnls`.

    Attributes
    ----------
    x : (K,) float64
        The solution.
    objective : float
        ``||A x - b||^2``, computed in float64 from ``A`` itself.
    kkt_violation : float
        Largest relative violation of the KKT conditions, ``max_j |g_j| / (||a_j|| ||b||)``
        over the free variables and ``max_j g_j / (||a_j|| ||b||)`` over the bound ones
        (``g = A^T (b - A x)``); 0 at the optimum.
    n_iter : int
        Active-set iterations.
    hit_limit : bool
        ``max_iter`` was reached before the KKT test passed.
    """

    x: np.ndarray
    objective: float
    kkt_violation: float
    n_iter: int
    hit_limit: bool


def warm_started_nnls(A, b, x0, *, tol: float = 1e-10, max_iter: int | None = None) -> WarmStart:
    """One NNLS problem ``argmin_{x >= 0} ||A x - b||``, started from ``x0``.

    The second stage of the mixed-precision solver (:mod:`faceskin.fit.nnls_mixed`), which
    :func:`batched_nnls` starts from its float32 pass: Lawson-Hanson in float64
    with the positive entries of ``x0`` as the first passive set, one
    corrected semi-normal-equations step per iteration (Björck 1987) and the
    exact gradient. Columns are added and dropped until the KKT conditions
    hold, so a wrong start costs iterations, not accuracy. For refits that
    start from a previous solution.

    Parameters
    ----------
    A : (n, K) array_like
    b : (n,) array_like
    x0 : (K,) array_like
        Non-negative start.
    tol, max_iter : as :func:`batched_nnls`.
    """
    A = finite(A, "A")
    if A.ndim != 2 or A.shape[0] < 1 or A.shape[1] < 1:
        raise InputError(f"A must be a non-empty (n, K) matrix, got shape {A.shape}")
    n, K = A.shape
    b = finite(b, "b")
    x = nonnegative(x0, "x0").copy()
    if b.shape != (n,) or x.shape != (K,):
        raise InputError(f"b must have shape ({n},) and x0 ({K},), got {b.shape} and {x.shape}")
    tol, max_iter = check_tolerance(tol, max_iter, K)
    kp = (K + 1 + 3) // 4 * 4
    At = np.zeros((kp, n))
    At[:K] = A.T
    At[K] = b
    col_norm = np.linalg.norm(A, axis=0)
    g = np.empty(K)
    _, n_iter, limit, f, y_norm = lh_exact(
        At, n, K, tol, max_iter, x, np.empty(K, np.int64), np.empty(K, bool), np.empty(K, bool), np.zeros((K + 1, K)),
        np.empty(2 * K), g, np.empty(n), np.empty((K, K)), np.empty(K), np.empty(K, bool), np.empty(K + 1, np.int64),
        col_norm)
    return WarmStart(x=x, objective=float(f), kkt_violation=float(kkt_violation(g, x, K, col_norm, y_norm)),
                     n_iter=int(n_iter), hit_limit=bool(limit))
