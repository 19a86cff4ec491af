"""Tabulated isotropic BRDFs in the MERL half/diff layout, and bases of them.

A basis is one float32 array ``[1458000, n_basis]`` so that one gather per
sample fetches every basis value (ARCHITECTURE.md). ``space`` says how the
stored tables combine with non-negative coefficients ``c``:

* ``"linear"``:    ``fs = sum_k c_k b_k``            (tables hold ``b_k``)
* ``"cube-root"``: ``fs = (sum_k c_k b_k^(1/3))^3``  (tables hold ``b_k^(1/3)``)

The cube-root space is the paper's perceptual fit space (Weyrich et al. 2006
§7, PAPER.md §4): with a single basis BRDF and ``c = 1`` both spaces give the
same ``fs``.

Lookups
-------
Directions are unit vectors in the local shading frame (normal ``+z``), away
from the surface (:mod:`faceskin.model.halfdiff`). Two interpolations:

* ``"nearest"``: the MERL bin the pair falls into (``merl_index``, exactly as
  ``BRDFRead.cpp``).
* ``"trilinear"``: linear interpolation between the eight bin centres around
  the pair's *continuous* bin coordinates ``(c_h, c_d, c_p)`` (``c_h`` on the
  square-root ``theta_h`` mapping; bin ``i`` has its centre at ``i + 0.5``).
  ``theta_h`` and ``theta_d`` are clamped at the table ends (below the first
  centre and above the last the value of the end bin is used). ``phi_d`` is
  *periodic with period pi*: swapping ``wi`` and ``wo`` keeps the half vector
  and maps the difference vector ``d = (theta_d, phi_d)`` to
  ``(theta_d, phi_d + pi)`` (``wo = 2 (wi.h) h - wi`` is ``d`` rotated by pi
  about ``h``), so reciprocity ``f(wi, wo) = f(wo, wi)`` is exactly
  ``f(theta_h, theta_d, phi_d) = f(theta_h, theta_d, phi_d + pi)``. The 180
  ``phi_d`` bins tile one period ``[0, pi)``; bin 179 (centre
  ``pi - pi/360``) and bin 0 (centre ``pi/360``) are neighbours across
  ``phi_d = 0 = pi``, and the interpolation wraps there. (The additional
  mirror symmetry ``phi_d -> -phi_d`` of most isotropic materials is *not*
  assumed, as in the MERL layout.)

In the cube-root space the stored values ``b^(1/3)`` are interpolated and the
combination is cubed afterwards, so ``evaluate`` is the same function of the
stored tables whatever the space.

Kernels are numba functions (``cache=True, nogil=True``) that fuse the
half/diff index computation of :mod:`faceskin.model.halfdiff` with the
gather; large batches are split over Python threads (``workers``; the
kernels release the GIL). Measured on two cores this matches ``numba.prange``
(``benchmarks/README.md``) without needing a numba threading layer (the
OpenMP / workqueue layers are not fork-safe or not thread-safe under Dask).
The sums over the basis are compiled with fast-math reassociation (so LLVM
vectorises them); the index arithmetic is not, so ``"nearest"`` is
bit-identical to ``merl_index``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from faceskin._parallel import parallel_for
from faceskin.errors import InputError
from faceskin.model.halfdiff import (
    N_PHI_D,
    N_THETA_D,
    N_SAMPLES,
    N_THETA_H,
    continuous_bins_one,
    halfdiff_one,
    index_one,
    merl_bin_pair_one,
)

SPACES = ("linear", "cube-root")
INTERPOLATIONS = ("nearest", "trilinear")

__all__ = [
    "BRDFBasis",
    "INTERPOLATIONS",
    "SPACES",
    "as_directions",
    "directional_albedo",
    "disk_filter",
    "halfvector_quadrature",
    "hemisphere_quadrature",
]

_PARALLEL_MIN = 1 << 15  # below this many items a batch runs on the calling thread
_TH_STRIDE = N_PHI_D * N_THETA_D  # 16200: flat-index stride of one theta_h bin
_TD_STRIDE = N_PHI_D  # 180: stride of one theta_d bin


# ------------------------------------------------------------------ threads ---

def _parallel_for(kernel, n_items: int, args: tuple, workers) -> None:
    """:func:`faceskin._parallel.parallel_for` with this module's batch threshold."""
    parallel_for(kernel, n_items, args, workers, min_items=_PARALLEL_MIN)


# ------------------------------------------------------------------ kernels ---

