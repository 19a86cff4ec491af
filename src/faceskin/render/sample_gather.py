"""The texture path's narrow Gaussians, evaluated at the camera samples from the sub-texel irradiance.

Texture-space diffusion (:mod:`faceskin.render.diffusion`, d'Eon & Luebke 2007) writes the subsurface
exitance as a weighted sum of Gaussian blurs of the transmitted irradiance,

    ``M(xo) = (1/pi) sum_k w_k(xo) (G_{v_k} * E_t)(xo)``,

and draws each blur on the irradiance texture. A Gaussian a few texels wide comes out of the grid with
its own width (the grid's box-and-tent blur left out of its variance); one narrower than about half a
texel is no blur the grid can draw, only its sampling, and the renderer evaluates it at the camera sample
as a delta (``sharp_sigma_texels``); in between (0.2-0.9 mm at the 0.43-0.57 mm texels of a 1024^2
atlas, 5-11 % of the profile's weight) neither is right, and at a hard cast shadow (the chin's on the
neck, the nose's) the difference shows in 16x16-pixel blocks (``benchmarks/convergence.py``).

With ``gather_sigma_texels`` the Gaussians narrower than that many texels are evaluated at each camera
sample as a quadrature over the irradiance's sub-texel samples (the ``f x f`` samples whose area mean is
a texel's value, spacing ``s = h / f``), split as the hierarchical integrator's near field is
(:mod:`faceskin.render.near_field`) by a smooth partition of unity ``w_core`` (1 within ``0.3 c2``,
smoothstep to 0 at ``c2 = CORE_RADIUS_FACTOR s``):

    ``(G * E)(x) ~ I_core E(x) + (1 - I_core) sum_j G(r_j) (1 - w_core(r_j)) A_j E_j / sum_j G(r_j) (1 - w_core(r_j)) A_j``,

``I_core = ∫ G w_core dA = ∫ (1 - exp(-r^2 / 2v)) (-w_core'(r)) dr`` (8-point Gauss-Legendre), ``E(x)`` the
sample's own irradiance (its own shadow rays), ``r_j`` the 3D distances to the sub-texels within
``GATHER_TRUNCATE`` standard deviations along the atlas. The core follows a shadow's edge at the pixel's
resolution, the ring resolves the rest of the Gaussian at the sub-texel spacing; normalised as the grid's
blurs are (Knutsson & Westin 1993), so that a uniform irradiance stays uniform up to a border or a seam.
A Gaussian much narrower than the core is its core: the delta of the plain scheme.

References
----------
.. [1] E. d'Eon, D. Luebke, "Advanced Techniques for Realistic Real-Time Skin Rendering", GPU Gems 3,
   ch. 14, 2007.
.. [2] H. Knutsson, C.-F. Westin, "Normalized and Differential Convolution", CVPR 1993.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.render.near_field import CORE_RADIUS_FACTOR, cell_distance2, near_weight, smoothstep_band

__all__ = ["GATHER_DELTA_SPACINGS", "GATHER_MAX_RADIUS", "GATHER_SIGMA_TEXELS", "GATHER_TRUNCATE", "SampleGather"]

GATHER_SIGMA_TEXELS = 1.5
"""The picture settings' ``RenderOptions.gather_sigma_texels``: the Gaussians narrower than this many irradiance
texels are gathered at the camera samples (the grid draws the wider ones with their own width)."""
GATHER_DELTA_SPACINGS = 0.2
"""With the gather, a Gaussian narrower than this many sub-texel spacings is all core: a delta at the sample."""

GATHER_TRUNCATE = 3.5
"""The ring's reach in standard deviations of the widest gathered Gaussian (0.2 % of a 2D Gaussian's mass beyond)."""
GATHER_MAX_RADIUS = 24
"""At most this many sub-texels each side of the sample's (a strongly compressed atlas region is truncated)."""


@numba.njit(cache=True, nogil=True, parallel=True)
def _gather_kernel(grid_pos, grid_area, grid_e, sample_pos, sample_e, centre, radius, inv_two_var, core, c1, c2,
                   weights, out):
    """``out[m, c] = sum_k weights[m, c, k] (core_k E_m + (1 - core_k) ring mean)`` (module docstring)."""
    n = sample_pos.shape[0]
    h = grid_area.shape[0]
    w = grid_area.shape[1]
    n_k = inv_two_var.shape[0]
    for m in numba.prange(n):
        num = np.zeros((n_k, 3))
        den = np.zeros(n_k)
        active = np.zeros(n_k, np.bool_)  # the Gaussians gathered at this sample (weight > 0)
        for k in range(n_k):
            active[k] = weights[m, 0, k] + weights[m, 1, k] + weights[m, 2, k] > 0.0
        x0 = sample_pos[m, 0]
        x1 = sample_pos[m, 1]
        x2 = sample_pos[m, 2]
        for r in range(max(centre[m, 0] - radius[m, 0], 0), min(centre[m, 0] + radius[m, 0], h - 1) + 1):
            for c in range(max(centre[m, 1] - radius[m, 1], 0), min(centre[m, 1] + radius[m, 1], w - 1) + 1):
                a = grid_area[r, c]
                if a <= 0.0:
                    continue
                dd = cell_distance2(grid_pos, r, c, x0, x1, x2)
                ring = (1.0 - near_weight(math.sqrt(dd), c1, c2)) * a
                if ring <= 0.0:
                    continue
                for k in range(n_k):
                    if not active[k]:
                        continue
                    g = math.exp(-dd * inv_two_var[k]) * ring
                    den[k] += g
                    for ch in range(3):
                        num[k, ch] += g * grid_e[r, c, ch]
        for ch in range(3):
            total = 0.0
            for k in range(n_k):
                mean = num[k, ch] / den[k] if den[k] > 0.0 else sample_e[m, ch]
                total += weights[m, ch, k] * (core[k] * sample_e[m, ch] + (1.0 - core[k]) * mean)
            out[m, ch] = total


