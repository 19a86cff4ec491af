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
1/sigma_t'``, 0.05-0.5 mm for skin), narrower than a realistic surfel spacing
``h`` (0.3-0.5 mm), so evaluating it at surfel centres misses the peak. Within
``rho2`` of the query point the integral is split by a smooth partition of
unity into a far part summed over the points and a near part rescaled to its
closed-form integral (:mod:`faceskin.render.near_field`, which says how and
why). The default ``rho2 = 4 h`` with ``h = sqrt(median surfel area)``,
``rho1 = 0.3 rho2`` (``near_radius`` overrides ``rho2``; 0 disables the
near-field treatment: plain point sampling); nodes within ``rho2`` of the query
point are always opened, so the near field is exact in the hierarchy. With
``sub_texels`` the near field is summed over the surfels' sub-texel samples,
and with ``normals`` (tree) and ``query_normals`` a point on another sheet of
surface is summed as a far point: both measured in ``benchmarks/convergence.py``.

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
    profile_r2_derivatives,
)
# the surfels within rho2 of a query point (the partition of unity, the near part's irradiance)
from faceskin.render.near_field import (CORE_RADIUS_FACTOR, NEAR_INNER_FRACTION, NEAR_RADIUS_FACTOR, SUB_TEXEL_MARGIN,
                                        SubTexelGrid, add_near_point, finish_point,
                                        near_accumulate, near_parameters, near_state, sub_texel_near)
# the tree integrate() traverses (build_tree: for the examples below)
from faceskin.render.surfel_tree import SurfelTree, build_tree, check_irradiance, check_points, check_surfels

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

_STACK_SIZE = 256  # > 8 children x 22 levels (the tree's 21-bit-per-axis Morton codes)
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


# ----------------------------------------------------------------------------
# integration kernels
# ----------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True, parallel=True)
def _integrate_kernel(
    pos, area, irr,
    n_start, n_end, n_first, n_children, n_lo, n_hi, n_area, n_power, n_centre, n_cov,
    query, consts, eps, order, prm, radii, weights, core_radii, core_weights, area_w, query_e,
    use_grid, reach, surfel_texels, windows, sub_f, parent_pos, fine_pos, fine_area, fine_irr, fine_normal,
    sheets, tree_normals, query_normals, out,
):
    """Hierarchical evaluation of M at every query point (Jensen & Buhler 2002 §3)."""
    n_query = query.shape[0]
    n_ch = irr.shape[1]
    rho2_sq = prm[1] * prm[1]
    open_sq = reach * reach if use_grid else rho2_sq  # nodes nearer than this are opened
    for m in numba.prange(n_query):
        x0 = query[m, 0]
        x1 = query[m, 1]
        x2 = query[m, 2]
        k_m = consts[m]
        far = np.zeros(n_ch)
        state = near_state()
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
            if box_d2 > 0.0 and box_d2 >= open_sq:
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
                    if (use_grid and r2 < open_sq and windows[m, 0] <= surfel_texels[i, 0] <= windows[m, 2]
                            and windows[m, 1] <= surfel_texels[i, 1] <= windows[m, 3]):
                        continue  # summed over its sub-texels below
                    if r2 < rho2_sq:
                        add_near_point(state, far, r2, a_i, irr[i], k_m, prm, sheets,
                                       tree_normals[np.int64(i) if sheets else np.int64(0)],
                                       query_normals[np.int64(m) if sheets else np.int64(0)])
                    else:
                        for c in range(n_ch):
                            kc = k_m[c]
                            far[c] += (rd_profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV])
                                       * a_i * irr[i, c])
            else:
                for child in range(n_first[k], n_first[k] + n_children[k]):
                    stack[sp] = child
                    sp += 1
        if use_grid:
            sub_texel_near(state, far, x0, x1, x2, windows[m, 0], windows[m, 1], windows[m, 2], windows[m, 3], sub_f,
                           parent_pos, fine_pos, fine_area, fine_irr, k_m, prm, reach, sheets, query_normals[m],
                           fine_normal)
        finish_point(far, state, k_m, prm, radii, weights, core_radii, core_weights, area_w, query_e[m], out[m])