@numba.njit(cache=True, inline="always")
def _axis_clamped(c, n):
    """Lower neighbour and weight of continuous coordinate ``c`` on ``n`` clamped bins."""
    u = c - 0.5  # bin centres at integer u
    if u <= 0.0:
        return 0, 0.0
    if u >= n - 1:
        return n - 2, 1.0
    i0 = int(u)
    return i0, u - i0


@numba.njit(cache=True, inline="always")
def _trilinear_corners(ch, cd, cp, idx, wgt):
    """The eight flat indices and weights around continuous bin coordinates.

    theta_h, theta_d clamped at the ends; phi_d periodic with period 180 bins
    (pi): reciprocity, see the module docstring.
    """
    i0, fh = _axis_clamped(ch, N_THETA_H)
    j0, fd = _axis_clamped(cd, N_THETA_D)
    u = cp - 0.5
    k0f = math.floor(u)
    fp = u - k0f
    k0 = int(k0f) % N_PHI_D
    k1 = (k0 + 1) % N_PHI_D
    m = 0
    for a in range(2):
        wa = fh if a == 1 else 1.0 - fh
        base_a = (i0 + a) * _TH_STRIDE
        for b in range(2):
            wb = wa * (fd if b == 1 else 1.0 - fd)
            base_b = base_a + (j0 + b) * _TD_STRIDE
            idx[m] = base_b + k0
            wgt[m] = wb * (1.0 - fp)
            idx[m + 1] = base_b + k1
            wgt[m + 1] = wb * fp
            m += 2


# The index arithmetic is compiled without fast-math (so that "nearest" is
# bit-identical to ``merl_index``); the reductions over the basis are compiled
# with reassociation + contraction so that LLVM vectorises them. These helpers
# are ordinary (not numba-inlined) functions: LLVM may still inline them, but
# their instructions keep their own (strict) floating-point flags.
_FAST = {"reassoc", "contract"}


@numba.njit(cache=True, nogil=True)
def _index_xyz(ix, iy, iz, ox, oy, oz):
    """Flat MERL index of one pair, strict floating point (bit-identical to ``merl_index``)."""
    th, _, td, pd = halfdiff_one(ix, iy, iz, ox, oy, oz)
    ch, cd, cp = continuous_bins_one(th, td, pd)
    return index_one(ch, cd, cp)


@numba.njit(cache=True, nogil=True)
def _nearest_row(wi, wo, n):
    return _index_xyz(wi[n, 0], wi[n, 1], wi[n, 2], wo[n, 0], wo[n, 1], wo[n, 2])


@numba.njit(cache=True, nogil=True)
def _corners_xyz(ix, iy, iz, ox, oy, oz, idx, wgt):
    th, _, td, pd = halfdiff_one(ix, iy, iz, ox, oy, oz)
    ch, cd, cp = continuous_bins_one(th, td, pd)
    _trilinear_corners(ch, cd, cp, idx, wgt)


@numba.njit(cache=True, nogil=True)
def _pair_corners(wi, wo, n, idx, wgt):
    _corners_xyz(wi[n, 0], wi[n, 1], wi[n, 2], wo[n, 0], wo[n, 1], wo[n, 2], idx, wgt)