class SampleGather:
    """The gathered Gaussians' quadrature over a sub-texel irradiance grid (module docstring).

    Parameters
    ----------
    positions : (H, W, 3) array_like, mm -- each sub-texel sample's position.
    areas : (H, W) array_like, mm^2 -- its area; 0 where the grid has no sample.
    stretch_mm : (H, W, 2) array_like, mm -- each cell's side along u (a step in column) and v (a step in row),
        filled where there is no sample; it sets the window.
    variances_mm2 : (K,) array_like -- the gathered Gaussians' variances (> 0).
    spacing_mm : float -- the samples' typical spacing ``s`` (the core's radius is ``CORE_RADIUS_FACTOR s``).
    sigma_mm : (H, W) array_like, optional -- the widest Gaussian gathered at each cell (mm; default the widest
        of ``variances_mm2``): the window reaches ``GATHER_TRUNCATE`` of it.
    """

    def __init__(self, positions, areas, stretch_mm, variances_mm2, spacing_mm: float, sigma_mm=None):
        self.positions = np.ascontiguousarray(positions, dtype=np.float64)
        self.areas = np.ascontiguousarray(areas, dtype=np.float64)
        h, w = self.areas.shape
        if self.positions.shape != (h, w, 3):
            raise InputError(f"positions must be ({h}, {w}, 3), got {self.positions.shape}")
        self.variances_mm2 = np.asarray(variances_mm2, dtype=np.float64).reshape(-1)
        if self.variances_mm2.size == 0 or not np.all(self.variances_mm2 > 0):
            raise InputError("variances_mm2 must be non-empty and > 0")
        stretch = np.asarray(stretch_mm, dtype=np.float64)
        if stretch.shape != (h, w, 2) or not np.all(stretch > 0):
            raise InputError(f"stretch_mm must be ({h}, {w}, 2) and > 0, got {stretch.shape}")
        sigma = (np.full((h, w), float(np.sqrt(self.variances_mm2.max()))) if sigma_mm is None
                 else np.asarray(sigma_mm, dtype=np.float64))
        if sigma.shape != (h, w):
            raise InputError(f"sigma_mm must be ({h}, {w}), got {sigma.shape}")
        reach = GATHER_TRUNCATE * sigma[..., None]
        # (H, W, 2): sub-texels each side along v (rows) and u (columns)
        self.radius = np.minimum(np.ceil(reach / stretch[..., ::-1]), GATHER_MAX_RADIUS).astype(np.int64)
        self.c2 = CORE_RADIUS_FACTOR * float(spacing_mm)
        self.c1, radii, band = smoothstep_band(self.c2)  # band: -w_core'(r) dr
        # I_core = ∫ G w_core dA = ∫ (1 - exp(-r^2 / 2v)) (-w_core') dr
        self.core = np.array([np.sum(band * (1.0 - np.exp(-radii ** 2 / (2.0 * v)))) for v in self.variances_mm2])

    @property
    def shape(self) -> tuple[int, int]:
        return self.areas.shape

    def __call__(self, irradiance, uv, points, point_irradiance, weights) -> np.ndarray:
        """``sum_k weights[:, :, k] (G_{v_k} * E)(points)`` (N, 3) (module docstring).

        Parameters
        ----------
        irradiance : (H, W, 3) array_like -- ``E`` at the grid's samples.
        uv : (N, 2) array_like -- the points' atlas coordinates (glTF convention), for the window.
        points : (N, 3) array_like, mm -- the points.
        point_irradiance : (N, 3) array_like -- ``E`` at the points themselves (the core's).
        weights : (N, 3, K) array_like -- each point's weight of each Gaussian per channel.
        """
        h, w = self.shape
        e = np.ascontiguousarray(irradiance, dtype=np.float64)
        if e.shape != (h, w, 3):
            raise InputError(f"irradiance must be ({h}, {w}, 3), got {e.shape}")
        uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        e_pts = np.ascontiguousarray(point_irradiance, dtype=np.float64)
        wts = np.ascontiguousarray(weights, dtype=np.float64)
        n = pts.shape[0]
        if uv.shape[0] != n or e_pts.shape != (n, 3) or wts.shape != (n, 3, self.variances_mm2.size):
            raise InputError(f"uv {uv.shape}, points {pts.shape}, point_irradiance {e_pts.shape} and "
                             f"weights {wts.shape} disagree")
        row = np.clip(np.floor(uv[:, 1] * h), 0, h - 1).astype(np.int64)
        col = np.clip(np.floor(uv[:, 0] * w), 0, w - 1).astype(np.int64)
        centre = np.ascontiguousarray(np.stack([row, col], axis=1))
        radius = np.ascontiguousarray(self.radius[row, col])
        out = np.empty((n, 3))
        _gather_kernel(self.positions, self.areas, e, pts, e_pts, centre, radius, 0.5 / self.variances_mm2,
                       self.core, self.c1, self.c2, wts, out)
        return out
