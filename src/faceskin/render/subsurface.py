"""Point-based hierarchical integration of the dipole (Jensen & Buhler 2002).

The subsurface term of the skin model (ARCHITECTURE.md "The model",
PAPER.md §1, §6) is

    ``L_sss(xo, wo) = Ft(eta, wo) M(xo)``,
    ``M(xo) = (1/pi) ∫ Rd(|xi - xo|; params at xo) E_t(xi) dA(xi)``,

where ``E_t`` is the Fresnel-transmitted irradiance (RGB, per surfel; the
renderer computes it: ``sum over lights of Ft(eta, cos_i) I cos_i / d^2 V``)
and ``Rd(r)`` is the Jensen et al. 2001 dipole profile (mm^-2) with the
per-channel ``(sigma_s', sigma_a)`` of the query point.  This module evaluates
``M`` (the ``1/pi`` included; the caller multiplies by ``Ft(eta, wo)``) at
arbitrary query points from a cloud of surfels (position, area, ``E_t``):

* :func:`~faceskin.render.surfel_tree.build_tree` -- the octree over the
  surfels (:mod:`faceskin.render.surfel_tree`: node areas, powers,
  luminance-power-weighted mean positions and covariances, bounding boxes;
  its examples import it from here);
* :func:`integrate` -- Jensen & Buhler's traversal per query point
  (``numba.prange`` over the points); :func:`brute_force` -- the exact
  ``O(N M)`` sum with the same near-field treatment, the reference;
* :func:`dipole_constants` -- the per-point, per-channel dipole constants
  (``[alpha', sigma_tr, zr, zv]``) the kernels use, for callers that query the
  same points many times.

Hierarchy (Jensen & Buhler 2002, §3)
------------------------------------
A node is used as a single source of power ``P_node`` at its mean position
``p_node`` when the query point ``x`` is outside the node's bounding box (and
outside the near field, below) and its solid angle is small,
``ΔΩ = A_node / |x - p_node|^2 < eps``; otherwise its children are visited.
Leaves (``<= leaf_size`` surfels) are summed surfel by surfel.  The node
position is weighted by the luminance of the power (Rec. 709 weights) so that
a node across a shadow boundary sits where its light is; a node with no light
uses its area-weighted centroid.

``order=0`` is Jensen & Buhler's monopole, ``P_node Rd(|x - p_node|)``.  It
is biased: ``Rd`` is convex, so the profile at the mean position
underestimates the mean of the profile (a uniformly lit slab with
1/sigma_tr = 4 mm comes out 0.9 % dark at eps = 0.1).  ``order=2`` (the
default) adds the second-order term of the Taylor expansion about the mean
(the first-order term vanishes there): with ``F(s) = Rd(sqrt(s))``,
``u = p_node - x`` and ``S`` the node's luminance-power-weighted covariance
of positions, ``E[Rd] ~ F + F'(|u|^2) tr S + 2 F''(|u|^2) u^T S u``
(``F'`` and ``F''`` in closed form:
:func:`faceskin.model.dipole_kernels.profile_r2_derivatives`).  It costs
~2x per node and buys ~10x accuracy at the same eps.

The default, ``DEFAULT_EPS = 0.2`` with ``order=2``, keeps the hierarchy's
error below 0.03 % RMS and 0.7 % max on the test scenes (measured per eps
and order: ``docs/experiments.md``, "The hierarchical dipole integrator").

Near field (the surfel's own disk and its neighbours)
-----------------------------------------------------
The profile is finite but sharply peaked at ``r -> 0`` (width ``zr =
1/sigma_t'``, 0.05-0.3 mm for skin), narrower than a realistic surfel spacing
``h`` (0.3-0.5 mm), so evaluating it at surfel centres misses the peak: a
uniformly lit slab at ``h = 0.5`` mm comes out 5 % dark for Rd = 0.5,
1/sigma_tr = 1 mm, even when the query's own surfel is integrated exactly over
its disk (``2 pi ∫_0^R Rd r dr``, R = sqrt(A/pi)).  The integral is therefore
split with a smooth radial partition of unity ``w(r)`` (``w = 1`` for
``r <= rho1``, ``w = 1 - S((r - rho1)/(rho2 - rho1))`` with the smoothstep
``S(t) = 3 t^2 - 2 t^3``, ``w = 0`` beyond ``rho2``):

* the far part ``Rd (1 - w)`` is smooth (its peak is removed) and is summed
  over the surfels (and, beyond ``rho2``, over the hierarchy);
* the near part uses the surfels inside ``rho2`` as quadrature points of
  ``Rd w`` whose weights ``Rd(r_i) w_i A_i`` are rescaled per query point and
  channel so that they integrate ``Rd w`` exactly:
  ``kappa = I_near c / sum_i Rd(r_i) w_i A_i``, where
  ``I_near = ∫ Rd w dA = ∫_{rho1}^{rho2} G(r) (-w'(r)) dr`` (integration by
  parts, ``G(r) = ∫_0^r Rd 2 pi r dr`` the closed-form disk integral of
  :func:`faceskin.model.dipole_kernels.disk_integral`, 8-point
  Gauss-Legendre) and ``c = sum_i w_i A_i / ∫ w dA`` the local surface
  coverage (1 inside the surface, ~1/2 at a straight mesh border, so borders
  are not brightened).  A query point on a surfel (``r = 0``) is the case the
  closed form of the surfel's own disk handled, generalised to the whole
  neighbourhood.

For a uniformly lit plane this gives ``M = Rd_total E / pi`` to 0.1 % at
``h = 0.5`` mm for Rd in [0.2, 0.8] and 1/sigma_tr in [0.6, 4] mm, at any
query position (tested to 1 %); a source concentrated in one surfel gives
``Rd(r) P / pi`` exactly beyond ``rho2`` and within ``w (kappa - 1)``
inside.  The default ``rho2 = 4 h`` with ``h = sqrt(median surfel area)``,
``rho1 = 0.3 rho2`` (``near_radius`` overrides ``rho2``; 0 disables the
near-field treatment: plain point sampling).  Nodes within ``rho2`` of the
query point are always opened, so the near field is exact in the hierarchy.

References
----------
.. [1] H. W. Jensen, J. Buhler, "A Rapid Hierarchical Rendering Technique for
   Translucent Materials", SIGGRAPH 2002, §3.
.. [2] H. W. Jensen, S. R. Marschner, M. Levoy, P. Hanrahan, "A Practical
   Model for Subsurface Light Transport", SIGGRAPH 2001, Eqs. 4-5.
.. [3] T. Weyrich et al., "Analysis of Human Faces using a Measurement-Based
   Skin Reflectance Model", SIGGRAPH 2006, §9.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.model.checks import as_real, nonnegative_scalar
from faceskin.model.fresnel import ETA_SKIN, A, check_eta
from faceskin.model.dipole import check_coefficients, rd_profile_r2
from faceskin.model.dipole_kernels import (
    I_ALPHA,
    I_SIGMA_TR,
    I_ZR,
    I_ZV,
    N_CONSTANTS,
    constants_from_coefficients,
    disk_integral,
    profile_r2_derivatives,
)
# the tree integrate() traverses (build_tree: for the examples below)
from faceskin.render.surfel_tree import SurfelTree, build_tree, check_points, check_surfels

__all__ = [
    "DEFAULT_EPS",
    "NEAR_INNER_FRACTION",
    "NEAR_RADIUS_FACTOR",
    "brute_force",
    "default_near_radius",
    "dipole_constants",
    "integrate",
]

DEFAULT_EPS = 0.2
"""Default solid-angle threshold ``ΔΩ = A_node / d^2`` of :func:`integrate` (module docstring)."""

NEAR_RADIUS_FACTOR = 4.0
"""Default near-field radius ``rho2`` in units of ``h = sqrt(median surfel area)``."""

NEAR_INNER_FRACTION = 0.3
"""``rho1 / rho2``: the partition of unity is 1 inside ``rho1``."""

_STACK_SIZE = 256  # > 8 children x 22 levels (the tree's 21-bit-per-axis Morton codes)
_N_GAUSS = 8
_N_CHANNELS = 3


# ----------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------
def _check_eta(eta) -> float:
    """A scalar ``eta`` (:func:`faceskin.model.fresnel.check_eta`)."""
    e = check_eta(eta)
    if e.ndim:
        raise InputError(f"eta must be a single real number, got {eta!r}")
    return float(e)


def dipole_constants(sigma_s_prime, sigma_a, *, eta=ETA_SKIN) -> np.ndarray:
    """Per-point, per-channel dipole constants ``[alpha', sigma_tr, zr, zv]``.

    Jensen et al. 2001 §2.4: ``sigma_t' = sigma_s' + sigma_a``,
    ``alpha' = sigma_s' / sigma_t'``, ``sigma_tr = sqrt(3 sigma_a sigma_t')``,
    ``zr = 1 / sigma_t'``, ``zv = zr (1 + 4 A(eta) / 3)``.

    Parameters
    ----------
    sigma_s_prime, sigma_a : array_like, broadcast, mm^-1
        Reduced scattering and absorption coefficients, finite, >= 0, with
        ``sigma_s' + sigma_a > 0``.  Per channel in the last axis, e.g.
        ``(M, 3)`` or ``(3,)``.
    eta : float, keyword-only
        ``n_skin / n_air`` (> 0), through ``A(eta)``.

    Returns
    -------
    constants : ndarray, float64, shape ``broadcast + (4,)``
        Pass as ``constants=`` to :func:`integrate` / :func:`brute_force`.

    Raises
    ------
    InputError
        Negative, non-finite or all-zero coefficients; shapes that do not
        broadcast; bad ``eta``.
    """
    e = _check_eta(eta)
    s, a = check_coefficients(sigma_s_prime, sigma_a)
    return constants_from_coefficients(s, a, float(A(e)))


def _query_constants(n_query: int, sigma_s_prime, sigma_a, constants, eta) -> np.ndarray:
    """(M, 3, 4) contiguous constants from either the coefficients or ``constants``."""
    if constants is None:
        if sigma_s_prime is None or sigma_a is None:
            raise InputError("give sigma_s_prime and sigma_a (mm^-1), or constants=")
        k = dipole_constants(sigma_s_prime, sigma_a, eta=eta)
    else:
        if sigma_s_prime is not None or sigma_a is not None:
            raise InputError("give either sigma_s_prime and sigma_a or constants=, not both")
        k = as_real(constants, "constants")
        if k.ndim < 1 or k.shape[-1] != N_CONSTANTS or not np.all(np.isfinite(k)):
            raise InputError(f"constants must be finite with a last axis of {N_CONSTANTS} (dipole_constants)")
        if np.any(k[..., I_ZR] <= 0.0) or np.any(k[..., I_ZV] < k[..., I_ZR]) or np.any(k[..., I_SIGMA_TR] < 0.0):
            raise InputError("constants are not dipole constants (need zr > 0, zv >= zr, sigma_tr >= 0)")
    try:
        k = np.broadcast_to(k, (n_query, _N_CHANNELS, N_CONSTANTS))
    except ValueError:
        raise InputError(
            f"dipole coefficients of shape {k.shape[:-1]} do not broadcast to the query points "
            f"({n_query}, 3)"
        ) from None
    return np.ascontiguousarray(k)


def default_near_radius(areas) -> float:
    """Default near-field radius ``rho2 = NEAR_RADIUS_FACTOR sqrt(median(areas))`` (mm).

    Parameters
    ----------
    areas : (N,) array_like, mm^2

    Returns
    -------
    rho2 : float, mm
    """
    ar = as_real(areas, "areas")
    if ar.size == 0:
        raise InputError("areas is empty")
    return NEAR_RADIUS_FACTOR * float(np.sqrt(np.median(ar)))


def _near_parameters(near_radius, spacing: float) -> tuple[float, float, np.ndarray, np.ndarray, float]:
    """``rho1, rho2``, the Gauss-Legendre nodes/weights of the band and ``∫ w dA``."""
    if near_radius is None:
        rho2 = NEAR_RADIUS_FACTOR * spacing
    else:
        rho2 = nonnegative_scalar(near_radius, "near_radius", "mm")
    rho1 = NEAR_INNER_FRACTION * rho2
    x, wq = np.polynomial.legendre.leggauss(_N_GAUSS)
    t = 0.5 * (x + 1.0)
    # -dw/dr dr = S'(t) dt = 6 t (1 - t) dt on the band t in [0, 1]
    weights = 0.5 * wq * 6.0 * t * (1.0 - t)
    radii = rho1 + (rho2 - rho1) * t
    area_w = float(np.sum(weights * np.pi * radii * radii))  # ∫ w dA = ∫ pi r^2 (-w') dr, exact
    return rho1, rho2, np.ascontiguousarray(radii), np.ascontiguousarray(weights), area_w


# ----------------------------------------------------------------------------
# integration kernels
# ----------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _near_weight(r: float, rho1: float, rho2: float) -> float:
    """Partition of unity ``w(r)``: 1 inside rho1, smoothstep down to 0 at rho2."""
    if r <= rho1:
        return 1.0
    if r >= rho2:
        return 0.0
    t = (r - rho1) / (rho2 - rho1)
    return 1.0 - t * t * (3.0 - 2.0 * t)


@numba.njit(cache=True, nogil=True)
def _near_integral(k, radii, weights) -> float:
    """``∫ Rd w dA = ∫ G(r) (-w'(r)) dr`` over the band (Gauss-Legendre nodes precomputed)."""
    total = 0.0
    for q in range(radii.shape[0]):
        total += weights[q] * disk_integral(radii[q], k[I_ALPHA], k[I_SIGMA_TR], k[I_ZR], k[I_ZV])
    return total


@numba.njit(cache=True, nogil=True)
def _finish_point(far, near_e, near_d, cov, k_m, rho2, radii, weights, area_w, out_m):
    """Combine far sum and rescaled near-field sum; divide by pi."""
    n_ch = far.shape[0]
    coverage = cov / area_w if (rho2 > 0.0 and area_w > 0.0) else 0.0
    for c in range(n_ch):
        total = far[c]
        if near_d[c] > 0.0:
            kappa_num = _near_integral(k_m[c], radii, weights) * coverage
            total += kappa_num * near_e[c] / near_d[c]
        out_m[c] = total / math.pi


@numba.njit(cache=True, nogil=True, parallel=True)
def _integrate_kernel(
    pos, area, irr,
    n_start, n_end, n_first, n_children, n_lo, n_hi, n_area, n_power, n_centre, n_cov,
    query, consts, eps, order, rho1, rho2, radii, weights, area_w, out,
):
    """Hierarchical evaluation of M at every query point (Jensen & Buhler 2002 §3)."""
    n_query = query.shape[0]
    n_ch = irr.shape[1]
    rho2_sq = rho2 * rho2
    for m in numba.prange(n_query):
        x0 = query[m, 0]
        x1 = query[m, 1]
        x2 = query[m, 2]
        k_m = consts[m]
        far = np.zeros(n_ch)
        near_e = np.zeros(n_ch)
        near_d = np.zeros(n_ch)
        cov = 0.0
        stack = np.empty(_STACK_SIZE, np.int64)
        stack[0] = 0
        sp = 1
        while sp > 0:
            sp -= 1
            k = stack[sp]
            # squared distance from x to the node's box
            d0 = max(n_lo[k, 0] - x0, 0.0, x0 - n_hi[k, 0])
            d1 = max(n_lo[k, 1] - x1, 0.0, x1 - n_hi[k, 1])
            d2 = max(n_lo[k, 2] - x2, 0.0, x2 - n_hi[k, 2])
            box_d2 = d0 * d0 + d1 * d1 + d2 * d2
            if box_d2 > 0.0 and box_d2 >= rho2_sq:
                c0 = n_centre[k, 0] - x0
                c1 = n_centre[k, 1] - x1
                c2 = n_centre[k, 2] - x2
                dist2 = c0 * c0 + c1 * c1 + c2 * c2
                if n_area[k] < eps * dist2:  # ΔΩ = A / d^2 < eps: one source
                    if order == 2:
                        # E[f(|y - x|^2)] ~ F + F_s tr(S) + 2 F_ss u^T S u, u = p - x (Hessian term)
                        sv = n_cov[k]
                        tr_s = sv[0] + sv[1] + sv[2]
                        usu = (c0 * c0 * sv[0] + c1 * c1 * sv[1] + c2 * c2 * sv[2]
                               + 2.0 * (c0 * c1 * sv[3] + c0 * c2 * sv[4] + c1 * c2 * sv[5]))
                        for c in range(n_ch):
                            kc = k_m[c]
                            f, f_s, f_ss = profile_r2_derivatives(
                                dist2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]
                            )
                            far[c] += max(f + f_s * tr_s + 2.0 * f_ss * usu, 0.0) * n_power[k, c]
                    else:
                        for c in range(n_ch):
                            kc = k_m[c]
                            far[c] += (rd_profile_r2(dist2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV])
                                       * n_power[k, c])
                    continue
            if n_children[k] == 0:
                for i in range(n_start[k], n_end[k]):
                    e0 = pos[i, 0] - x0
                    e1 = pos[i, 1] - x1
                    e2 = pos[i, 2] - x2
                    r2 = e0 * e0 + e1 * e1 + e2 * e2
                    a_i = area[i]
                    if r2 < rho2_sq:
                        w = _near_weight(math.sqrt(r2), rho1, rho2)
                        cov += w * a_i
                        for c in range(n_ch):
                            kc = k_m[c]
                            p = rd_profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]) * a_i
                            far[c] += p * (1.0 - w) * irr[i, c]
                            near_e[c] += p * w * irr[i, c]
                            near_d[c] += p * w
                    else:
                        for c in range(n_ch):
                            kc = k_m[c]
                            far[c] += (rd_profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV])
                                       * a_i * irr[i, c])
            else:
                for child in range(n_first[k], n_first[k] + n_children[k]):
                    stack[sp] = child
                    sp += 1
        _finish_point(far, near_e, near_d, cov, k_m, rho2, radii, weights, area_w, out[m])