@numba.njit(cache=True, nogil=True)
def _gather_nearest_kernel(tables, wi, wo, out, start, stop):
    n_basis = tables.shape[1]
    for n in range(start, stop):
        row = _nearest_row(wi, wo, n)
        for k in range(n_basis):
            out[n, k] = tables[row, k]


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _gather_trilinear_kernel(tables, wi, wo, out, start, stop):
    n_basis = tables.shape[1]
    idx = np.empty(8, dtype=np.int64)
    wgt = np.empty(8, dtype=np.float64)
    for n in range(start, stop):
        _pair_corners(wi, wo, n, idx, wgt)
        r0, r1, r2, r3, r4, r5, r6, r7 = idx[0], idx[1], idx[2], idx[3], idx[4], idx[5], idx[6], idx[7]
        w0, w1, w2, w3, w4, w5, w6, w7 = wgt[0], wgt[1], wgt[2], wgt[3], wgt[4], wgt[5], wgt[6], wgt[7]
        # basis index innermost over eight rows at once: eight memory streams in flight
        for k in range(n_basis):
            out[n, k] = (w0 * tables[r0, k] + w1 * tables[r1, k] + w2 * tables[r2, k] + w3 * tables[r3, k]
                         + w4 * tables[r4, k] + w5 * tables[r5, k] + w6 * tables[r6, k] + w7 * tables[r7, k])


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _evaluate_nearest_kernel(tables, coeffs, per_point, cube, wi, wo, out, start, stop):
    n_basis = tables.shape[1]
    for n in range(start, stop):
        row = _nearest_row(wi, wo, n)
        c_row = n if per_point else 0
        s = 0.0
        for k in range(n_basis):
            s += coeffs[c_row, k] * tables[row, k]
        out[n] = s * s * s if cube else s


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _evaluate_trilinear_kernel(tables, coeffs, per_point, cube, wi, wo, out, start, stop):
    n_basis = tables.shape[1]
    idx = np.empty(8, dtype=np.int64)
    wgt = np.empty(8, dtype=np.float64)
    for n in range(start, stop):
        _pair_corners(wi, wo, n, idx, wgt)
        c_row = n if per_point else 0
        r0, r1, r2, r3, r4, r5, r6, r7 = idx[0], idx[1], idx[2], idx[3], idx[4], idx[5], idx[6], idx[7]
        w0, w1, w2, w3, w4, w5, w6, w7 = wgt[0], wgt[1], wgt[2], wgt[3], wgt[4], wgt[5], wgt[6], wgt[7]
        s = 0.0
        for k in range(n_basis):
            v = (w0 * tables[r0, k] + w1 * tables[r1, k] + w2 * tables[r2, k] + w3 * tables[r3, k]
                 + w4 * tables[r4, k] + w5 * tables[r5, k] + w6 * tables[r6, k] + w7 * tables[r7, k])
            s += coeffs[c_row, k] * v
        out[n] = s * s * s if cube else s


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def gather_rows(tables, coeffs_row, ix, iy, iz, ox, oy, oz, trilinear, idx, wgt):
    """``sum_k c_k t_k(wi, wo)`` for one direction pair: a kernel for other numba code (the renderer).

    No validation and no cube: the caller applies its space. ``coeffs_row`` may
    hold any real numbers (e.g. a change of basis of non-negative coefficients).
    ``idx`` (int64) and ``wgt`` (float64), eight entries each, are the
    caller's scratch for the trilinear corners (allocated once, not per call).
    """
    n_basis = tables.shape[1]
    s = 0.0
    if not trilinear:
        row = _index_xyz(ix, iy, iz, ox, oy, oz)  # strict helper: fast-math stays out of the index
        for k in range(n_basis):
            s += coeffs_row[k] * tables[row, k]
        return s
    _corners_xyz(ix, iy, iz, ox, oy, oz, idx, wgt)
    for m in range(8):
        acc = 0.0
        r = idx[m]
        for k in range(n_basis):
            acc += coeffs_row[k] * tables[r, k]
        s += wgt[m] * acc
    return s


@numba.njit(cache=True, nogil=True, fastmath=_FAST)
def _disk_filter_kernel(tables, cube, cap, out, start, stop):
    """Average each bin's BRDF over incident directions in a cone around its wi (PAPER.md §4).

    ``cap`` (M, 3): fixed stratified unit directions in a cone around +z.
    Samples below the horizon are skipped; bins whose centre pair is below the
    horizon keep their value.
    """
    n_basis = tables.shape[1]
    n_cap = cap.shape[0]
    idx = np.empty(8, dtype=np.int64)
    wgt = np.empty(8, dtype=np.float64)
    acc = np.empty(n_basis, dtype=np.float64)
    for b in range(start, stop):
        ix, iy, iz, ox, oy, oz = merl_bin_pair_one(b)
        if iz <= 0.0 or oz <= 0.0:
            for k in range(n_basis):
                out[b, k] = tables[b, k]
            continue
        # orthonormal frame (t, s, wi) around the incident direction (Frisvad 2012, wi.z > 0)
        a = 1.0 / (1.0 + iz)
        bb = -ix * iy * a
        tx, ty, tz = 1.0 - ix * ix * a, bb, -ix
        sx, sy, sz = bb, 1.0 - iy * iy * a, -iy
        acc[:] = 0.0
        count = 0
        for m in range(n_cap):
            px, py, pz = cap[m, 0], cap[m, 1], cap[m, 2]
            jx = px * tx + py * sx + pz * ix
            jy = px * ty + py * sy + pz * iy
            jz = px * tz + py * sz + pz * iz
            if jz <= 0.0:
                continue
            _corners_xyz(jx, jy, jz, ox, oy, oz, idx, wgt)
            r0, r1, r2, r3, r4, r5, r6, r7 = idx[0], idx[1], idx[2], idx[3], idx[4], idx[5], idx[6], idx[7]
            w0, w1, w2, w3, w4, w5, w6, w7 = wgt[0], wgt[1], wgt[2], wgt[3], wgt[4], wgt[5], wgt[6], wgt[7]
            for k in range(n_basis):
                v = (w0 * tables[r0, k] + w1 * tables[r1, k] + w2 * tables[r2, k] + w3 * tables[r3, k]
                     + w4 * tables[r4, k] + w5 * tables[r5, k] + w6 * tables[r6, k] + w7 * tables[r7, k])
                acc[k] += v * v * v if cube else v
            count += 1
        if count == 0:
            for k in range(n_basis):
                out[b, k] = tables[b, k]
            continue
        for k in range(n_basis):
            mean = acc[k] / count
            out[b, k] = np.cbrt(mean) if cube else mean


