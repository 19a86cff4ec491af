"""The mixed-precision stage of the batched NNLS (the default path): active set in float32, solution in float64.

:mod:`faceskin.fit.nnls` tries :func:`solve_mixed` first on every problem and
falls back to its float64 path where the verification below fails.

The Gram matrix is the dominant cost, so it is first formed in float32 (twice
the FMA lanes, half the bytes; benchmarks/fit.py) -- but float32 alone is not
enough: ``cond(G) ~ 1e10 > 1 / eps_float32``. It is used only to *find* the
active set:

1. float32 ``G32 = [A y]^T [A y]`` (from a float32 copy of the float64 ``A^T``);
   Lawson-Hanson on it (in float64 arithmetic) with the gradient threshold
   raised to ``max(tol, 1e-7)`` and the dependence threshold to ``1e-7``
   (below those the float32 entries are rounding noise).
2. Lawson-Hanson again in float64, warm-started from that solution
   (:func:`lh_exact`): the Gram entries of the passive columns are computed
   in float64 from ``A`` (``n`` flops each, only for columns that enter), and
   every outer iteration takes one corrected semi-normal-equations step and
   then the full float64 gradient ``A^T (y - A x)`` from ``A`` -- so columns
   the float32 pass missed or wrongly kept are added / dropped here, and the
   stopping test is the exact one.
3. The result is accepted when the KKT check on that float64 gradient passes
   (tolerance ``KKT_TOL``), the iteration limit was not hit and the passive
   columns' condition estimate is below ``COND_MAX`` (1e6); otherwise (and
   when the data do not fit float32's range) the problem is solved again by
   the float64 path of :mod:`faceskin.fit.nnls` (``NNLSResult.float64_gram``).
   On the default basis's dome systems no problem needed it
   (benchmarks/fit.py).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from faceskin.fit.active_set import (
    KKT_TOL,
    drop_dependent,
    enter,
    entering_column,
    inner_loop,
    kkt_violation,
    lh_normal,
)
from faceskin.fit.normal_equations import (
    COND_MAX,
    DEP_TOL,
    chol_append,
    condition_estimate,
    csne_step,
    dot,
    gram,
    residual_gradient,
)

__all__ = ["lh_exact", "solve_mixed"]

_FAST = {"reassoc", "contract"}
_DEP_TOL32 = 1e-7  # DEP_TOL on the float32 Gram matrix (its entries carry relative errors ~1e-7)
_TOL32 = 1e-7  # smallest relative gradient the float32 pass acts on (below that it is rounding noise)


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
            v = dot(At[m], aj, nv)
            G64[m, j] = v
            G64[j, m] = v
        c64[j] = dot(aj, yv, nv)
    return nh


@numba.njit(cache=True, nogil=True)
def lh_exact(At, nv, K, tol, max_iter, x, pidx, inpass, rejected, L, z, g, r, G64, c64, have, hv, col_norm):
    """Lawson-Hanson in float64, warm-started from the float32 pass's solution ``x`` (mixed precision, step 2).

    Every quantity is float64 and computed from ``A`` itself (``At``: ``A^T``
    and ``y``, as the float64 path of :mod:`faceskin.fit.nnls`): the Gram entries of the columns that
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
    y_norm = math.sqrt(dot(At[K], At[K], nv))
    npass = drop_dependent(G64, pidx, 0, npass, L, x, inpass, DEP_TOL)
    for a in range(npass):
        inpass[pidx[a]] = True
    n_iter = 0
    if npass > 0:
        npass, n_iter = inner_loop(G64, c64, K, x, pidx, inpass, rejected, L, z, npass, -1, n_iter, max_iter,
                                    DEP_TOL)
    threshold = tol * y_norm
    converged = False
    f = 0.0
    while True:
        # one corrected semi-normal-equations step on the passive set (Björck 1987), then the exact gradient
        if npass > 0:
            csne_step(At, At[K], nv, x, pidx, npass, L, z, r)
        f = residual_gradient(At, At[K], nv, K, x, r, g)
        if n_iter >= max_iter:
            break
        added = False
        best = -1
        while True:
            best = entering_column(g, K, inpass, rejected, col_norm, threshold)
            if best < 0:
                break
            hv[K] = best  # scratch slot: the one column to add
            nh = _gram_columns(At, nv, K, hv[K:], 1, G64, c64, have, hv, nh)
            if chol_append(G64, pidx, npass, L, best, DEP_TOL) <= DEP_TOL:
                rejected[best] = True
                continue
            added = True
            break
        if not added:
            converged = True
            break
        npass, n_iter = enter(G64, c64, K, x, pidx, inpass, rejected, L, z, npass, best, n_iter, max_iter,
                               DEP_TOL)
    return npass, n_iter, not converged, f, y_norm


@numba.njit(cache=True, nogil=True)
def solve_mixed(At, nv, K, tol, max_iter, At32, G32, G, c, x, pidx, inpass, rejected, L, z, w, g, col_norm, r, v,
                 u, G64, c64, have, hv):
    """Mixed precision: active set from a float32 Gram matrix, solution and KKT check in float64.

    ``At`` (Kp, nv) float64 holds ``A^T`` and ``y`` (as :func:`lh_exact`).
    Returns ``(ok, rnorm, n_iter, n_active, cond)``; ``ok`` False when the
    float64 verification fails (or float32 cannot hold the data): the caller
    then solves the problem with the float64 Gram matrix (:mod:`faceskin.fit.nnls`).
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
            col_norm[k] = math.sqrt(dot(At[k], At[k], nv))
    y1 = math.sqrt(G[K, K]) if G[K, K] > 0.0 else 0.0
    # step 1: the active set from the float32 Gram matrix (gradients below ~1e-6 are rounding noise there)
    npass, it1, _ = lh_normal(G, c, K, y1, max(tol, _TOL32), max_iter, x, pidx, inpass, rejected, L, z, w,
                               col_norm, _DEP_TOL32)
    # step 2: float64 from A itself, warm-started on that active set
    npass, it2, limit, f, y_norm = lh_exact(At, nv, K, tol, max_iter, x, pidx, inpass, rejected, L, z, g, r, G64,
                                            c64, have, hv, col_norm)
    if limit or kkt_violation(g, x, K, col_norm, y_norm) > KKT_TOL:
        return False, 0.0, 0, 0, 0.0
    cond = condition_estimate(G64, pidx, npass, L, v, u)
    if cond > COND_MAX:
        return False, 0.0, 0, 0, 0.0
    n_active = 0
    for k in range(K):
        if x[k] > 0.0:
            n_active += 1
    return True, math.sqrt(max(f, 0.0)), it1 + it2, n_active, cond
