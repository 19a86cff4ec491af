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
The Gram matrix is the dominant cost, so it is first formed in float32 (twice
the FMA lanes, half the bytes; benchmarks/fit.py) -- but float32 alone is not
enough: ``cond(G) ~ 1e10 > 1 / eps_float32``. It is used only to *find* the
active set:

1. float32 ``G32 = [A y]^T [A y]`` (from a float32 copy of the float64 ``A^T``);
   Lawson-Hanson on it (in float64 arithmetic) with the gradient threshold
   raised to ``max(tol, 1e-7)`` and the dependence threshold to ``1e-7``
   (below those the float32 entries are rounding noise).
2. Lawson-Hanson again in float64, warm-started from that solution
   (:func:`_lh_exact`): the Gram entries of the passive columns are computed
   in float64 from ``A`` (``n`` flops each, only for columns that enter), and
   every outer iteration takes one corrected semi-normal-equations step and
   then the full float64 gradient ``A^T (y - A x)`` from ``A`` -- so columns
   the float32 pass missed or wrongly kept are added / dropped here, and the
   stopping test is the exact one.
3. The result is accepted when the KKT check on that float64 gradient passes
   (tolerance as above), the iteration limit was not hit and the passive
   columns' condition estimate is below 1e6; otherwise (and when the data
   do not fit float32's range) the problem is solved again by the float64
   path above (``NNLSResult.float64_gram``). On the default basis's dome
   systems no problem needed it (benchmarks/fit.py).

The input check is free: a NaN, Inf or overflowing entry makes a diagonal of
``G`` (or ``||y||^2``, computed as one more row of the Gram matrix) non-finite.

Problems run in parallel on Python threads over the problem index (the
kernels release the GIL), like :mod:`faceskin.model.brdf`.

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
from faceskin.model.checks import as_real, finite, nonnegative

__all__ = ["NNLSResult", "STATUS", "WarmStart", "batched_nnls", "check_tolerance", "dense_problems", "gram",
           "load_transposed", "solve_rows", "warm_started_nnls"]

STATUS = {
    0: "converged (normal equations)",
    1: "converged (least-squares fallback)",
    2: "iteration limit reached",
    3: "KKT conditions not met to tolerance",
    4: "no usable samples (x = 0)",
    5: "non-finite or overflowing input (x = 0)",
}
"""Meaning of the per-problem ``status`` codes."""

_FAST = {"reassoc", "contract"}
_DEP_TOL = 1e-12  # relative Cholesky pivot below which a column counts as dependent
_DEP_TOL32 = 1e-7  # the same on the float32 Gram matrix (its entries carry relative errors ~1e-7)
_TOL32 = 1e-7  # smallest relative gradient the float32 pass acts on (below that it is rounding noise)
_KKT_TOL = 1e-8  # relative KKT violation that sends a problem to the fallback
_COND_MAX = 1e6  # condition estimate of A_P above which the normal equations are not trusted
_PARALLEL_MIN = 64  # fewer problems than this run on the calling thread


# ------------------------------------------------------------------ threads ---

def _parallel_problems(kernel, n_problems: int, args: tuple, workers: int) -> None:
    """Run ``kernel(*args, start, stop)`` over problems ``[0, n_problems)`` on threads (nogil kernels)."""
    parallel_for(kernel, n_problems, args, workers, min_items=_PARALLEL_MIN)


# ---------------------------------------------------- dense linear algebra ---

