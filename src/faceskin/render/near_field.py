"""The near field of the surfel integral of the dipole: the surface within ``rho2`` of a query point.

The hierarchical integrator (:mod:`faceskin.render.subsurface`, Jensen & Buhler 2002) sums
``M(x) = (1/pi) ∫ Rd(|y - x|) E_t(y) dA(y)`` over surfels of spacing ``h``. The profile is
sharply peaked (for the demo's skin a third to a half of its integral lies within 0.57 mm of ``x``,
one surfel spacing of a 1024^2 atlas), so near ``x`` the surfels are poor quadrature points. The
integral is split with a smooth radial partition of unity ``w(r)`` (1 for ``r <= rho1``,
``1 - S((r - rho1)/(rho2 - rho1))`` with the smoothstep ``S(t) = 3 t^2 - 2 t^3``, 0 beyond ``rho2``):

* the far part ``Rd (1 - w)`` is smooth and summed over the surfels (and, beyond ``rho2``, the
  hierarchy's nodes);
* the near part is ``I_near c Ē``: ``I_near = ∫ Rd w dA = ∫_{rho1}^{rho2} G(r) (-w'(r)) dr``
  exactly (integration by parts, ``G`` the closed-form disk integral,
  :func:`faceskin.model.dipole_kernels.disk_integral`, 8-point Gauss-Legendre), ``c = sum_i w_i A_i
  / ∫ w dA`` the local surface coverage (1 inside the surface, ~1/2 at a straight mesh border, so
  borders are not brightened), and ``Ē = sum_i Rd(r_i) w_i A_i E_i / sum_i Rd(r_i) w_i A_i`` the
  near points' profile-weighted irradiance. Exact for a uniform irradiance at any query position.

Where the irradiance varies, ``Ē`` is only as good as its points: weights as peaked as ``Rd`` make
it the nearest few points' value, so the near part sees the irradiance's bumps (the normal map's
shading, a shadow's edge) blurred by the point spacing instead of by the profile. Measured on the
demo's head at 512^2 (``benchmarks/convergence.py``): 1.1 % RMS and 5.4 % in the worst 16x16 block
against surfels twice as fine, an error that follows ``rho2`` (half ``rho2``, a third less) and not
the irradiance's sampling or the hierarchy's tolerance. So the near part can be summed over a finer
set of points than the hierarchy's: :class:`SubTexelGrid` holds the ``f x f`` sub-texel samples whose
area mean is each surfel's irradiance (the renderer computes them anyway), and a surfel within
``rho2`` of the query point whose texel lies in the query's atlas window is replaced there, far and
near parts both, by its sub-texels; a surfel across a uv seam (outside the window) stays itself.
Every surfel is counted once, by itself or by its sub-texels.

The core. Within ``CORE_RADIUS_FACTOR`` point spacings of the query point (a second partition of unity
``w_core``, the same smoothstep between ``0.3 c2`` and ``c2``) the irradiance is taken as the query
point's own, ``E(x)``, which the renderer traces at the camera sample (its own shadow rays): the near part
becomes ``c [(I_near - I_core) Ē_ring + I_core E(x)]``, ``I_core = ∫ Rd w_core dA`` in closed form and
``Ē_ring`` the points' mean under ``Rd (w - w_core)``. The part of the profile the points resolve worst
(its peak) then follows a hard shadow's edge at the pixel's resolution instead of in steps of the point
spacing (the red and blue dots along the chin's shadow on the neck); what it gives up is the blur of
``E`` within ``c2`` (0.3 mm at the demo's sub-texels).

The coverage ``c`` is the local sheet's: a point within ``rho2`` whose normal is more than 60 degrees from
the query point's (:data:`SHEET_COS`: the other lip across the mouth's slit, the far wall of a fold) is
summed as a far point, ``Rd(r) A E`` at its 3D distance, which is what the integral over that sheet is;
counted in ``c`` it brightened the near part as if the query's own plane were there twice (a bright line
along the lips' slit, 4.7 % in its 16x16 block at 512^2; two facing planes 0.6 mm apart: +4.5 to +16.8 %,
``tests/render/test_near_field.py``). For the same reason the renderer gives each surfel its texel's area
inside its chart (the sum of its sub-texels'), not a whole texel's: a chart's border texels cover part of
a texel, and counted whole they overlap the neighbouring chart's along a seam (``c`` up to 1.35 along
the ICT head's forehead seam; the bright forehead line of 5.4 %).

References
----------
.. [1] H. W. Jensen, J. Buhler, "A Rapid Hierarchical Rendering Technique for Translucent Materials",
   SIGGRAPH 2002.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage

from faceskin.errors import InputError
from faceskin.model.checks import as_real, nonnegative, nonnegative_scalar
from faceskin.model.dipole import rd_profile_r2
from faceskin.model.dipole_kernels import I_ALPHA, I_SIGMA_TR, I_ZR, I_ZV, disk_integral

__all__ = ["CORE_RADIUS_FACTOR", "NEAR_INNER_FRACTION", "NEAR_RADIUS_FACTOR", "NEAR_STATE_SIZE", "SHEET_COS", "SUB_TEXEL_MARGIN", "SubTexelGrid", "WINDOW_MAX_TEXELS", "add_near_point", "cell_distance2",
           "finish_point", "near_accumulate", "near_parameters", "near_state", "near_weight", "other_sheet_add", "smoothstep_band", "sub_texel_near"]

NEAR_RADIUS_FACTOR = 4.0
"""Default near-field radius ``rho2`` in units of ``h = sqrt(median surfel area)``."""

NEAR_INNER_FRACTION = 0.3
"""``rho1 / rho2``: the partition of unity is 1 inside ``rho1``."""

_N_GAUSS = 8
_E, _D, _S0 = 0, 3, 6  # state: sum Rd w A E (3), sum Rd w A (3), sum w A
CORE_RADIUS_FACTOR = 1.5
"""The near field's core reaches this many point spacings (the sub-texels', or the surfels') from the query point."""
SHEET_COS = 0.5
"""A point within ``rho2`` whose normal is more than 60 degrees from the query point's lies on another sheet of
surface (the other lip across the mouth's slit, the far wall of a fold, a chart overlapping another): it is summed
as a far point, ``Rd(r) A E``, and not counted in the local sheet's coverage ``c`` (which would otherwise brighten
the near part as if the query's own plane were there twice)."""
SUB_TEXEL_MARGIN = 2.0
"""A surfel is replaced by its sub-texels within ``rho2 + SUB_TEXEL_MARGIN h`` of the query point (``h`` the surfel
spacing), so that every sub-texel within ``rho2`` is among them (a sub-texel lies within a texel of its surfel)."""
WINDOW_MAX_TEXELS = 16
"""The largest atlas window half-width of :meth:`SubTexelGrid.windows`, texels."""
NEAR_STATE_SIZE = 7
"""Length of the per-query-point state :func:`near_accumulate` fills (start it with :func:`near_state`)."""