# ------------------------------------------------------------- validation ---

def _check_space(space) -> str:
    if space not in SPACES:
        raise InputError(f"space must be one of {SPACES}, got {space!r}")
    return space


def _check_interpolation(interpolation) -> str:
    if interpolation not in INTERPOLATIONS:
        raise InputError(f"interpolation must be one of {INTERPOLATIONS}, got {interpolation!r}")
    return interpolation


def _as_tables(tables, what="tables") -> np.ndarray:
    """(1458000, K) C-contiguous float32 (a view when already so)."""
    t = np.asarray(tables)
    if t.ndim == 1:
        t = t[:, None]
    if t.ndim != 2 or t.shape[0] != N_SAMPLES:
        raise InputError(f"{what} must have shape ({N_SAMPLES}, n_basis) or ({N_SAMPLES},), got {t.shape}")
    if t.shape[1] < 1:
        raise InputError(f"{what} must hold at least one BRDF, got shape {t.shape}")
    if not np.issubdtype(t.dtype, np.floating):
        raise InputError(f"{what} must be floating point, got {t.dtype}")
    return np.ascontiguousarray(t, dtype=np.float32)


def as_directions(wi, wo):
    """Validated (N, 3) float64 C-contiguous direction arrays."""
    try:
        wi = np.asarray(wi, dtype=np.float64)
        wo = np.asarray(wo, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"directions must be real arrays: {exc}") from None
    if wi.ndim == 1:
        wi = wi[None]
    if wo.ndim == 1:
        wo = wo[None]
    if wi.ndim != 2 or wi.shape[1] != 3 or wo.ndim != 2 or wo.shape[1] != 3:
        raise InputError(f"wi and wo must have shape (N, 3), got {wi.shape} and {wo.shape}")
    if wi.shape[0] != wo.shape[0]:
        if wi.shape[0] == 1:
            wi = np.broadcast_to(wi, wo.shape)
        elif wo.shape[0] == 1:
            wo = np.broadcast_to(wo, wi.shape)
        else:
            raise InputError(f"wi and wo must have the same number of rows, got {wi.shape[0]} and {wo.shape[0]}")
    if not (np.isfinite(wi).all() and np.isfinite(wo).all()):
        raise InputError("directions contain NaN or Inf")
    return np.ascontiguousarray(wi), np.ascontiguousarray(wo)


# ------------------------------------------------------------------- basis ---