@numba.njit(cache=True, nogil=True, parallel=True)
def _brute_force_kernel(pos, area, irr, query, consts, rho1, rho2, radii, weights, area_w, out):
    """Exact sum over every surfel for every query point (same near field as the tree)."""
    n_query = query.shape[0]
    n_ch = irr.shape[1]
    for m in numba.prange(n_query):
        k_m = consts[m]
        far = np.zeros(n_ch)
        near_e = np.zeros(n_ch)
        near_d = np.zeros(n_ch)
        cov = 0.0
        for i in range(pos.shape[0]):
            r2 = 0.0
            for d in range(3):
                e = pos[i, d] - query[m, d]
                r2 += e * e
            r = math.sqrt(r2)
            w = _near_weight(r, rho1, rho2) if r < rho2 else 0.0
            cov += w * area[i]
            for c in range(n_ch):
                kc = k_m[c]
                p = rd_profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]) * area[i]
                far[c] += p * (1.0 - w) * irr[i, c]
                near_e[c] += p * w * irr[i, c]
                near_d[c] += p * w
        _finish_point(far, near_e, near_d, cov, k_m, rho2, radii, weights, area_w, out[m])


# ----------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------
def integrate(
    tree: SurfelTree,
    query_positions,
    sigma_s_prime=None,
    sigma_a=None,
    *,
    constants=None,
    eta=ETA_SKIN,
    eps: float = DEFAULT_EPS,
    order: int = 2,
    near_radius: float | None = None,
) -> np.ndarray:
    """Subsurface exitance ``M(x)`` at query points, hierarchically (Jensen & Buhler 2002).

    ``M(x) = (1/pi) ∫ Rd(|xi - x|; params at x) E_t(xi) dA(xi)``; the radiance
    is ``L_sss = Ft(eta, wo) M`` (the caller applies ``Ft(eta, wo)``).

    Parameters
    ----------
    tree : SurfelTree
        From :func:`build_tree` (surfels with their ``E_t``).
    query_positions : (M, 3) array_like, mm
        Points where ``M`` is wanted (finite); they may coincide with surfels.
    sigma_s_prime, sigma_a : array_like, mm^-1
        Per-point, per-channel coefficients at the query points, broadcast to
        ``(M, 3)`` (``(3,)`` for one material).  Or give ``constants``.
    constants : array_like, keyword-only
        Precomputed :func:`dipole_constants`, broadcast to ``(M, 3, 4)``.
    eta : float, keyword-only
        ``n_skin / n_air`` (default 1.3); used with the coefficients only.
    eps : float, keyword-only
        Solid-angle threshold (>= 0): a node is one source when
        ``A_node / |x - p_node|^2 < eps`` (0: never, i.e. exact).
        Default :data:`DEFAULT_EPS`; errors per eps in ``docs/experiments.md``.
    order : {2, 0}, keyword-only
        2 (default): a node source includes the second-order term of its
        spatial spread; 0: Jensen & Buhler's monopole (module docstring).
    near_radius : float, keyword-only
        ``rho2`` of the near-field treatment, mm (module docstring); default
        ``NEAR_RADIUS_FACTOR * tree.spacing_mm``; 0 disables it.

    Returns
    -------
    M : (M, 3) ndarray, float64
        Radiant exitance per pi (units of ``E_t``; ``L = Ft M``).

    Raises
    ------
    InputError
        Bad shapes or values (see :func:`dipole_constants`), ``eps < 0``,
        ``near_radius < 0``.

    Notes
    -----
    Work per query point grows like ``log N / eps`` (Jensen & Buhler 2002);
    the loop over points is ``numba.prange`` (all cores numba is given).

    Examples
    --------
    A uniformly lit plane gives ``Rd_total E / pi``:

    >>> g = np.arange(-60, 61) * 0.5
    >>> xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    >>> pts = np.column_stack([xy, np.zeros(len(xy))])
    >>> tree = build_tree(pts, np.full(len(pts), 0.25), np.ones((len(pts), 3)))
    >>> m = integrate(tree, [[0.0, 0.0, 0.0]], [1.0, 1.0, 1.0], [0.05, 0.05, 0.05])
    >>> from faceskin.model.dipole import rd_translucency_from_coefficients
    >>> rd = rd_translucency_from_coefficients(1.0, 0.05)[0]
    >>> bool(abs(m[0, 0] * np.pi / rd - 1.0) < 0.01)
    True
    """
    if not isinstance(tree, SurfelTree):
        raise InputError(f"tree must be a SurfelTree (build_tree), got {type(tree).__name__}")
    q = check_points(query_positions, "query_positions")
    eps_f = nonnegative_scalar(eps, "eps")
    if isinstance(order, bool) or order not in (0, 2):
        raise InputError(f"order must be 0 (monopole) or 2 (with the second-order term), got {order!r}")
    k = _query_constants(q.shape[0], sigma_s_prime, sigma_a, constants, eta)
    rho1, rho2, radii, weights, area_w = _near_parameters(near_radius, tree.spacing_mm)
    out = np.zeros((q.shape[0], _N_CHANNELS))
    if q.shape[0] == 0:
        return out
    _integrate_kernel(
        tree.positions, tree.areas, tree.irradiance,
        tree.node_start, tree.node_end, tree.node_first_child, tree.node_n_children,
        tree.node_lo, tree.node_hi, tree.node_area, tree.node_power, tree.node_centre, tree.node_cov,
        q, k, eps_f, int(order), rho1, rho2, radii, weights, area_w, out,
    )
    return out