def near_parameters(near_radius, spacing: float, core_radius: float = 0.0):
    """``(prm, radii, weights, core_radii, core_weights, area_w)`` of the near field.

    ``prm = [rho1, rho2, c1, c2]`` (mm): the partition of unity's band and the core's (``c2 = core_radius``,
    ``c1 = NEAR_INNER_FRACTION c2``; 0: no core); the Gauss-Legendre nodes / weights of
    ``∫ G(r) (-w'(r)) dr`` over each band; ``∫ w dA``. ``near_radius`` (mm, >= 0; 0 disables the near field)
    or None: ``NEAR_RADIUS_FACTOR spacing``.
    """
    if near_radius is None:
        rho2 = NEAR_RADIUS_FACTOR * spacing
    else:
        rho2 = nonnegative_scalar(near_radius, "near_radius", "mm")
    c2 = min(float(core_radius), NEAR_INNER_FRACTION * rho2)  # the core lies where w = 1
    rho1, radii, weights = smoothstep_band(rho2)
    c1, core_radii, core_weights = smoothstep_band(c2)
    area_w = float(np.sum(weights * np.pi * radii * radii))  # ∫ w dA = ∫ pi r^2 (-w') dr, exact
    prm = np.array([rho1, rho2, c1, c2])
    return prm, radii, weights, core_radii, core_weights, area_w


