"""Dense kernels of the normal equations of one small least-squares problem on its passive set.

The linear algebra of the batched NNLS (:mod:`faceskin.fit.nnls`, whose module
docstring gives the algorithm; :mod:`faceskin.fit.active_set` runs the
active-set steps on these kernels). A problem is kept as ``At`` (Kp, n): ``A^T``
in rows ``0..K-1`` and ``y`` in row ``K``, so one Gram matrix of the augmented
matrix also holds ``c = A^T y`` (column ``K``) and ``||y||^2``.

* :func:`gram`: ``G = At At^T`` (float64 or float32), the dominant cost.
* :func:`chol_append`, :func:`chol_solve`, :func:`chol_rebuild`: the Cholesky
  factor of ``G_PP`` over the passive set ``P``, grown one column at a time
  (a column whose relative pivot is at most the dependence threshold, e.g.
  ``DEP_TOL``, is numerically in the span of the passive ones and refused:
  safeguard 1 of :mod:`faceskin.fit.nnls`) and, after columns leave,
  refactored from the first dropped one on.
* :func:`csne_step`: one step of corrected semi-normal equations (Björck
  1987) refining the normal-equations solution from the float64 ``A``
  (``4 n |P|`` flops).
* :func:`residual_gradient`: the exact residual and gradient ``A^T (y - A x)``
  from ``A``, for the KKT test.
* :func:`condition_estimate`: the condition number of the passive columns
  (power / inverse-power iteration on ``G_PP``), compared with ``COND_MAX``.
"""

from __future__ import annotations

import math

import numba

__all__ = ["COND_MAX", "DEP_TOL", "chol_append", "chol_rebuild", "chol_solve", "condition_estimate", "csne_step",
           "dot", "gram", "residual_gradient"]

_FAST = {"reassoc", "contract"}
DEP_TOL = 1e-12
"""Relative Cholesky pivot below which a column counts as dependent (float64 Gram matrix)."""
COND_MAX = 1e6
"""Condition estimate of ``A_P`` above which the normal equations are not trusted."""


# ------------------------------------------------------------- Gram matrix ---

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
def dot(a, b, n):
    """``sum_i a[i] b[i]`` over the first ``n`` entries."""
    s = 0.0
    for i in range(n):
        s += a[i] * b[i]
    return s


# --------------------------------------------- Cholesky of the passive set ---

@numba.njit(cache=True, nogil=True)
def chol_append(G, pidx, npass, L, j, dep_tol):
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
def chol_solve(L, npass, rhs, z):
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
def chol_rebuild(G, pidx, npass, L, dep_tol, start=0):
    """Factor ``G[pidx, pidx]`` (rows ``start..npass-1``, the rows before kept); returns how many leading columns
    were accepted."""
    for a in range(start, npass):
        if chol_append(G, pidx, a, L, pidx[a], dep_tol) <= dep_tol:
            return a
    return npass


@numba.njit(cache=True, nogil=True)
def condition_estimate(G, pidx, npass, L, v, u):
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
        nrm = math.sqrt(dot(v, v, npass))
        for a in range(npass):
            v[a] /= nrm
        for a in range(npass):
            s = 0.0
            for b in range(npass):
                s += G[pidx[a], pidx[b]] * v[b]
            u[a] = s
        lam_max = dot(v, u, npass)
        for a in range(npass):
            v[a] = u[a]
    for a in range(npass):
        v[a] = 1.0 - 0.1 * a / npass
    lam_min_inv = 0.0
    for _ in range(6):
        nrm = math.sqrt(dot(v, v, npass))
        for a in range(npass):
            v[a] /= nrm
        chol_solve(L, npass, v, u)
        lam_min_inv = dot(v, u, npass)
        for a in range(npass):
            v[a] = u[a]
    if lam_max <= 0.0 or lam_min_inv <= 0.0:
        return math.inf
    return math.sqrt(lam_max * lam_min_inv)


# ----------------------------------------------------------- from A itself ---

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
def csne_step(At, yv, nv, x, pidx, npass, L, z, r):
    """One corrected semi-normal-equations step on the passive set (Björck 1987), in place on ``x``.

    ``r = y - A_P x_P``, ``dz = (R^T R)^-1 A_P^T r`` with the Cholesky factor
    ``R = L^T`` of ``G_PP``; taken only if it keeps every passive value positive.
    """
    _residual(At, yv, nv, x, pidx, npass, r)
    for a in range(npass):
        z[a] = dot(At[pidx[a]], r, nv)
    chol_solve(L, npass, z, z)
    for a in range(npass):
        if x[pidx[a]] + z[a] <= 0.0:
            return
    for a in range(npass):
        x[pidx[a]] += z[a]


@numba.njit(cache=True, nogil=True)
def residual_gradient(At, yv, nv, K, x, r, g):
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
        g[k] = dot(At[k], r, nv)
    return dot(r, r, nv)