@numba.njit(cache=True, nogil=True, parallel=True)
def _brute_force_kernel(pos, area, irr, query, consts, prm, radii, weights, core_radii, core_weights, area_w, out):
    """Exact sum over every surfel for every query point (same near field as the tree)."""
    n_query = query.shape[0]
    n_ch = irr.shape[1]
    for m in numba.prange(n_query):
        k_m = consts[m]
        far = np.zeros(n_ch)
        state = near_state()
        for i in range(pos.shape[0]):
            e0 = pos[i, 0] - query[m, 0]
            e1 = pos[i, 1] - query[m, 1]
            e2 = pos[i, 2] - query[m, 2]
            r2 = e0 * e0 + e1 * e1 + e2 * e2
            if r2 < prm[1] * prm[1]:
                near_accumulate(state, far, r2, area[i], irr[i], k_m, prm)
            else:
                for c in range(n_ch):
                    kc = k_m[c]
                    far[c] += (rd_profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV])
                               * area[i] * irr[i, c])
        finish_point(far, state, k_m, prm, radii, weights, core_radii, core_weights, area_w, far, out[m])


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
    sub_texels: SubTexelGrid | None = None,
    query_uv=None,
    query_normals=None,
    query_irradiance=None,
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
    sub_texels : SubTexelGrid, keyword-only
        The surfels' sub-texel samples with their ``E_t``
        (:meth:`~faceskin.render.near_field.SubTexelGrid.with_irradiance`; its ``texels`` in the order the
        tree was built from): the near field is summed over them where they lie in the query point's atlas
        window (:mod:`faceskin.render.near_field`). Needs ``query_uv``. None: over the surfels.
    query_uv : (M, 2) array_like, keyword-only
        The query points' atlas coordinates (glTF convention), with ``sub_texels``.
    query_normals : (M, 3) array_like, keyword-only
        The query points' unit surface normals: with a tree built with ``normals`` (and ``sub_texels``
        with theirs), a point within ``rho2`` on another sheet of surface is summed as a far point
        (:data:`~faceskin.render.near_field.SHEET_COS`).
    query_irradiance : (M, 3) array_like, keyword-only
        ``E_t`` at the query points themselves (the renderer's camera samples, their own shadow rays): the
        near field's core, within ``CORE_RADIUS_FACTOR`` point spacings of the query point, takes it instead
        of the points' (:mod:`faceskin.render.near_field`). None: no core.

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
    core = 0.0
    query_e = np.zeros((1, 3))
    if query_irradiance is not None:
        query_e = check_irradiance(query_irradiance, q.shape[0])
        fine = (tree.spacing_mm if sub_texels is None or sub_texels.factor < 1
                else float(np.sqrt(np.median(sub_texels.area[sub_texels.area > 0]))))
        core = CORE_RADIUS_FACTOR * fine
    prm, radii, weights, core_radii, core_weights, area_w = near_parameters(near_radius, tree.spacing_mm, core)
    rho2 = float(prm[1])
    if prm[3] == 0.0:
        query_e = np.zeros((q.shape[0], 3))  # not read
    out = np.zeros((q.shape[0], _N_CHANNELS))
    if q.shape[0] == 0:
        return out
    grid_args = _grid_args(sub_texels, query_uv, tree, q.shape[0], rho2)
    sheets = query_normals is not None and tree.normals is not None
    if sheets:
        qn = check_points(query_normals, "query_normals")
        if qn.shape != q.shape:
            raise InputError(f"query_normals must have shape {q.shape} (one per query point), got {qn.shape}")
        sheet_args = (True, tree.normals, qn)
    else:
        sheet_args = (False, np.zeros((1, 3)), np.zeros((1, 3)))
    _integrate_kernel(
        tree.positions, tree.areas, tree.irradiance,
        tree.node_start, tree.node_end, tree.node_first_child, tree.node_n_children,
        tree.node_lo, tree.node_hi, tree.node_area, tree.node_power, tree.node_centre, tree.node_cov,
        q, k, eps_f, int(order), prm, radii, weights, core_radii, core_weights, area_w, query_e, *grid_args,
        *sheet_args, out,
    )
    return out


def _grid_args(grid, query_uv, tree: SurfelTree, n_query: int, rho2: float) -> tuple:
    """The kernel's sub-texel arguments (``use_grid`` False and empty arrays without a grid)."""
    if grid is None:
        z2, z3 = np.zeros((1, 1)), np.zeros((1, 1, 3))
        zi = np.zeros((1, 4), np.int64)
        return False, 0.0, zi, zi, 1, z3, z3, z2, z3, z3
    if not isinstance(grid, SubTexelGrid) or grid.irradiance is None:
        raise InputError("sub_texels must be a SubTexelGrid with its irradiance (SubTexelGrid.with_irradiance)")
    if grid.texels.shape != (tree.n_surfels, 2):
        raise InputError(f"sub_texels has {grid.texels.shape[0]} surfel texels, the tree {tree.n_surfels} surfels")
    if query_uv is None or np.shape(query_uv) != (n_query, 2):
        raise InputError(f"query_uv must be ({n_query}, 2) with sub_texels, got {np.shape(query_uv)}")
    reach = rho2 + SUB_TEXEL_MARGIN * tree.spacing_mm  # every sub-texel within rho2 has its surfel within reach
    return (True, reach, np.ascontiguousarray(grid.texels[tree.order]), grid.windows(query_uv, reach), grid.factor,
            grid.parent_position, grid.position, grid.area, grid.irradiance, grid.normal)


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
    prm, radii, weights, core_radii, core_weights, area_w = near_parameters(near_radius, float(np.sqrt(np.median(ar))))
    out = np.zeros((q.shape[0], _N_CHANNELS))
    if q.shape[0] == 0:
        return out
    _brute_force_kernel(pos, ar, irr, q, k, prm, radii, weights, core_radii, core_weights, area_w, out)
    return out