def smoothstep_band(outer: float) -> tuple[float, np.ndarray, np.ndarray]:
    """``(inner, radii, weights)``: the band ``[NEAR_INNER_FRACTION outer, outer]`` of a partition of unity and the
    Gauss-Legendre nodes / weights of ``∫ F(r) (-w'(r)) dr`` over it (``-w' dr = S'(t) dt = 6 t (1 - t) dt``),
    which turns ``∫ f w dA`` into a 1D integral of ``F(r) = ∫_0^r f 2 pi r dr``."""
    x, wq = np.polynomial.legendre.leggauss(_N_GAUSS)
    t = 0.5 * (x + 1.0)
    inner = NEAR_INNER_FRACTION * float(outer)
    return (inner, np.ascontiguousarray(inner + (float(outer) - inner) * t),
            np.ascontiguousarray(0.5 * wq * 6.0 * t * (1.0 - t)))


@numba.njit(cache=True, nogil=True)
def near_weight(r: float, rho1: float, rho2: float) -> float:
    """Partition of unity ``w(r)``: 1 inside rho1, smoothstep down to 0 at rho2."""
    if r <= rho1:
        return 1.0
    if r >= rho2:
        return 0.0
    t = (r - rho1) / (rho2 - rho1)
    return 1.0 - t * t * (3.0 - 2.0 * t)


@numba.njit(cache=True, nogil=True)
def near_state() -> np.ndarray:
    """A fresh per-query state for :func:`near_accumulate`."""
    return np.zeros(NEAR_STATE_SIZE)


@numba.njit(cache=True, nogil=True)
def near_accumulate(state, far, r2, a_i, irr_i, k_m, prm):
    """Add one point at squared distance ``r2`` from the query point: ``Rd (1 - w) A E`` to ``far``, its ring part
    ``Rd (w - w_core) A E`` to ``state`` (``prm`` from :func:`near_parameters`)."""
    r = math.sqrt(r2)
    w = near_weight(r, prm[0], prm[1])
    ring = w - near_weight(r, prm[2], prm[3]) if prm[3] > 0.0 else w
    state[_S0] += w * a_i
    for c in range(3):
        kc = k_m[c]
        p = rd_profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]) * a_i
        far[c] += p * (1.0 - w) * irr_i[c]
        state[_E + c] += p * ring * irr_i[c]
        state[_D + c] += p * ring


@numba.njit(cache=True, nogil=True)
def other_sheet_add(far, r2, a_i, irr_i, k_m):
    """A point within ``rho2`` on another sheet of surface (:data:`SHEET_COS`): ``Rd A E`` to ``far``, as a far point."""
    for c in range(3):
        kc = k_m[c]
        far[c] += rd_profile_r2(r2, kc[I_ALPHA], kc[I_SIGMA_TR], kc[I_ZR], kc[I_ZV]) * a_i * irr_i[c]


@numba.njit(cache=True, nogil=True)
def add_near_point(state, far, r2, a_i, irr_i, k_m, prm, sheets, n_i, qn):
    """A point within ``rho2``: :func:`other_sheet_add` when ``sheets`` and its normal ``n_i`` is more than
    ``acos(SHEET_COS)`` from the query point's ``qn``, else :func:`near_accumulate`."""
    if sheets and n_i[0] * qn[0] + n_i[1] * qn[1] + n_i[2] * qn[2] < SHEET_COS:
        other_sheet_add(far, r2, a_i, irr_i, k_m)
    else:
        near_accumulate(state, far, r2, a_i, irr_i, k_m, prm)


@numba.njit(cache=True, nogil=True)
def _near_integral(k, radii, weights) -> float:
    """``∫ Rd w dA = ∫ G(r) (-w'(r)) dr`` over the band (Gauss-Legendre nodes precomputed)."""
    total = 0.0
    for q in range(radii.shape[0]):
        total += weights[q] * disk_integral(radii[q], k[I_ALPHA], k[I_SIGMA_TR], k[I_ZR], k[I_ZV])
    return total