@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def gram(At, G):
    """``G = At At^T`` for ``At`` (Kp, n), ``Kp % 4 == 0``: 4 x 4 register blocks, dot products over n.

    ``At`` and ``G`` are both float64 or both float32 (sums in that precision).

    Only the upper blocks are computed, then mirrored: ``n Kp (Kp + 4) / 2``
    multiply-adds. The 16 accumulators vectorise over ``n`` (AVX2 FMA; about
    OpenBLAS's dsyrk or faster at 59 x 900: benchmarks/fit.py, part c).
    """
    kp, n = At.shape
    zero = At.dtype.type(0)  # accumulate in the precision of At (float32: twice the lanes per FMA)
    for k in range(0, kp, 4):
        for m in range(k, kp, 4):
            s00 = s01 = s02 = s03 = zero
            s10 = s11 = s12 = s13 = zero
            s20 = s21 = s22 = s23 = zero
            s30 = s31 = s32 = s33 = zero
            for i in range(n):
                x0 = At[k, i]
                x1 = At[k + 1, i]
                x2 = At[k + 2, i]
                x3 = At[k + 3, i]
                y0 = At[m, i]
                y1 = At[m + 1, i]
                y2 = At[m + 2, i]
                y3 = At[m + 3, i]
                s00 += x0 * y0
                s01 += x0 * y1
                s02 += x0 * y2
                s03 += x0 * y3
                s10 += x1 * y0
                s11 += x1 * y1
                s12 += x1 * y2
                s13 += x1 * y3
                s20 += x2 * y0
                s21 += x2 * y1
                s22 += x2 * y2
                s23 += x2 * y3
                s30 += x3 * y0
                s31 += x3 * y1
                s32 += x3 * y2
                s33 += x3 * y3
            G[k, m], G[k, m + 1], G[k, m + 2], G[k, m + 3] = s00, s01, s02, s03
            G[k + 1, m], G[k + 1, m + 1], G[k + 1, m + 2], G[k + 1, m + 3] = s10, s11, s12, s13
            G[k + 2, m], G[k + 2, m + 1], G[k + 2, m + 2], G[k + 2, m + 3] = s20, s21, s22, s23
            G[k + 3, m], G[k + 3, m + 1], G[k + 3, m + 2], G[k + 3, m + 3] = s30, s31, s32, s33
    for k in range(kp):
        for m in range(k):
            G[k, m] = G[m, k]


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _dot(a, b, n):
    s = 0.0
    for i in range(n):
        s += a[i] * b[i]
    return s


@numba.njit(cache=True, nogil=True)
def _chol_append(G, pidx, npass, L, j, dep_tol):
    """Append column ``j`` to the Cholesky factor ``L`` of ``G[pidx, pidx]`` (row ``npass``).

    ``L`` is ``(K + 1, K)``: the factor in its lower triangle and, in its last
    row, the reciprocal pivots ``1 / L[a, a]`` (the substitutions multiply
    instead of divide: a division has ~4x a multiply's latency, on the
    dependence chain of every step). Returns the new squared pivot relative to
    ``G_jj`` (the squared sine of the angle between ``a_j`` and the span of
    the passive columns); the row is only valid when that is above the
    dependence threshold.
    """
    dinv = L[L.shape[0] - 1]
    for a in range(npass):
        s = G[pidx[a], j]
        for b in range(a):
            s -= L[a, b] * L[npass, b]
        L[npass, a] = s * dinv[a]
    d = G[j, j]
    for b in range(npass):
        d -= L[npass, b] * L[npass, b]
    rel = d / G[j, j]
    if rel > dep_tol:
        piv = math.sqrt(d)
        L[npass, npass] = piv
        dinv[npass] = 1.0 / piv
    return rel


@numba.njit(cache=True, nogil=True)
def _chol_solve(L, npass, rhs, z):
    """``z = (L L^T)^-1 rhs`` (first ``npass`` entries); ``z`` may alias ``rhs``."""
    dinv = L[L.shape[0] - 1]
    for a in range(npass):
        s = rhs[a]
        for b in range(a):
            s -= L[a, b] * z[b]
        z[a] = s * dinv[a]
    for a in range(npass - 1, -1, -1):
        s = z[a]
        for b in range(a + 1, npass):
            s -= L[b, a] * z[b]
        z[a] = s * dinv[a]


@numba.njit(cache=True, nogil=True)
def _chol_rebuild(G, pidx, npass, L, dep_tol, start=0):
    """Factor ``G[pidx, pidx]`` (rows ``start..npass-1``, the rows before kept); returns how many leading columns
    were accepted."""
    for a in range(start, npass):
        if _chol_append(G, pidx, a, L, pidx[a], dep_tol) <= dep_tol:
            return a
    return npass