@dataclass(eq=False)
class BRDFBasis:
    """A basis of monochrome tabulated BRDFs.

    Attributes
    ----------
    tables : (1458000, n_basis) float32, in ``space`` (see module docstring), values in 1/sr
    names : tuple of str, one per basis BRDF
    space : "linear" or "cube-root"
    metadata : dict
        Free-form provenance (generator version, per-BRDF parameters, ...).

    Notes
    -----
    Construction checks shapes, dtype and space (cheap); :meth:`validate`
    also checks the values (finite, non-negative). ``tables`` is converted to
    C-contiguous float32 without a copy when it already is.
    """

    tables: np.ndarray
    names: tuple[str, ...]
    space: str = "linear"
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        self.tables = _as_tables(self.tables)
        self.names = tuple(str(n) for n in self.names)
        if len(self.names) != self.tables.shape[1]:
            raise InputError(f"{len(self.names)} names for {self.tables.shape[1]} basis BRDFs")
        if len(set(self.names)) != len(self.names):
            raise InputError("basis BRDF names must be unique")
        _check_space(self.space)
        if self.metadata is None:
            self.metadata = {}

    @property
    def n_basis(self) -> int:
        return int(self.tables.shape[1])

    # -------------------------------------------------------- conversions ---

    @classmethod
    def from_linear(cls, tables, names, space: str = "linear", *, metadata: dict | None = None) -> BRDFBasis:
        """Basis from linear-space tables, stored in ``space``.

        Parameters
        ----------
        tables : (1458000, K) or (1458000,) array_like
            BRDF values ``b_k`` in 1/sr, finite and non-negative.
        names : sequence of str, length K
        space : "linear" or "cube-root"
            Storage space; ``"cube-root"`` stores ``b_k^(1/3)`` (PAPER.md §4).
        metadata : dict, optional

        Returns
        -------
        BRDFBasis
        """
        _check_space(space)
        t = _as_tables(tables)
        _check_values(t, "tables")
        if space == "cube-root":
            t = np.cbrt(t)
        return cls(t, tuple(names), space, dict(metadata or {}))

    def to_space(self, space: str) -> BRDFBasis:
        """The same basis stored in ``space`` (returns ``self`` when already there).

        ``linear -> cube-root`` stores ``b^(1/3)``, ``cube-root -> linear``
        stores ``t^3``; one new (1458000, K) float32 array.
        """
        _check_space(space)
        if space == self.space:
            return self
        if space == "cube-root":
            t = np.cbrt(self.tables)
        else:
            t = self.tables * self.tables
            t *= self.tables
        return BRDFBasis(t, self.names, space, dict(self.metadata))

    def linear_tables(self) -> np.ndarray:
        """(1458000, K) float32 ``b_k`` (the stored array itself in the linear space)."""
        return self.to_space("linear").tables

    def subset(self, indices) -> BRDFBasis:
        """Basis of the BRDFs at ``indices`` (ints, or names), same space (a copy)."""
        indices = list(indices) if not isinstance(indices, (int, np.integer, str)) else [indices]
        cols = []
        for i in indices:
            if isinstance(i, str):
                if i not in self.names:
                    raise InputError(f"no basis BRDF named {i!r}")
                cols.append(self.names.index(i))
            else:
                i = int(i)
                if not -self.n_basis <= i < self.n_basis:
                    raise InputError(f"basis index {i} out of range for {self.n_basis} BRDFs")
                cols.append(i % self.n_basis)
        if not cols:
            raise InputError("subset needs at least one index")
        return BRDFBasis(np.ascontiguousarray(self.tables[:, cols]), tuple(self.names[c] for c in cols),
                         self.space, dict(self.metadata))

    def validate(self) -> None:
        """Raise :class:`~faceskin.errors.InputError` if a table value is NaN, Inf or negative."""
        _check_values(self.tables, "basis tables")

    # ----------------------------------------------------------- lookups ---

    def gather(self, wi, wo, *, interpolation: str = "nearest", workers=None) -> np.ndarray:
        """Stored table values of every basis BRDF at direction pairs.

        Parameters
        ----------
        wi, wo : (N, 3) array_like
            Unit local-frame directions (normal +z), away from the surface.
        interpolation : "nearest" or "trilinear", keyword-only
            See the module docstring.
        workers : int or None, keyword-only
            Threads for large batches (None: all cores).

        Returns
        -------
        (N, K) float32 ndarray
            Values in the basis's ``space`` (``b_k`` or ``b_k^(1/3)``).
        """
        _check_interpolation(interpolation)
        wi, wo = as_directions(wi, wo)
        out = np.empty((wi.shape[0], self.n_basis), dtype=np.float32)
        kernel = _gather_nearest_kernel if interpolation == "nearest" else _gather_trilinear_kernel
        _parallel_for(kernel, wi.shape[0], (self.tables, wi, wo, out), workers)
        return out

    def evaluate(self, coeffs, wi, wo, *, interpolation: str = "nearest", workers=None) -> np.ndarray:
        """Surface BRDF ``fs`` of non-negative coefficients at direction pairs.

        Parameters
        ----------
        coeffs : (K,) or (N, K) array_like
            Non-negative coefficients, shared or one row per pair (float32
            or float64 arrays are used as they are, without a copy).
        wi, wo : (N, 3) array_like
            Unit local-frame directions (normal +z), away from the surface.
        interpolation : "nearest" or "trilinear", keyword-only
        workers : int or None, keyword-only

        Returns
        -------
        fs : (N,) float64 ndarray, 1/sr
            ``sum_k c_k b_k`` (linear) or ``(sum_k c_k t_k)^3`` with
            ``t_k = b_k^(1/3)`` (cube-root), ARCHITECTURE.md "The model".

        Raises
        ------
        InputError
            Bad shapes, NaN / Inf or negative coefficients.
        """
        _check_interpolation(interpolation)
        wi, wo = as_directions(wi, wo)
        c = _as_coeffs(coeffs, self.n_basis, wi.shape[0])
        per_point = c.shape[0] > 1
        out = np.empty(wi.shape[0], dtype=np.float64)
        kernel = _evaluate_nearest_kernel if interpolation == "nearest" else _evaluate_trilinear_kernel
        _parallel_for(kernel, wi.shape[0],
                      (self.tables, c, bool(per_point), self.space == "cube-root", wi, wo, out), workers)
        return out