@numba.njit(cache=True, nogil=True)
def finish_point(far, state, k_m, prm, radii, weights, core_radii, core_weights, area_w, e_query, out_m):
    """``out_m = (far + c [(I_near - I_core) Ē_ring + I_core E(x)]) / pi`` (module docstring); without a core
    (``prm[3] == 0``) ``I_core = 0`` and ``e_query`` is not read."""
    coverage = state[_S0] / area_w if (prm[1] > 0.0 and area_w > 0.0) else 0.0
    for c in range(far.shape[0]):
        total = far[c]
        i_near = _near_integral(k_m[c], radii, weights)
        i_core = _near_integral(k_m[c], core_radii, core_weights) if prm[3] > 0.0 else 0.0
        d = state[_D + c]
        if d > 0.0:
            total += (i_near - i_core) * coverage * state[_E + c] / d
        if prm[3] > 0.0:
            total += i_core * coverage * e_query[c]
        out_m[c] = total / math.pi


@numba.njit(cache=True, nogil=True)
def cell_distance2(grid_pos, r: int, c: int, x0: float, x1: float, x2: float) -> float:
    """Squared distance from ``x`` to the sample of grid cell ``(r, c)`` (mm^2)."""
    e0 = grid_pos[r, c, 0] - x0
    e1 = grid_pos[r, c, 1] - x1
    e2 = grid_pos[r, c, 2] - x2
    return e0 * e0 + e1 * e1 + e2 * e2


@numba.njit(cache=True, nogil=True)
def sub_texel_near(state, far, x0, x1, x2, lo_r, lo_c, hi_r, hi_c, f, parent_pos, fine_pos, fine_area, fine_irr,
                   k_m, prm, reach, sheets, qn, fine_normal):
    """The sub-texels of the surfels within ``reach`` of ``x`` whose texels lie in ``[lo, hi]`` (inclusive).

    ``sheets``: a sub-texel whose normal is more than ``acos(SHEET_COS)`` from ``qn`` (the query point's) is on
    another sheet and is summed as a far point.
    """
    reach_sq = reach * reach
    for tr in range(lo_r, hi_r + 1):
        for tc in range(lo_c, hi_c + 1):
            p0 = parent_pos[tr, tc, 0] - x0
            p1 = parent_pos[tr, tc, 1] - x1
            p2 = parent_pos[tr, tc, 2] - x2
            if p0 * p0 + p1 * p1 + p2 * p2 >= reach_sq:  # the surfel (or no surfel: +inf) is the tree's
                continue
            for r in range(f * tr, f * tr + f):
                for c in range(f * tc, f * tc + f):
                    a = fine_area[r, c]
                    if a <= 0.0:
                        continue
                    r2 = cell_distance2(fine_pos, r, c, x0, x1, x2)
                    add_near_point(state, far, r2, a, fine_irr[r, c], k_m, prm, sheets, fine_normal[r, c], qn)


