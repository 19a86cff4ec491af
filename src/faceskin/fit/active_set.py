"""Lawson-Hanson's active-set algorithm for one small NNLS problem, as numba kernels.

The steps of the batched NNLS (:mod:`faceskin.fit.nnls`, whose module
docstring gives the algorithm and its references): Lawson & Hanson's NNLS
(1995, ch. 23) in two forms,

* :func:`lh_normal`: on the normal equations ``G x = c`` (Bro & de Jong's
  FNNLS, 1997), each subproblem solved with the passive set's Cholesky factor
  (:mod:`faceskin.fit.normal_equations`), so a step costs ``O(|P|^2)``;
* :func:`lh_lstsq`: every subproblem solved on ``A_P`` by LAPACK least
  squares (SVD): no normal equations, the fallback for ill-conditioned
  problems;

and the pieces the mixed-precision solver (:mod:`faceskin.fit.nnls_mixed`)
reuses: the entering column (:func:`entering_column`, the largest scale-free
gradient), the inner loop that keeps ``x`` feasible (:func:`enter`,
:func:`inner_loop`, :func:`drop_dependent`) and the KKT test
(:func:`kkt_violation`, compared with ``KKT_TOL``).

The state of a problem is ``x`` (K), the passive set ``pidx[:npass]`` (in
Cholesky order) with its membership flags ``inpass``, and ``rejected``: the
columns refused in this step (numerically dependent, or whose first
least-squares value was not positive), cleared when a subproblem's solution
is accepted.
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.fit.normal_equations import chol_append, chol_rebuild, chol_solve, residual_gradient

__all__ = ["KKT_TOL", "drop_dependent", "enter", "entering_column", "inner_loop", "kkt_violation", "lh_lstsq",
           "lh_normal"]

KKT_TOL = 1e-8
"""Relative KKT violation (:func:`kkt_violation`) above which a solution is not accepted."""


# ----------------------------------------------------------- Lawson-Hanson ---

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
def entering_column(w, K, inpass, rejected, col_norm, threshold):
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
def enter(G, c, K, x, pidx, inpass, rejected, L, z, npass, best, n_iter, max_iter, dep_tol):  # pragma: no cover
    """Column ``best`` (already appended to the factor ``L``) enters the passive set; then the inner loop."""
    pidx[npass] = best
    inpass[best] = True
    return inner_loop(G, c, K, x, pidx, inpass, rejected, L, z, npass + 1, best, n_iter, max_iter, dep_tol)


@numba.njit(cache=True, nogil=True)
def inner_loop(G, c, K, x, pidx, inpass, rejected, L, z, npass, best, n_iter, max_iter, dep_tol):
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
        chol_solve(L, npass, z, z)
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
        npass = drop_dependent(G, pidx, first_drop, npass, L, x, inpass, dep_tol)
        if n_iter >= max_iter:
            return npass, n_iter


@numba.njit(cache=True, nogil=True)
def drop_dependent(G, pidx, start, npass, L, x, inpass, dep_tol):
    """Refactor ``G[pidx, pidx]`` from row ``start`` on (rows before it are kept); columns the factorisation
    rejects leave the passive set (x = 0)."""
    good = chol_rebuild(G, pidx, npass, L, dep_tol, start)
    while good < npass:  # cannot happen in exact arithmetic (a subset of accepted columns)
        j = pidx[good]
        x[j] = 0.0
        inpass[j] = False
        for a in range(good, npass - 1):
            pidx[a] = pidx[a + 1]
        npass -= 1
        good = chol_rebuild(G, pidx, npass, L, dep_tol, good)
    return npass


@numba.njit(cache=True, nogil=True, inline="always")
def _empty_active_set(x, inpass, rejected, K):
    """Lawson-Hanson's start: ``x = 0``, every column in the active (zero) set, none rejected."""
    for j in range(K):
        x[j] = 0.0
        inpass[j] = False
        rejected[j] = False


@numba.njit(cache=True, nogil=True)
def lh_normal(G, c, K, y_norm, tol, max_iter, x, pidx, inpass, rejected, L, z, w, col_norm, dep_tol):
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
        best = entering_column(w, K, inpass, rejected, col_norm, threshold)
        if best < 0:
            converged = True  # KKT: no direction of descent
            break
        if chol_append(G, pidx, npass, L, best, dep_tol) <= dep_tol:
            rejected[best] = True  # (numerically) in the span of the passive columns
            continue
        npass, n_iter = enter(G, c, K, x, pidx, inpass, rejected, L, z, npass, best, n_iter, max_iter, dep_tol)
    return npass, n_iter, not converged


# ---------------------------------------------------------------- KKT test ---

@numba.njit(cache=True, nogil=True)
def kkt_violation(g, x, K, col_norm, y_norm):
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


# -------------------------------------------------- least-squares fallback ---

@numba.njit(cache=True, nogil=True)
def lh_lstsq(At, yv, nv, K, y_norm, tol, max_iter, x, pidx, inpass, rejected, z, w, col_norm, r):
    """Lawson-Hanson NNLS with every subproblem solved on ``A_P`` (LAPACK SVD least squares).

    The fallback: no normal equations, so it is as accurate as the QR form.
    Returns ``(npass, n_iter, hit_limit)``.
    """
    _empty_active_set(x, inpass, rejected, K)
    npass, n_iter, threshold, converged = 0, 0, tol * y_norm, False
    while n_iter < max_iter:
        residual_gradient(At, yv, nv, K, x, r, w)
        best = entering_column(w, K, inpass, rejected, col_norm, threshold)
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