def brute_force(
    positions,
    areas,
    irradiance,
    query_positions,
    sigma_s_prime=None,
    sigma_a=None,
    *,
    constants=None,
    eta=ETA_SKIN,
    near_radius: float | None = None,
) -> np.ndarray:
    """Exact ``O(N M)`` evaluation of ``M(x)``: the reference for :func:`integrate`.

    Same integrand and near-field treatment as :func:`integrate`, summed over
    every surfel (no hierarchy), so the difference between the two is the
    hierarchy's error alone.

    Parameters
    ----------
    positions, areas, irradiance : as in :func:`build_tree`
    query_positions : (M, 3) array_like, mm
    sigma_s_prime, sigma_a, constants, eta, near_radius : as in :func:`integrate`
        ``near_radius`` defaults to :func:`default_near_radius` of ``areas``
        (the same as the tree's default).

    Returns
    -------
    M : (M, 3) ndarray, float64
    """
    pos, ar, irr = check_surfels(positions, areas, irradiance)
    q = check_points(query_positions, "query_positions")
    k = _query_constants(q.shape[0], sigma_s_prime, sigma_a, constants, eta)
    rho1, rho2, radii, weights, area_w = _near_parameters(near_radius, float(np.sqrt(np.median(ar))))
    out = np.zeros((q.shape[0], _N_CHANNELS))
    if q.shape[0] == 0:
        return out
    _brute_force_kernel(pos, ar, irr, q, k, rho1, rho2, radii, weights, area_w, out)
    return out