@dataclass(frozen=True, eq=False)
class SubTexelGrid:
    """The sub-texel samples of the surfels, for the near field (module docstring).

    Attributes
    ----------
    factor : int -- ``f``: sub-texels per texel side.
    texels : (N, 2) int64 -- each surfel's texel (row, col), in the caller's surfel order.
    parent_position : (size, size, 3) float64, mm -- each texel's surfel position (+inf: no surfel).
    position : (f size, f size, 3) float64, mm -- each sub-texel sample's position.
    area : (f size, f size) float64, mm^2 -- its area (0: no sample).
    normal : (f size, f size, 3) float64 -- its unit surface normal.
    stretch : (size, size, 2) float64, mm -- a texel's side along u and v (filled where no surfel).
    sub_texels : (S, 2) int64 -- the samples' sub-texels, in the order :meth:`with_irradiance` takes them.
    irradiance : (f size, f size, 3) float64 or None -- ``E_t`` at the samples (:meth:`with_irradiance`).
    """

    factor: int
    texels: np.ndarray
    parent_position: np.ndarray
    position: np.ndarray
    area: np.ndarray
    normal: np.ndarray
    stretch: np.ndarray
    sub_texels: np.ndarray
    irradiance: np.ndarray | None = None

    @classmethod
    def build(cls, factor: int, texels, surfel_positions, sub_texels, sub_parents, sub_positions, sub_areas,
              sub_normals, stretch) -> SubTexelGrid:
        """From the surfels' texels (N, 2) and positions (N, 3), the samples' sub-texels (S, 2) (a ``factor size``
        map's), surfel indices (S,), positions, areas and unit normals, and the stretch map (size, size, 2) mm
        per texel. A sample in a texel without a surfel of its own stands for its surfel there (the texel's
        ``parent_position`` is that surfel's)."""
        f = int(factor)
        st = np.asarray(stretch, dtype=np.float64)
        size = st.shape[0]
        if f < 1 or st.shape != (size, size, 2):
            raise InputError(f"factor must be >= 1 and stretch (size, size, 2), got {f}, {st.shape}")
        texels = np.asarray(texels, dtype=np.int64)
        sub = np.asarray(sub_texels, dtype=np.int64)
        parent = np.full((size, size, 3), np.inf)
        own = np.zeros((size, size), dtype=bool)
        own[texels[:, 0], texels[:, 1]] = True
        borrowed = ~own[sub[:, 0] // f, sub[:, 1] // f]
        parent[sub[borrowed, 0] // f, sub[borrowed, 1] // f] = np.asarray(surfel_positions)[np.asarray(sub_parents)[borrowed]]
        parent[texels[:, 0], texels[:, 1]] = surfel_positions
        pos = np.zeros((f * size, f * size, 3))
        area = np.zeros((f * size, f * size))
        pos[sub[:, 0], sub[:, 1]] = sub_positions
        area[sub[:, 0], sub[:, 1]] = sub_areas
        normal = np.zeros((f * size, f * size, 3))
        normal[sub[:, 0], sub[:, 1]] = sub_normals
        empty = ~(st.min(axis=2) > 0)
        if empty.all():
            raise InputError("the stretch map has no covered texel")
        if empty.any():
            _, (ii, jj) = ndimage.distance_transform_edt(empty, return_indices=True)
            st = st[ii, jj]
        return cls(f, texels, parent, pos, area, normal, np.ascontiguousarray(st), sub)

    def with_irradiance(self, irradiance) -> SubTexelGrid:
        """The same grid with ``E_t`` (S, 3) at its samples, in the order of :attr:`sub_texels`."""
        e = nonnegative(as_real(irradiance, "irradiance"), "irradiance")
        n = self.sub_texels.shape[0]
        if e.shape != (n, 3):
            raise InputError(f"irradiance must be ({n}, 3) (E_t per sub-texel sample), got {e.shape}")
        grid = np.zeros(self.position.shape)
        grid[self.sub_texels[:, 0], self.sub_texels[:, 1]] = e
        return SubTexelGrid(self.factor, self.texels, self.parent_position, self.position, self.area, self.normal,
                            self.stretch, self.sub_texels, grid)

    def windows(self, uv, rho2: float) -> np.ndarray:
        """(M, 4) int64 ``lo_row, lo_col, hi_row, hi_col`` texel windows that hold the surface within ``rho2`` of
        points at ``uv`` (glTF convention) along the atlas (one texel of margin, at most
        :data:`WINDOW_MAX_TEXELS` + 1 each side), clipped to the map. A surfel within ``rho2`` outside its
        query's window (across a seam, or beyond the cap) is summed as itself: any window is consistent."""
        size = self.parent_position.shape[0]
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        row = np.clip(np.floor(uv[:, 1] * size), 0, size - 1).astype(np.int64)
        col = np.clip(np.floor(uv[:, 0] * size), 0, size - 1).astype(np.int64)
        st = self.stretch[row, col]  # (M, 2): along u (columns), along v (rows)
        rad_c = np.minimum(np.ceil(rho2 / st[:, 0]), WINDOW_MAX_TEXELS).astype(np.int64) + 1
        rad_r = np.minimum(np.ceil(rho2 / st[:, 1]), WINDOW_MAX_TEXELS).astype(np.int64) + 1
        return np.ascontiguousarray(np.stack([np.maximum(row - rad_r, 0), np.maximum(col - rad_c, 0),
                                              np.minimum(row + rad_r, size - 1), np.minimum(col + rad_c, size - 1)], 1))