@numba.njit(cache=True, nogil=True)
def _condition_estimate(G, pidx, npass, L, v, u):
    """``sqrt(lambda_max / lambda_min)`` of ``G[pidx, pidx]``: a few power / inverse-power steps.

    The condition number of the passive columns ``A_P`` (a lower bound,
    typically within a factor ~2); 1 for one column, 0 for none.
    """
    if npass == 0:
        return 0.0
    if npass == 1:
        return 1.0
    for a in range(npass):
        v[a] = 1.0 + 0.1 * a / npass
    lam_max = 0.0
    for _ in range(6):
        nrm = math.sqrt(_dot(v, v, npass))
        for a in range(npass):
            v[a] /= nrm
        for a in range(npass):
            s = 0.0
            for b in range(npass):
                s += G[pidx[a], pidx[b]] * v[b]
            u[a] = s
        lam_max = _dot(v, u, npass)
        for a in range(npass):
            v[a] = u[a]
    for a in range(npass):
        v[a] = 1.0 - 0.1 * a / npass
    lam_min_inv = 0.0
    for _ in range(6):
        nrm = math.sqrt(_dot(v, v, npass))
        for a in range(npass):
            v[a] /= nrm
        _chol_solve(L, npass, v, u)
        lam_min_inv = _dot(v, u, npass)
        for a in range(npass):
            v[a] = u[a]
    if lam_max <= 0.0 or lam_min_inv <= 0.0:
        return math.inf
    return math.sqrt(lam_max * lam_min_inv)


# ------------------------------------------------------------- active set ---

@numba.njit(cache=True, nogil=True)
def _lh_step(K, x, z, pidx, npass, inpass, rejected):
    """One step of Lawson-Hanson's inner loop, given the subproblem's solution ``z`` on ``pidx[:npass]``.

    If every ``z > 0`` it is accepted (``x_P = z``, the rejections cleared)
    and ``(-1, npass)`` is returned. Otherwise ``x`` steps towards ``z`` until
    the blocking variable reaches 0 (ratio test); it and any other zeros leave
    the passive set, which is compacted in order. Returns ``(npass_new,
    first_drop)``: the new passive count and the position of the first
    dropped column (rows of a Cholesky factor before it are unchanged).
    """
    alpha = 2.0
    amin = -1
    for a in range(npass):
        if z[a] <= 0.0:
            xa = x[pidx[a]]
            t = xa / (xa - z[a]) if xa - z[a] > 0.0 else 0.0
            if t < alpha:
                alpha = t
                amin = a
    if amin < 0:  # all positive: accept the subproblem's solution
        for a in range(npass):
            x[pidx[a]] = z[a]
        for j in range(K):
            rejected[j] = False
        return -1, npass
    # step towards z until the blocking variable reaches 0; drop it and any other zeros
    keep = 0
    first_drop = npass
    for a in range(npass):
        j = pidx[a]
        xj = x[j] + alpha * (z[a] - x[j])
        if a != amin and xj > 0.0:
            x[j] = xj
            pidx[keep] = j
            keep += 1
        else:
            x[j] = 0.0
            inpass[j] = False
            first_drop = min(first_drop, a)
    return keep, first_drop


@numba.njit(cache=True, nogil=True, inline="always")
def _entering_column(w, K, inpass, rejected, col_norm, threshold):
    """Lawson-Hanson's entering column: the largest scale-free gradient ``w_j / ||a_j||`` above ``threshold``
    among the columns neither passive nor rejected (-1: none, KKT holds)."""
    best = -1
    best_val = threshold
    for j in range(K):
        if inpass[j] or rejected[j] or col_norm[j] <= 0.0:
            continue
        # scale-free: w_j / ||a_j|| = |cos(a_j, r)| ||r||; compared without a division (one per new best only)
        if w[j] > best_val * col_norm[j]:
            best_val = w[j] / col_norm[j]
            best = j
    return best


@numba.njit(cache=True, nogil=True)
def _enter(G, c, K, x, pidx, inpass, rejected, L, z, npass, best, n_iter, max_iter, dep_tol):  # pragma: no cover
    """Column ``best`` (already appended to the factor ``L``) enters the passive set; then the inner loop."""
    pidx[npass] = best
    inpass[best] = True
    return _inner_loop(G, c, K, x, pidx, inpass, rejected, L, z, npass + 1, best, n_iter, max_iter, dep_tol)