def _as_coeffs(coeffs, n_basis: int, n_points: int) -> np.ndarray:
    """(1, K) or (N, K) C-contiguous float32 / float64 coefficients (float32 kept: (N, 59) maps are big)."""
    try:
        c = np.asarray(coeffs)
        if c.dtype not in (np.float32, np.float64):
            c = c.astype(np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"coeffs must be a real array: {exc}") from None
    if c.ndim == 1:
        c = c[None]
    if c.ndim != 2 or c.shape[1] != n_basis or c.shape[0] not in (1, n_points):
        raise InputError(f"coeffs must have shape ({n_basis},) or ({n_points}, {n_basis}), got {np.shape(coeffs)}")
    if not np.isfinite(c).all():
        raise InputError("coeffs contain NaN or Inf")
    if (c < 0).any():
        raise InputError("coeffs must be non-negative (the model is a non-negative combination, PAPER.md §4)")
    return np.ascontiguousarray(c)


def _check_values(t: np.ndarray, what: str) -> None:
    # column blocks keep the temporaries small on a (1458000, 59) table
    for k0 in range(0, t.shape[1], 8):
        block = t[:, k0:k0 + 8]
        if not np.isfinite(block).all():
            raise InputError(f"{what} contain NaN or Inf (basis BRDFs {k0}..{k0 + block.shape[1] - 1})")
        if (block < 0).any():
            raise InputError(f"{what} contain negative values (basis BRDFs {k0}..{k0 + block.shape[1] - 1})")


def _as_basis(basis_or_table) -> BRDFBasis:
    if isinstance(basis_or_table, BRDFBasis):
        return basis_or_table
    t = _as_tables(basis_or_table)
    return BRDFBasis(t, tuple(f"b{k}" for k in range(t.shape[1])), "linear")


# ------------------------------------------------------------ disk filter ---

def _cap_pattern(cos_alpha: float, n_samples: int) -> np.ndarray:
    """(M, 3) deterministic stratified directions, uniform in solid angle on the cap around +z.

    A spherical Fibonacci lattice restricted to the cap: equal-area strata in
    ``cos(theta)`` (midpoints) and golden-angle azimuths.
    """
    j = np.arange(n_samples, dtype=np.float64)
    z = 1.0 - (j + 0.5) / n_samples * (1.0 - cos_alpha)
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = j * (math.pi * (3.0 - math.sqrt(5.0)))
    return np.ascontiguousarray(np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1))


