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

* :func:`build_tree` -- an octree over the surfels in flat arrays (numba),
  each node holding its total area, total power ``sum E_t A`` per channel,
  the luminance-power-weighted mean position and covariance and its tight
  bounding box;
  :meth:`SurfelTree.with_irradiance` re-aggregates the same tree for another
  light without re-sorting;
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
:func:`faceskin.render._dipole_kernels.profile_r2_derivatives`).  It costs
~2x per node and buys ~10x accuracy at the same eps.

Measured hierarchy error (relative to :func:`brute_force`, skin-like
coefficients: Rd = (0.55, 0.35, 0.25), 1/sigma_tr = (1.79, 1.03, 0.65) mm,
the cheek means of Weyrich et al. 2006 Table 2; ``leaf_size = 8``; query
points = surfels; RMS = ``||M_h - M_b|| / ||M_b||`` over all points and
channels, max = ``max |M_h - M_b| / M_b`` over points with ``M_b`` above 1 %
of its maximum; time = all surfels of (a) queried, 2 cores, shared machine):

    =====  ===============  ===============  ===============  ===============  ===========
    eps    (a) order 0      (a) order 2      (b) order 0      (b) order 2      time (a), s
           RMS / max        RMS / max        RMS / max        RMS / max        o. 0 / o. 2
    =====  ===============  ===============  ===============  ===============  ===========
    1.0    3.08 / 27.4      0.65 / 8.2       1.73 / 26.8      0.43 / 7.3       0.17 / 0.37
    0.5    1.71 / 19.7      0.17 / 2.9       1.12 / 19.2      0.14 / 4.0       0.24 / 0.39
    0.2    0.67 / 9.4       0.024 / 0.63     0.50 / 7.5       0.027 / 0.45     0.38 / 0.70
    0.1    0.28 / 3.7       0.005 / 0.11     0.20 / 2.9       0.006 / 0.24     0.67 / 1.5
    0.05   0.075 / 1.7      0.0008 / 0.027   0.052 / 0.72     0.0009 / 0.023   1.9 / 2.8
    0.02   0.010 / 0.35     0.0001 / 0.002   0.006 / 0.15     0.00004 / 0.002  2.9 / 6.3
    =====  ===============  ===============  ===============  ===============  ===========