@numba.njit(cache=True, nogil=True)
def _inner_loop(G, c, K, x, pidx, inpass, rejected, L, z, npass, best, n_iter, max_iter, dep_tol):
    """Lawson-Hanson's inner loop on the passive set ``pidx[:npass]`` (factor ``L`` of ``G_PP``).

    Solves the unconstrained subproblem ``G_PP z = c_P``, steps from the
    feasible ``x`` towards ``z`` until a variable reaches 0, drops it, and
    repeats until ``z > 0``. ``best`` is the column just added (its first
    value must be positive, LH's test) or -1 for a warm start. Returns
    ``(npass, n_iter)``.
    """
    first = best >= 0
    while True:
        n_iter += 1
        for a in range(npass):
            z[a] = c[pidx[a]]
        _chol_solve(L, npass, z, z)
        if first and z[npass - 1] <= 0.0:
            # the new column cannot carry a positive weight: rounding; reject it (LH's test)
            npass -= 1
            inpass[best] = False
            rejected[best] = True
            return npass, n_iter
        first = False
        keep, first_drop = _lh_step(K, x, z, pidx, npass, inpass, rejected)
        if keep < 0:  # all positive: the subproblem's solution was accepted
            return npass, n_iter
        npass = keep
        # rows of L before the first dropped column are unchanged: refactor from there on
        npass = _drop_dependent(G, pidx, first_drop, npass, L, x, inpass, dep_tol)
        if n_iter >= max_iter:
            return npass, n_iter


@numba.njit(cache=True, nogil=True)
def _drop_dependent(G, pidx, start, npass, L, x, inpass, dep_tol):
    """Refactor ``G[pidx, pidx]`` from row ``start`` on (rows before it are kept); columns the factorisation
    rejects leave the passive set (x = 0)."""
    good = _chol_rebuild(G, pidx, npass, L, dep_tol, start)
    while good < npass:  # cannot happen in exact arithmetic (a subset of accepted columns)
        j = pidx[good]
        x[j] = 0.0
        inpass[j] = False
        for a in range(good, npass - 1):
            pidx[a] = pidx[a + 1]
        npass -= 1
        good = _chol_rebuild(G, pidx, npass, L, dep_tol, good)
    return npass


@numba.njit(cache=True, nogil=True, inline="always")
def _empty_active_set(x, inpass, rejected, K):
    """Lawson-Hanson's start: ``x = 0``, every column in the active (zero) set, none rejected."""
    for j in range(K):
        x[j] = 0.0
        inpass[j] = False
        rejected[j] = False


@numba.njit(cache=True, nogil=True)
def _lh_normal(G, c, K, y_norm, tol, max_iter, x, pidx, inpass, rejected, L, z, w, col_norm, dep_tol):
    """Lawson-Hanson NNLS on the normal equations ``G x = c`` (FNNLS form).

    Returns ``(npass, n_iter, hit_limit)``; ``x`` (K) holds the solution,
    ``pidx[:npass]`` the passive set in Cholesky order, ``L`` its factor.
    ``dep_tol``: relative Cholesky pivot below which a column is dependent.
    """
    _empty_active_set(x, inpass, rejected, K)
    npass, n_iter, threshold, converged = 0, 0, tol * y_norm, False
    while n_iter < max_iter:
        # gradient w = c - G x (the negative half-gradient of ||Ax - y||^2)
        for j in range(K):
            w[j] = c[j]
        for a in range(npass):  # rows of the symmetric G: contiguous, vectorised
            xa = x[pidx[a]]
            row = G[pidx[a]]
            for j in range(K):
                w[j] -= xa * row[j]
        best = _entering_column(w, K, inpass, rejected, col_norm, threshold)
        if best < 0:
            converged = True  # KKT: no direction of descent
            break
        if _chol_append(G, pidx, npass, L, best, dep_tol) <= dep_tol:
            rejected[best] = True  # (numerically) in the span of the passive columns
            continue
        npass, n_iter = _enter(G, c, K, x, pidx, inpass, rejected, L, z, npass, best, n_iter, max_iter, dep_tol)
    return npass, n_iter, not converged


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _residual(At, yv, nv, x, pidx, npass, r):
    """``r = y - A_P x_P`` over the passive columns ``pidx[:npass]``."""
    for i in range(nv):
        r[i] = yv[i]
    for a in range(npass):
        xk = x[pidx[a]]
        row = At[pidx[a]]
        for i in range(nv):
            r[i] -= xk * row[i]


@numba.njit(cache=True, nogil=True)
def _csne_step(At, yv, nv, x, pidx, npass, L, z, r):
    """One corrected semi-normal-equations step on the passive set (Björck 1987), in place on ``x``.

    ``r = y - A_P x_P``, ``dz = (R^T R)^-1 A_P^T r`` with the Cholesky factor
    ``R = L^T`` of ``G_PP``; taken only if it keeps every passive value positive.
    """
    _residual(At, yv, nv, x, pidx, npass, r)
    for a in range(npass):
        z[a] = _dot(At[pidx[a]], r, nv)
    _chol_solve(L, npass, z, z)
    for a in range(npass):
        if x[pidx[a]] + z[a] <= 0.0:
            return
    for a in range(npass):
        x[pidx[a]] += z[a]