def disk_filter(basis_or_table, solid_angle_sr: float, *, n_samples: int = 64, workers=None):
    """Convolve tabulated BRDFs with a disk kernel around the incident direction.

    Each table bin becomes the mean of the BRDF over incident directions
    uniformly distributed (in solid angle) in a cone of ``solid_angle_sr``
    around the bin centre's ``wi``, ``wo`` fixed: the light source's angular
    size (Weyrich et al. 2006 §7, PAPER.md §4).

    Parameters
    ----------
    basis_or_table : BRDFBasis, or (1458000,) / (1458000, K) array_like (linear 1/sr)
    solid_angle_sr : float
        Solid angle of the light source seen from the surface, sr, in
        ``[0, 2 pi]``; the cone's half-angle is ``arccos(1 - Omega / (2 pi))``.
        0 returns the input unchanged (the same object).
    n_samples : int, keyword-only
        Fixed stratified directions per bin (a spherical Fibonacci lattice on
        the cap: deterministic).
    workers : int or None, keyword-only

    Returns
    -------
    BRDFBasis or ndarray
        Same kind, shape and space as the input (a new array).

    Notes
    -----
    The BRDF at each sample is a trilinear table lookup (module docstring);
    in the cube-root space the looked-up values are cubed, averaged and
    cube-rooted again, i.e. the *BRDF* is averaged. Samples below the horizon
    are skipped (the source's part below the horizon does not light the
    surface); bins whose centre pair lies below the horizon (no data in
    MERL) keep their value. A constant table is unchanged; the filter
    conserves the integral over ``wi`` up to the horizon and the table's
    resolution.
    """
    try:
        omega = float(solid_angle_sr)
    except (TypeError, ValueError):
        raise InputError(f"solid_angle_sr must be a number, got {solid_angle_sr!r}") from None
    if not (0.0 <= omega <= 2.0 * math.pi):
        raise InputError(f"solid_angle_sr must be in [0, 2 pi] sr, got {omega}")
    if int(n_samples) < 1:
        raise InputError(f"n_samples must be >= 1, got {n_samples}")
    is_basis = isinstance(basis_or_table, BRDFBasis)
    if omega == 0.0:
        return basis_or_table
    basis = _as_basis(basis_or_table)
    cap = _cap_pattern(1.0 - omega / (2.0 * math.pi), int(n_samples))
    out = np.empty_like(basis.tables)
    _parallel_for(_disk_filter_kernel, N_SAMPLES, (basis.tables, basis.space == "cube-root", cap, out), workers)
    if is_basis:
        meta = dict(basis.metadata)
        meta["disk_filter_sr"] = [*meta.get("disk_filter_sr", []), omega]  # filters applied, in order
        return BRDFBasis(out, basis.names, basis.space, meta)
    return out[:, 0] if np.ndim(basis_or_table) == 1 else out


# -------------------------------------------------------- albedo / energy ---

def hemisphere_quadrature(n_theta: int = 64, n_phi: int | None = None):
    """Quadrature over the upper hemisphere for cosine-weighted integrals.

    Gauss-Legendre in ``mu = cos(theta)`` on ``[0, 1]`` times the midpoint
    rule in ``phi`` on ``[0, 2 pi)``.

    Returns
    -------
    directions : (n_theta * n_phi, 3) float64, unit, z > 0
    weights : (n_theta * n_phi,) float64, sr (sum 2 pi)
    """
    if n_phi is None:
        n_phi = 2 * int(n_theta)
    n_theta, n_phi = int(n_theta), int(n_phi)
    if n_theta < 1 or n_phi < 1:
        raise InputError(f"quadrature sizes must be >= 1, got {n_theta}, {n_phi}")
    x, w = np.polynomial.legendre.leggauss(n_theta)
    mu = 0.5 * (x + 1.0)
    w_mu = 0.5 * w
    phi = (np.arange(n_phi) + 0.5) * (2.0 * math.pi / n_phi)
    s = np.sqrt(1.0 - mu * mu)
    d = np.stack([s[:, None] * np.cos(phi)[None], s[:, None] * np.sin(phi)[None],
                  np.broadcast_to(mu[:, None], (n_theta, n_phi))], axis=-1).reshape(-1, 3)
    weights = np.broadcast_to((w_mu * (2.0 * math.pi / n_phi))[:, None], (n_theta, n_phi)).reshape(-1)
    return np.ascontiguousarray(d), np.ascontiguousarray(weights)