(all errors in %).  Scenes: (a) 201 x 201 surfels at 0.5 mm, light 30 mm
above the centre, hard shadow for x > 8 mm; (b) 31,000 Fibonacci-lattice
surfels on the sphere (~0.6 mm apart), light 70 mm above the pole, a straight
hard shadow (an occluding half-plane) across the lit cap, and the
terminator; 4,000 query surfels each, 1,500 of them lit.  The largest errors
sit in the shadow next to its edge, where all light comes from afar.  The
default, ``DEFAULT_EPS = 0.2`` with ``order=2``, has RMS < 0.03 % and max
< 0.7 % in both scenes (well inside the brief's 1 % RMS) at the cost of the
monopole at eps = 0.1; ``tests/render/test_subsurface.py`` asserts
RMS < 0.1 % and max < 1.5 % at the default (and RMS < 0.5 %, max < 5 % for
the monopole at eps = 0.1) on smaller versions of both scenes.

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
  :func:`faceskin.render._dipole_kernels.disk_integral`, 8-point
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
from dataclasses import dataclass

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.model.fresnel import ETA_SKIN, A, check_eta
from faceskin.model.dipole import check_coefficients
from faceskin.render._dipole_kernels import (
    I_ALPHA,
    I_SIGMA_TR,
    I_ZR,
    I_ZV,
    N_CONSTANTS,
    constants_from_coefficients,
    disk_integral,
    profile_r2,
    profile_r2_derivatives,
)
from faceskin.model.color import REC709_LUMINANCE

__all__ = [
    "DEFAULT_EPS",
    "NEAR_INNER_FRACTION",
    "NEAR_RADIUS_FACTOR",
    "SurfelTree",
    "brute_force",
    "build_tree",
    "default_near_radius",
    "dipole_constants",
    "integrate",
]

DEFAULT_EPS = 0.2
"""Default solid-angle threshold ``ΔΩ = A_node / d^2`` of :func:`integrate` (see the table above)."""

NEAR_RADIUS_FACTOR = 4.0
"""Default near-field radius ``rho2`` in units of ``h = sqrt(median surfel area)``."""

NEAR_INNER_FRACTION = 0.3
"""``rho1 / rho2``: the partition of unity is 1 inside ``rho1``."""

_LUMINANCE = REC709_LUMINANCE
_MORTON_BITS = 21  # per axis: 63-bit codes
_STACK_SIZE = 256  # > 8 children x 22 levels
_N_GAUSS = 8
_N_CHANNELS = 3


# ----------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------
def _as_float_array(x, name: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a real array: {exc}") from None
    return a


def _check_points(x, name: str) -> np.ndarray:
    p = _as_float_array(x, name)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3) (mm), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise InputError(f"{name} contains NaN or Inf")
    return np.ascontiguousarray(p)


def _check_surfels(positions, areas, irradiance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    pos = _check_points(positions, "positions")
    n = pos.shape[0]
    if n == 0:
        raise InputError("positions is empty: at least one surfel is needed")
    ar = _as_float_array(areas, "areas")
    if ar.shape != (n,):
        raise InputError(f"areas must have shape ({n},) (mm^2, one per surfel), got {ar.shape}")
    if not np.all(np.isfinite(ar)) or np.any(ar <= 0.0):
        raise InputError("areas must be finite and > 0 (mm^2)")
    irr = _check_irradiance(irradiance, n)
    return pos, np.ascontiguousarray(ar), irr


def _check_irradiance(irradiance, n: int) -> np.ndarray:
    irr = _as_float_array(irradiance, "irradiance")
    if irr.shape != (n, _N_CHANNELS):
        raise InputError(f"irradiance must have shape ({n}, 3) (RGB E_t per surfel), got {irr.shape}")
    if not np.all(np.isfinite(irr)) or np.any(irr < 0.0):
        raise InputError("irradiance must be finite and >= 0")
    return np.ascontiguousarray(irr)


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
        k = _as_float_array(constants, "constants")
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
    ar = _as_float_array(areas, "areas")
    if ar.size == 0:
        raise InputError("areas is empty")
    return NEAR_RADIUS_FACTOR * float(np.sqrt(np.median(ar)))


def _near_parameters(near_radius, spacing: float) -> tuple[float, float, np.ndarray, np.ndarray, float]:
    """``rho1, rho2``, the Gauss-Legendre nodes/weights of the band and ``∫ w dA``."""
    if near_radius is None:
        rho2 = NEAR_RADIUS_FACTOR * spacing
    else:
        try:
            rho2 = float(near_radius)
        except (TypeError, ValueError):
            raise InputError(f"near_radius must be a real number (mm), got {near_radius!r}") from None
        if not math.isfinite(rho2) or rho2 < 0.0:
            raise InputError(f"near_radius must be finite and >= 0 (mm), got {near_radius!r}")
    rho1 = NEAR_INNER_FRACTION * rho2
    x, wq = np.polynomial.legendre.leggauss(_N_GAUSS)
    t = 0.5 * (x + 1.0)
    # -dw/dr dr = S'(t) dt = 6 t (1 - t) dt on the band t in [0, 1]
    weights = 0.5 * wq * 6.0 * t * (1.0 - t)
    radii = rho1 + (rho2 - rho1) * t
    area_w = float(np.sum(weights * np.pi * radii * radii))  # ∫ w dA = ∫ pi r^2 (-w') dr, exact
    return rho1, rho2, np.ascontiguousarray(radii), np.ascontiguousarray(weights), area_w


# ----------------------------------------------------------------------------
# the tree
# ----------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class SurfelTree:
    """Octree over surfels in flat arrays (built by :func:`build_tree`).

    Surfels are stored in tree (Morton) order; ``order[i]`` is the caller's
    index of tree surfel ``i``.  Node ``k`` owns surfels
    ``node_start[k]:node_end[k]``; its children are the nodes
    ``node_first_child[k] : node_first_child[k] + node_n_children[k]``
    (``node_n_children == 0``: a leaf).  Node 0 is the root.

    Attributes
    ----------
    positions : (N, 3) float64, mm
    areas : (N,) float64, mm^2
    irradiance : (N, 3) float64, E_t per surfel (RGB)
    order : (N,) int64
    node_start, node_end, node_first_child, node_n_children : (K,) int64
    node_lo, node_hi : (K, 3) float64, mm -- tight bounding box
    node_area : (K,) float64, mm^2 -- total area
    node_power : (K, 3) float64 -- total power ``sum E_t A`` per channel
    node_centre : (K, 3) float64, mm -- luminance-power-weighted mean position
    node_cov : (K, 6) float64, mm^2 -- luminance-power-weighted covariance of
        the positions about ``node_centre`` (xx, yy, zz, xy, xz, yz)
    leaf_size : int
    spacing_mm : float -- ``sqrt(median(areas))``, the typical surfel spacing
    """

    positions: np.ndarray
    areas: np.ndarray
    irradiance: np.ndarray
    order: np.ndarray
    node_start: np.ndarray
    node_end: np.ndarray
    node_first_child: np.ndarray
    node_n_children: np.ndarray
    node_lo: np.ndarray
    node_hi: np.ndarray
    node_area: np.ndarray
    node_power: np.ndarray
    node_centre: np.ndarray
    node_cov: np.ndarray
    leaf_size: int
    spacing_mm: float

    @property
    def n_surfels(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_nodes(self) -> int:
        return int(self.node_start.shape[0])

    def with_irradiance(self, irradiance) -> SurfelTree:
        """The same tree with another irradiance (caller's surfel order), re-aggregated.

        Parameters
        ----------
        irradiance : (N, 3) array_like
            ``E_t`` per surfel in the order given to :func:`build_tree`.

        Returns
        -------
        SurfelTree
        """
        irr = _check_irradiance(irradiance, self.n_surfels)[self.order]
        irr = np.ascontiguousarray(irr)
        lo, hi, area, power, centre, cov = _aggregate_kernel(
            self.node_start, self.node_end, self.node_first_child, self.node_n_children,
            self.positions, self.areas, irr, np.array(_LUMINANCE),
        )
        return SurfelTree(
            self.positions, self.areas, irr, self.order,
            self.node_start, self.node_end, self.node_first_child, self.node_n_children,
            lo, hi, area, power, centre, cov, self.leaf_size, self.spacing_mm,
        )


def _morton_codes(positions: np.ndarray) -> np.ndarray:
    """63-bit Morton codes of the positions quantised in their bounding cube (int64)."""
    lo = positions.min(axis=0)
    extent = float(np.max(positions.max(axis=0) - lo))
    scale = (2**_MORTON_BITS - 1) / extent if extent > 0.0 else 0.0
    q = np.floor((positions - lo) * scale).astype(np.uint64)
    q = np.minimum(q, np.uint64(2**_MORTON_BITS - 1))

    def spread(v: np.ndarray) -> np.ndarray:  # insert two zero bits between the 21 bits
        v = v & np.uint64(0x1FFFFF)
        v = (v | (v << np.uint64(32))) & np.uint64(0x1F00000000FFFF)
        v = (v | (v << np.uint64(16))) & np.uint64(0x1F0000FF0000FF)
        v = (v | (v << np.uint64(8))) & np.uint64(0x100F00F00F00F00F)
        v = (v | (v << np.uint64(4))) & np.uint64(0x10C30C30C30C30C3)
        v = (v | (v << np.uint64(2))) & np.uint64(0x1249249249249249)
        return v

    code = (spread(q[:, 0]) << np.uint64(2)) | (spread(q[:, 1]) << np.uint64(1)) | spread(q[:, 2])
    return code.astype(np.int64)  # < 2^63


@numba.njit(cache=True, nogil=True)
def _build_structure_kernel(codes: np.ndarray, leaf_size: int, n_bits: int):
    """Octree structure over Morton-sorted codes (Jensen & Buhler 2002 §3).

    A node is a range of the sorted codes sharing a prefix; it is split by the
    next 3 bits into its non-empty octants.  A level at which all codes fall in
    one octant is skipped (chains collapsed), so every internal node has >= 2
    children and there are at most ``2 N - 1`` nodes.  Nodes of
    ``<= leaf_size`` surfels, or of identical codes, are leaves.  Children are
    allocated after their parent (``index(child) > index(parent)``).
    """
    n = codes.shape[0]
    cap = 2 * n + 1
    start = np.empty(cap, np.int64)
    end = np.empty(cap, np.int64)
    first = np.full(cap, -1, np.int64)
    n_children = np.zeros(cap, np.int64)
    level = np.zeros(cap, np.int64)
    stack = np.empty(cap, np.int64)
    start[0] = 0
    end[0] = n
    n_nodes = 1
    stack[0] = 0
    sp = 1
    while sp > 0:
        sp -= 1
        k = stack[sp]
        s = start[k]
        e = end[k]
        lvl = level[k]
        while e - s > leaf_size and lvl < n_bits:
            shift = 3 * (n_bits - 1 - lvl)
            if ((codes[s] >> shift) & 7) == ((codes[e - 1] >> shift) & 7):
                lvl += 1  # one octant only: skip the level
                continue
            first[k] = n_nodes
            i = s
            while i < e:
                o = (codes[i] >> shift) & 7
                j = i + 1
                while j < e and ((codes[j] >> shift) & 7) == o:
                    j += 1
                c = n_nodes
                n_nodes += 1
                start[c] = i
                end[c] = j
                level[c] = lvl + 1
                stack[sp] = c
                sp += 1
                n_children[k] += 1
                i = j
            break
    return start[:n_nodes].copy(), end[:n_nodes].copy(), first[:n_nodes].copy(), n_children[:n_nodes].copy()


@numba.njit(cache=True, nogil=True)
def _aggregate_kernel(start, end, first, n_children, pos, area, irr, lum):
    """Bottom-up node sums: bounds, area, power, luminance-weighted mean position.

    Children have larger indices than their parent, so one reverse sweep
    visits every child before its parent.
    """
    k_nodes = start.shape[0]
    n_ch = irr.shape[1]
    lo = np.empty((k_nodes, 3))
    hi = np.empty((k_nodes, 3))
    node_area = np.zeros(k_nodes)
    power = np.zeros((k_nodes, n_ch))
    sum_wx = np.zeros((k_nodes, 3))  # sum of luminance power x position
    sum_w = np.zeros(k_nodes)
    sum_ax = np.zeros((k_nodes, 3))  # sum of area x position
    sum_wxx = np.zeros((k_nodes, 6))  # sum of luminance power x (xx, yy, zz, xy, xz, yz)
    centre = np.empty((k_nodes, 3))
    cov = np.zeros((k_nodes, 6))
    for k in range(k_nodes - 1, -1, -1):
        for d in range(3):
            lo[k, d] = np.inf
            hi[k, d] = -np.inf
        if n_children[k] == 0:
            for i in range(start[k], end[k]):
                a_i = area[i]
                w_i = 0.0
                for c in range(n_ch):
                    p = irr[i, c] * a_i
                    power[k, c] += p
                    w_i += lum[c] * p
                node_area[k] += a_i
                sum_w[k] += w_i
                for d in range(3):
                    x = pos[i, d]
                    lo[k, d] = min(lo[k, d], x)
                    hi[k, d] = max(hi[k, d], x)
                    sum_wx[k, d] += w_i * x
                    sum_ax[k, d] += a_i * x
                x0, x1, x2 = pos[i, 0], pos[i, 1], pos[i, 2]
                sum_wxx[k, 0] += w_i * x0 * x0
                sum_wxx[k, 1] += w_i * x1 * x1
                sum_wxx[k, 2] += w_i * x2 * x2
                sum_wxx[k, 3] += w_i * x0 * x1
                sum_wxx[k, 4] += w_i * x0 * x2
                sum_wxx[k, 5] += w_i * x1 * x2
        else:
            for c_node in range(first[k], first[k] + n_children[k]):
                node_area[k] += node_area[c_node]
                sum_w[k] += sum_w[c_node]
                for c in range(n_ch):
                    power[k, c] += power[c_node, c]
                for d in range(3):
                    lo[k, d] = min(lo[k, d], lo[c_node, d])
                    hi[k, d] = max(hi[k, d], hi[c_node, d])
                    sum_wx[k, d] += sum_wx[c_node, d]
                    sum_ax[k, d] += sum_ax[c_node, d]
                for d in range(6):
                    sum_wxx[k, d] += sum_wxx[c_node, d]
        for d in range(3):
            if sum_w[k] > 0.0:
                centre[k, d] = sum_wx[k, d] / sum_w[k]
            else:
                centre[k, d] = sum_ax[k, d] / node_area[k]
            # rounding must not move the centre out of the box
            centre[k, d] = min(max(centre[k, d], lo[k, d]), hi[k, d])
        if sum_w[k] > 0.0:
            # covariance about the centre: E[x x^T] - c c^T (about the mean: no first-order term)
            inv_w = 1.0 / sum_w[k]
            c0, c1, c2 = centre[k, 0], centre[k, 1], centre[k, 2]
            cov[k, 0] = max(sum_wxx[k, 0] * inv_w - c0 * c0, 0.0)
            cov[k, 1] = max(sum_wxx[k, 1] * inv_w - c1 * c1, 0.0)
            cov[k, 2] = max(sum_wxx[k, 2] * inv_w - c2 * c2, 0.0)
            cov[k, 3] = sum_wxx[k, 3] * inv_w - c0 * c1
            cov[k, 4] = sum_wxx[k, 4] * inv_w - c0 * c2
            cov[k, 5] = sum_wxx[k, 5] * inv_w - c1 * c2
    return lo, hi, node_area, power, centre, cov


def build_tree(positions, areas, irradiance, *, leaf_size: int = 8) -> SurfelTree:
    """Build the surfel octree of Jensen & Buhler 2002 (§3).

    Parameters
    ----------
    positions : (N, 3) array_like, mm
        Surfel centres (finite), N >= 1.
    areas : (N,) array_like, mm^2
        Surfel areas (finite, > 0).
    irradiance : (N, 3) array_like
        Fresnel-transmitted irradiance ``E_t`` per surfel, RGB (finite, >= 0).
    leaf_size : int, keyword-only
        Maximum number of surfels in a leaf (>= 1; default 8).

    Returns
    -------
    SurfelTree

    Raises
    ------
    InputError
        Bad shapes, non-finite values, non-positive areas, negative
        irradiance, ``leaf_size < 1``.

    Notes
    -----
    Surfels are sorted by 63-bit Morton code (21 bits per axis in their
    bounding cube), the octree is the prefix tree of the codes (empty octants
    and single-child levels dropped, at most ``2 N - 1`` nodes), and node
    aggregates are summed bottom-up; both kernels are numba, ``O(N log N)``
    overall (the sort).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> tree = build_tree(rng.random((100, 3)), np.full(100, 0.01), np.ones((100, 3)))
    >>> float(tree.node_area[0]), float(tree.node_power[0, 0])
    (1.0, 1.0)
    """
    pos, ar, irr = _check_surfels(positions, areas, irradiance)
    if isinstance(leaf_size, bool) or not isinstance(leaf_size, (int, np.integer)) or leaf_size < 1:
        raise InputError(f"leaf_size must be an integer >= 1, got {leaf_size!r}")
    codes = _morton_codes(pos)
    order = np.argsort(codes, kind="stable").astype(np.int64)
    codes = np.ascontiguousarray(codes[order])
    start, end, first, n_children = _build_structure_kernel(codes, int(leaf_size), _MORTON_BITS)
    pos_t = np.ascontiguousarray(pos[order])
    ar_t = np.ascontiguousarray(ar[order])
    irr_t = np.ascontiguousarray(irr[order])
    lo, hi, node_area, power, centre, cov = _aggregate_kernel(
        start, end, first, n_children, pos_t, ar_t, irr_t, np.array(_LUMINANCE)
    )
    return SurfelTree(
        pos_t, ar_t, irr_t, order, start, end, first, n_children,
        lo, hi, node_area, power, centre, cov, int(leaf_size), float(np.sqrt(np.median(ar))),
    )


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
                            far[c] += profile_r2(dist2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]) * n_power[k, c]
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
                            p = profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]) * a_i
                            far[c] += p * (1.0 - w) * irr[i, c]
                            near_e[c] += p * w * irr[i, c]
                            near_d[c] += p * w
                    else:
                        for c in range(n_ch):
                            kc = k_m[c]
                            far[c] += profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]) * a_i * irr[i, c]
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
                p = profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]) * area[i]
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
        Default :data:`DEFAULT_EPS`; errors per eps in the module docstring.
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
    q = _check_points(query_positions, "query_positions")
    try:
        eps_f = float(eps)
    except (TypeError, ValueError):
        raise InputError(f"eps must be a real number, got {eps!r}") from None
    if not math.isfinite(eps_f) or eps_f < 0.0:
        raise InputError(f"eps must be finite and >= 0, got {eps!r}")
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
    pos, ar, irr = _check_surfels(positions, areas, irradiance)
    q = _check_points(query_positions, "query_positions")
    k = _query_constants(q.shape[0], sigma_s_prime, sigma_a, constants, eta)
    rho1, rho2, radii, weights, area_w = _near_parameters(near_radius, float(np.sqrt(np.median(ar))))
    out = np.zeros((q.shape[0], _N_CHANNELS))
    if q.shape[0] == 0:
        return out
    _brute_force_kernel(pos, ar, irr, q, k, rho1, rho2, radii, weights, area_w, out)
    return out