@numba.njit(cache=True, nogil=True)
def _residual_gradient(At, yv, nv, K, x, r, g):
    """``r = y - A x``, ``g = A^T r`` from the float64 ``At`` (K rows used); returns ``||r||^2``."""
    for i in range(nv):
        r[i] = yv[i]
    for k in range(K):
        xk = x[k]
        if xk != 0.0:
            row = At[k]
            for i in range(nv):
                r[i] -= xk * row[i]
    for k in range(K):
        g[k] = _dot(At[k], r, nv)
    return _dot(r, r, nv)


@numba.njit(cache=True, nogil=True)
def _kkt_violation(g, x, K, col_norm, y_norm):
    """Largest relative violation of the KKT conditions: ``g_j <= 0`` at ``x_j = 0``, ``g_j = 0`` at ``x_j > 0``."""
    worst = 0.0
    if y_norm <= 0.0:
        return 0.0
    for j in range(K):
        if col_norm[j] <= 0.0:
            continue
        v = g[j] / col_norm[j]
        if x[j] > 0.0:
            v = abs(v)
        if v > worst:
            worst = v
    return worst / y_norm


@numba.njit(cache=True, nogil=True)
def _lh_lstsq(At, yv, nv, K, y_norm, tol, max_iter, x, pidx, inpass, rejected, z, w, col_norm, r):
    """Lawson-Hanson NNLS with every subproblem solved on ``A_P`` (LAPACK SVD least squares).

    The fallback: no normal equations, so it is as accurate as the QR form.
    Returns ``(npass, n_iter, hit_limit)``.
    """
    _empty_active_set(x, inpass, rejected, K)
    npass, n_iter, threshold, converged = 0, 0, tol * y_norm, False
    while n_iter < max_iter:
        _residual_gradient(At, yv, nv, K, x, r, w)
        best = _entering_column(w, K, inpass, rejected, col_norm, threshold)
        if best < 0:
            converged = True  # KKT: no direction of descent
            break
        pidx[npass] = best
        inpass[best] = True
        npass += 1
        first = True
        while True:
            n_iter += 1
            ap = np.empty((nv, npass))
            for a in range(npass):
                row = At[pidx[a]]
                for i in range(nv):
                    ap[i, a] = row[i]
            sol = np.linalg.lstsq(ap, yv[:nv].copy())[0]
            for a in range(npass):
                z[a] = sol[a]
            if first and z[npass - 1] <= 0.0:
                npass -= 1
                inpass[best] = False
                rejected[best] = True
                break
            first = False
            keep, _ = _lh_step(K, x, z, pidx, npass, inpass, rejected)
            if keep < 0:
                break
            npass = keep
            if n_iter >= max_iter:
                break
    return npass, n_iter, not converged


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
    npass, n_iter, limit = _lh_normal(G, c, K, y_norm, tol, max_iter, x, pidx, inpass, rejected, L, z, w,
                                      col_norm, _DEP_TOL)
    # one corrected semi-normal-equations step on the passive set (Björck 1987):
    # r = y - A_P x_P, dz = (R^T R)^-1 A_P^T r with the Cholesky factor R = L^T
    if npass > 0:
        _csne_step(At, yv, nv, x, pidx, npass, L, z, r)
    f = _residual_gradient(At, yv, nv, K, x, r, g)
    cond = _condition_estimate(G, pidx, npass, L, v, u)
    kkt_ok = _kkt_violation(g, x, K, col_norm, y_norm) <= _KKT_TOL
    status = 0 if kkt_ok and not limit else (2 if limit else 3)
    if status != 0 or cond > _COND_MAX:
        # the normal equations are not trusted: the active-set algorithm again on A itself
        x2 = z[K:]
        _, n_iter2, limit2 = _lh_lstsq(At, yv, nv, K, y_norm, tol, max_iter, x2, pidx, inpass, rejected, z, w,
                                       col_norm, r)
        f2 = _residual_gradient(At, yv, nv, K, x2, r, g)
        n_iter += n_iter2
        kkt2_ok = _kkt_violation(g, x2, K, col_norm, y_norm) <= _KKT_TOL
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
        npass = _chol_rebuild(G, pidx, npass, L, _DEP_TOL)
        cond = _condition_estimate(G, pidx, npass, L, v, u)
    n_active = 0
    for k in range(K):
        if x[k] > 0.0:
            n_active += 1
    return math.sqrt(max(f, 0.0)), status, n_iter, n_active, cond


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


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _to_float32(At, nv, At32):
    """``At32 = float32(At)`` over the first ``nv`` columns (contiguous rows: vectorised conversion)."""
    for k in range(At.shape[0]):
        src = At[k]
        dst = At32[k]
        for i in range(nv):
            dst[i] = np.float32(src[i])


