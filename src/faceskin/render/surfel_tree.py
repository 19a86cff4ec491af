"""The surfel octree of Jensen & Buhler 2002 (§3): surfels in Morton order, node aggregates in flat arrays.

The hierarchical dipole integrator (:mod:`faceskin.render.subsurface`)
treats a distant cluster of surfels as one source; this module builds the
clusters:

* :func:`build_tree` -- sorts the surfels by 63-bit Morton code (21 bits per
  axis in their bounding cube) and makes the octree the prefix tree of the
  codes (numba), each node holding its total area ``A_node``, total power
  ``P_node = sum_i E_t,i A_i`` per channel, the luminance-power-weighted mean
  position ``p_node`` and covariance ``S`` of its surfels, and its tight
  bounding box;
* :meth:`SurfelTree.with_irradiance` -- the same tree re-aggregated for
  another irradiance (another light) without re-sorting.

The node position is weighted by the luminance of the power (Rec. 709
weights, :data:`faceskin.model.color.REC709_LUMINANCE`) so that a node
across a shadow boundary sits where its light is; a node with no light uses
its area-weighted centroid.  The covariance about that mean,
``S = sum_i w_i (x_i - p)(x_i - p)^T / sum_i w_i`` with ``w_i`` the
luminance of ``E_t,i A_i``, is what the integrator's second-order term needs.

References
----------
.. [1] H. W. Jensen, J. Buhler, "A Rapid Hierarchical Rendering Technique for
   Translucent Materials", SIGGRAPH 2002, §3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.model.checks import as_real, finite, nonnegative, positive
from faceskin.model.color import REC709_LUMINANCE

__all__ = ["SurfelTree", "build_tree", "check_irradiance", "check_points", "check_surfels"]

_LUMINANCE = REC709_LUMINANCE
_MORTON_BITS = 21  # per axis: 63-bit codes
_N_CHANNELS = 3


# ----------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------
def check_points(x, name: str) -> np.ndarray:
    """``x`` as a contiguous ``(N, 3)`` float64 array of finite points (mm); InputError naming ``name`` otherwise."""
    p = as_real(x, name)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3) (mm), got {p.shape}")
    return np.ascontiguousarray(finite(p, name))


def check_surfels(positions, areas, irradiance) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Contiguous float64 ``(positions (N, 3), areas (N,), irradiance (N, 3))`` of N >= 1 surfels, checked.

    Positions finite (mm), areas finite and > 0 (mm^2), irradiance finite and
    >= 0; InputError otherwise.
    """
    pos = check_points(positions, "positions")
    n = pos.shape[0]
    if n == 0:
        raise InputError("positions is empty: at least one surfel is needed")
    ar = as_real(areas, "areas")
    if ar.shape != (n,):
        raise InputError(f"areas must have shape ({n},) (mm^2, one per surfel), got {ar.shape}")
    positive(ar, "areas")
    irr = check_irradiance(irradiance, n)
    return pos, np.ascontiguousarray(ar), irr


def check_irradiance(irradiance, n: int) -> np.ndarray:
    """``irradiance`` as a contiguous ``(n, 3)`` float64 array (RGB ``E_t`` per surfel), finite and >= 0."""
    irr = as_real(irradiance, "irradiance")
    if irr.shape != (n, _N_CHANNELS):
        raise InputError(f"irradiance must have shape ({n}, 3) (RGB E_t per surfel), got {irr.shape}")
    nonnegative(irr, "irradiance")
    return np.ascontiguousarray(irr)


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
    normals : (N, 3) float64 or None -- unit surface normals, if given (the integrator's sheet test)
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
    normals: np.ndarray | None = None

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
        irr = check_irradiance(irradiance, self.n_surfels)[self.order]
        irr = np.ascontiguousarray(irr)
        lo, hi, area, power, centre, cov = _aggregate_kernel(
            self.node_start, self.node_end, self.node_first_child, self.node_n_children,
            self.positions, self.areas, irr, np.array(_LUMINANCE),
        )
        return SurfelTree(
            self.positions, self.areas, irr, self.order,
            self.node_start, self.node_end, self.node_first_child, self.node_n_children,
            lo, hi, area, power, centre, cov, self.leaf_size, self.spacing_mm, self.normals,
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


def build_tree(positions, areas, irradiance, *, leaf_size: int = 8, normals=None) -> SurfelTree:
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
    normals : (N, 3) array_like, keyword-only
        Unit surface normals of the surfels (optional): the integrator's near field then tells the
        query point's own sheet of surface from another one close by (:mod:`faceskin.render.near_field`).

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
    pos, ar, irr = check_surfels(positions, areas, irradiance)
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
    nrm_t = None
    if normals is not None:
        nrm = check_points(normals, "normals")
        if nrm.shape != pos.shape:
            raise InputError(f"normals must have shape {pos.shape} (one per surfel), got {nrm.shape}")
        nrm_t = np.ascontiguousarray(nrm[order])
    return SurfelTree(
        pos_t, ar_t, irr_t, order, start, end, first, n_children,
        lo, hi, node_area, power, centre, cov, int(leaf_size), float(np.sqrt(np.median(ar))), nrm_t,
    )