def halfvector_quadrature(theta_i: float, n_theta: int, n_phi: int):
    """Nodes ``wo`` and cosine-weighted weights for ``∫ g(wo) cos(theta_o) dω_o`` at fixed ``wi``.

    Change of variables to the half vector ``h``: ``wo = 2 (wi.h) h - wi``,
    ``dω_o = 4 (wi.h) dω_h`` (Walter et al. 2007, Eq. 14). For each azimuth
    ``phi_h`` (midpoint rule) ``theta_h`` runs from 0 to the horizon of
    ``wo``: with ``wi = (sin theta_i, 0, cos theta_i)``,
    ``a = sin theta_i cos phi_h``, ``b = cos theta_i``, ``wo_z = a sin 2 theta_h
    + b cos 2 theta_h`` vanishes at ``theta_max = (pi - atan2(b, a)) / 2``.
    ``theta_h = theta_max s^2`` with Gauss-Legendre nodes in ``s`` puts nodes
    densely near ``h = n`` (narrow specular lobes, at every ``theta_i``) and
    leaves no kink at the horizon in the integrand.
    """
    x, w = np.polynomial.legendre.leggauss(n_theta)
    s_nodes = 0.5 * (x + 1.0)
    w_s = 0.5 * w
    phi = (np.arange(n_phi) + 0.5) * (2.0 * math.pi / n_phi)
    a = math.sin(theta_i) * np.cos(phi)
    b = math.cos(theta_i)
    theta_max = 0.5 * (math.pi - np.arctan2(b, a))  # (n_phi,)
    theta_h = theta_max[None, :] * (s_nodes * s_nodes)[:, None]  # (n_theta, n_phi)
    d_theta = theta_max[None, :] * (2.0 * s_nodes * w_s)[:, None]  # d theta_h = 2 theta_max s ds
    st, ct = np.sin(theta_h), np.cos(theta_h)
    h = np.stack([st * np.cos(phi)[None, :], st * np.sin(phi)[None, :], ct], axis=-1).reshape(-1, 3)
    wi = np.array([math.sin(theta_i), 0.0, math.cos(theta_i)])
    wi_h = h @ wi
    wo = 2.0 * wi_h[:, None] * h - wi
    weights = (d_theta * st).reshape(-1) * (2.0 * math.pi / n_phi) * 4.0 * wi_h * wo[:, 2]
    keep = (wo[:, 2] > 0.0) & (wi_h > 0.0) & (weights > 0.0)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    return np.ascontiguousarray(wo[keep]), np.ascontiguousarray(weights[keep])


def directional_albedo(basis_or_table, theta_i, *, n: int = 64, quadrature: str = "halfvector",
                       interpolation: str = "trilinear", workers=None) -> np.ndarray:
    """Directional albedo ``a(theta_i) = ∫ fr(wi, wo) cos(theta_o) dω_o`` over the upper hemisphere.

    Energy conservation requires ``a <= 1`` at every incoming angle.

    Parameters
    ----------
    basis_or_table : BRDFBasis, or (1458000,) / (1458000, K) array_like (linear, 1/sr)
    theta_i : float or (M,) array_like
        Incoming polar angles, radians, in ``[0, pi/2)`` (``phi_i = 0``).
    n : int, keyword-only
        Polar nodes (Gauss-Legendre); ``2 n`` azimuths.
    quadrature : "halfvector" or "direction", keyword-only
        ``"halfvector"`` (default): nodes in the half vector, dense near
        ``h = n`` and bounded by the horizon of ``wo`` (resolves narrow specular
        lobes at every ``theta_i``; :func:`halfvector_quadrature`);
        ``"direction"``: nodes in ``wo`` (Gauss-Legendre in ``cos(theta_o)``,
        :func:`hemisphere_quadrature`), for smooth BRDFs.
    interpolation : "nearest" or "trilinear", keyword-only

    Returns
    -------
    ndarray, float64
        ``(M,)`` for one table, ``(M, K)`` for K; a scalar ``theta_i`` drops
        the first axis. Dimensionless.
    """
    _check_interpolation(interpolation)
    if quadrature not in ("halfvector", "direction"):
        raise InputError(f"quadrature must be 'halfvector' or 'direction', got {quadrature!r}")
    basis = _as_basis(basis_or_table)
    th = np.asarray(theta_i, dtype=np.float64)
    scalar = th.ndim == 0
    th = np.atleast_1d(th).ravel()
    if not np.isfinite(th).all() or (th < 0).any() or (th >= 0.5 * math.pi).any():
        raise InputError("theta_i must be finite and in [0, pi/2) radians")
    if quadrature == "direction":
        wo_dir, w_dir = hemisphere_quadrature(n)
        w_dir = w_dir * wo_dir[:, 2]
    out = np.empty((th.size, basis.n_basis))
    for m, t in enumerate(th):
        if quadrature == "direction":
            wo, weights = wo_dir, w_dir
        else:
            wo, weights = halfvector_quadrature(float(t), int(n), 2 * int(n))
        wi = np.broadcast_to(np.array([[math.sin(t), 0.0, math.cos(t)]]), wo.shape)
        vals = basis.gather(wi, wo, interpolation=interpolation, workers=workers).astype(np.float64)
        if basis.space == "cube-root":
            vals = vals ** 3
        out[m] = weights @ vals
    if np.ndim(basis_or_table) == 1 and not isinstance(basis_or_table, BRDFBasis):
        out = out[:, 0]
    return out[0] if scalar else out