@numba.njit(cache=True, nogil=True)
def _gram_columns(At, nv, K, cols, ncols, G64, c64, have, hv, nh):
    """Float64 Gram entries of columns ``cols[:ncols]`` with every column gathered so far (``hv[:nh]``), and ``c64``.

    ``At`` (Kp, nv) holds ``A^T`` in rows ``0..K-1`` and ``y`` in row ``K``.
    Returns the new ``nh``.
    """
    yv = At[K]
    for a in range(ncols):
        j = cols[a]
        if have[j]:
            continue
        aj = At[j]
        hv[nh] = j
        nh += 1
        have[j] = True
        for b in range(nh):
            m = hv[b]
            v = _dot(At[m], aj, nv)
            G64[m, j] = v
            G64[j, m] = v
        c64[j] = _dot(aj, yv, nv)
    return nh


@numba.njit(cache=True, nogil=True)
def _lh_exact(At, nv, K, tol, max_iter, x, pidx, inpass, rejected, L, z, g, r, G64, c64, have, hv, col_norm):
    """Lawson-Hanson in float64, warm-started from the float32 pass's solution ``x`` (mixed precision, step 2).

    Every quantity is float64 and computed from ``A`` itself (``At``: ``A^T``
    and ``y``, as :func:`_solve_one`): the Gram entries of the columns that
    enter the passive set (on demand, ``n`` flops per entry), and in each
    outer iteration the full gradient ``A^T (y - A x)`` after one corrected
    semi-normal-equations step. Returns ``(npass, n_iter, hit_limit,
    ||y - A x||^2, ||y||)``; ``g`` holds the final gradient.
    """
    for j in range(K):
        have[j] = False
        inpass[j] = False
        rejected[j] = False
    npass = 0
    for j in range(K):
        if x[j] > 0.0:
            pidx[npass] = j
            npass += 1
        else:
            x[j] = 0.0
    nh = _gram_columns(At, nv, K, pidx, npass, G64, c64, have, hv, 0)
    y_norm = math.sqrt(_dot(At[K], At[K], nv))
    npass = _drop_dependent(G64, pidx, 0, npass, L, x, inpass, _DEP_TOL)
    for a in range(npass):
        inpass[pidx[a]] = True
    n_iter = 0
    if npass > 0:
        npass, n_iter = _inner_loop(G64, c64, K, x, pidx, inpass, rejected, L, z, npass, -1, n_iter, max_iter,
                                    _DEP_TOL)
    threshold = tol * y_norm
    converged = False
    f = 0.0
    while True:
        # one corrected semi-normal-equations step on the passive set (Björck 1987), then the exact gradient
        if npass > 0:
            _csne_step(At, At[K], nv, x, pidx, npass, L, z, r)
        f = _residual_gradient(At, At[K], nv, K, x, r, g)
        if n_iter >= max_iter:
            break
        added = False
        best = -1
        while True:
            best = _entering_column(g, K, inpass, rejected, col_norm, threshold)
            if best < 0:
                break
            hv[K] = best  # scratch slot: the one column to add
            nh = _gram_columns(At, nv, K, hv[K:], 1, G64, c64, have, hv, nh)
            if _chol_append(G64, pidx, npass, L, best, _DEP_TOL) <= _DEP_TOL:
                rejected[best] = True
                continue
            added = True
            break
        if not added:
            converged = True
            break
        npass, n_iter = _enter(G64, c64, K, x, pidx, inpass, rejected, L, z, npass, best, n_iter, max_iter,
                               _DEP_TOL)
    return npass, n_iter, not converged, f, y_norm


@numba.njit(cache=True, nogil=True)
def _solve_mixed(At, nv, K, tol, max_iter, At32, G32, G, c, x, pidx, inpass, rejected, L, z, w, g, col_norm, r, v,
                 u, G64, c64, have, hv):
    """Mixed precision: active set from a float32 Gram matrix, solution and KKT check in float64.

    ``At`` (Kp, nv) float64 holds ``A^T`` and ``y`` (as :func:`_solve_one`).
    Returns ``(ok, rnorm, n_iter, n_active, cond)``; ``ok`` False when the
    float64 verification fails (or float32 cannot hold the data): the caller
    then solves the problem with the float64 Gram matrix (:func:`_solve_one`).
    """
    _to_float32(At, nv, At32)
    gram(At32, G32)  # float32: twice the FMA lanes of float64, half the bytes
    kp = G32.shape[0]
    dmax = 0.0
    finite = True
    for k in range(K + 1):
        d = np.float64(G32[k, k])
        finite = finite and math.isfinite(d)
        dmax = max(dmax, d)
    if not finite or not dmax > 1e-30:  # NaN / Inf, or beyond float32's range: the float64 path (which checks)
        return False, 0.0, 0, 0, 0.0
    for a in range(kp):
        for b in range(kp):
            G[a, b] = G32[a, b]
    for k in range(K):
        c[k] = G[k, K]
        if G[k, k] > 1e-20 * dmax:
            col_norm[k] = math.sqrt(G[k, k])  # relative error ~1e-7: only scales the gradient tests
        else:  # tiny against the other columns: float32 may have underflowed; exact norm
            col_norm[k] = math.sqrt(_dot(At[k], At[k], nv))
    y1 = math.sqrt(G[K, K]) if G[K, K] > 0.0 else 0.0
    # step 1: the active set from the float32 Gram matrix (gradients below ~1e-6 are rounding noise there)
    npass, it1, _ = _lh_normal(G, c, K, y1, max(tol, _TOL32), max_iter, x, pidx, inpass, rejected, L, z, w,
                               col_norm, _DEP_TOL32)
    # step 2: float64 from A itself, warm-started on that active set
    npass, it2, limit, f, y_norm = _lh_exact(At, nv, K, tol, max_iter, x, pidx, inpass, rejected, L, z, g, r, G64,
                                            c64, have, hv, col_norm)
    if limit or _kkt_violation(g, x, K, col_norm, y_norm) > _KKT_TOL:
        return False, 0.0, 0, 0, 0.0
    cond = _condition_estimate(G64, pidx, npass, L, v, u)
    if cond > _COND_MAX:
        return False, 0.0, 0, 0, 0.0
    n_active = 0
    for k in range(K):
        if x[k] > 0.0:
            n_active += 1
    return True, math.sqrt(max(f, 0.0)), it1 + it2, n_active, cond


@numba.njit(cache=True, nogil=True)
def _solve_range(T, rows, s, yall, off, K, tol, max_iter, mixed, x_out, rnorm, status, n_iter, n_active, cond,
                 f64_gram, start, stop):
    """Problems ``start..stop``: problem ``p`` has samples ``off[p]..off[p+1]``.

    Sample ``q`` is the row ``T[rows[q]]`` (float32 or float64, ``K`` values;
    ``rows`` empty: row ``q``) scaled by ``s[q]`` (``s`` empty: 1), with
    right-hand side ``yall[q]``. ``mixed``: try the mixed-precision solver
    first (:func:`_solve_mixed`); ``f64_gram[p]`` records where the float64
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
    L = np.zeros((K + 1, K))  # factor, then the reciprocal pivots (_chol_append)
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
            ok, rn, it, na, cn = _solve_mixed(At, nv, K, tol, max_iter, buf32[:kp * nv].reshape(kp, nv), G32, G, c,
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
        float32 (module docstring). False: its float32 active set, completed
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

    The second stage of the mixed-precision solver (module docstring), which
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
    _, n_iter, limit, f, y_norm = _lh_exact(
        At, n, K, tol, max_iter, x, np.empty(K, np.int64), np.empty(K, bool), np.empty(K, bool), np.zeros((K + 1, K)),
        np.empty(2 * K), g, np.empty(n), np.empty((K, K)), np.empty(K), np.empty(K, bool), np.empty(K + 1, np.int64),
        col_norm)
    return WarmStart(x=x, objective=float(f), kkt_violation=float(_kkt_violation(g, x, K, col_norm, y_norm)),
                     n_iter=int(n_iter), hit_limit=bool(limit))


# ------------------------------------------------------- lumitexel system ---
