"""Texture-space diffusion: the fast path of the subsurface term (d'Eon & Luebke 2007).

The subsurface exitance of the skin model (ARCHITECTURE.md "The model";
:mod:`faceskin.render.subsurface` is the accurate path),

    ``M(xo) = (1/pi) ∫ Rd(|xi - xo|; params at xo) E_t(xi) dA(xi)``,

is evaluated on the texture atlas instead of on surfels: the dipole profile of
every texel is approximated by a **sum of Gaussians** with fixed variances
``v_k`` and per-texel weights ``w_k``,

    ``Rd(r) ~ sum_k w_k G_{v_k}(r)``,  ``G_v(r) = exp(-r^2 / 2v) / (2 pi v)``
    (unit integral over the plane),

so that ``M = (1/pi) sum_k w_k(xo) (G_{v_k} * E_t)(xo)`` is a weighted sum of
Gaussian blurs of the irradiance texture (d'Eon & Luebke 2007, GPU Gems 3
ch. 14, §14.4-14.5).  Because Gaussians are separable and
``G_a * G_b = G_{a+b}``, each blur is two 1-D passes applied incrementally to
the previous one (variance ``v_k - v_{k-1}``).

Pieces
------
* :func:`fit_sum_of_gaussians` -- non-negative least squares fit of the
  weights to the Jensen et al. 2001 profile, ``min ∫ (Rd - sum w_k G_k)^2 r dr``
  (scipy ``nnls`` on r-weighted samples), then rescaled so that
  ``sum_k w_k = Rd_total`` exactly (energy conservation, since each G_k has
  unit integral);
* :class:`SoGTable` / :func:`build_sog_table` / :func:`default_sog_table` --
  the fits precomputed on a grid of the model's maps (``Rd``,
  ``log(1/sigma_tr)``), stored as energy fractions ``w_k / Rd``;
  :func:`sog_weights` interpolates them bilinearly per texel and channel and
  multiplies by the texel's ``Rd`` (so the total is exact at every texel);
* :func:`stretch_map` -- mm per texel along u and v, from the mesh (the
  columns of the Jacobian of the uv -> 3D map of each triangle, rasterised);
* :func:`diffuse_texture` -- the blurs with a spatially varying kernel width
  (``sigma_texels = sqrt(v) / (mm per texel)`` at the output texel) and the
  weighted combination; :func:`diffuse_texture_from_maps` does
  :func:`sog_weights` + :func:`diffuse_texture`.

Variances
---------
``DEFAULT_VARIANCES_MM2`` = 10 variances log-spaced from 2.5e-4 to 40 mm^2
(ratio 3.79, widths 0.016-6.3 mm).  The dipole's near peak has width
``zr = 1/sigma_t'``, 0.01-0.3 mm for Rd in [0.05, 0.9] and 1/sigma_tr in
[0.25, 4] mm, and its tail decays like ``exp(-sigma_tr r)``, reaching
~15 mm at 1/sigma_tr = 4 mm: the smallest width resolves the peak of bright,
thin skin, the largest the red tail.  Widths in steps of ~2 keep the fit
error near 1 % where d'Eon & Luebke's six skin variances (0.0064-7.41 mm^2,
for a three-layer profile) reach 6 % median and fail for translucent
channels; eight variances over 0.005-30 mm^2 fail for Rd >= 0.8 at
1/sigma_tr <= 1 mm (11-35 % L2: the peak is unresolved).  Gaussians narrower
than a texel cost nothing (identity blur).

Measured fit quality (``n_samples = 400``, ``eta = 1.3``; relative L2 =
``sqrt(∫ (fit - Rd)^2 r dr / ∫ Rd^2 r dr)``; misplaced energy =
``∫ |fit - Rd| dA / Rd_total``): over the default table's grid (Rd 0.01-0.95,
1/sigma_tr 0.2-5 mm) the relative L2 error has median 0.82 %, 95th
percentile 6.6 % and max 78 % (Rd = 0.95 at 1/sigma_tr = 0.2 mm, where
``zr`` = 0.005 mm is narrower than the narrowest Gaussian; errors above 2 %
occur only at the grid's corners: Rd <= 0.03, 1/sigma_tr >= 4.5 mm, or
Rd >= 0.7 with 1/sigma_tr <= 0.3 mm).  In the skin range (Rd 0.05-0.8,
1/sigma_tr 0.5-3 mm): L2 median 0.80 %, max 1.85 %; misplaced energy median
1.6 %, max 4.5 %.  Bilinear interpolation between grid nodes adds little
(skin range, at cell midpoints: max 1.56 % vs 1.53 % fitted directly).
Total energy is exact (``sum w_k = Rd_total`` to rounding) after the
rescaling, which moved the NNLS totals by factors 0.89-1.03 over the grid
(0.991-1.008 in the skin range).

Boundaries
----------
Texels outside the chart(s) (``coverage = 0``) have no surface.  Blurring
``E coverage`` alone would darken the chart's edge (the kernel would average
in zeros), so each blur is normalised by the equally blurred coverage:
``(G * (E c)) / (G * c)`` (normalised convolution), which keeps a uniform
irradiance uniform up to the edge; at the edge the missing neighbourhood is
treated as if lit like the surface that is there.  (The hierarchical
integrator instead lets the edge darken, physically: surface that is not
there does not scatter light in.)  Diffusion does not cross uv seams, and
charts closer in the atlas than the widest kernel (~3 x 6.3 mm) bleed into
each other: leave a gutter.  The stretch is treated per axis
(``mm/texel`` along u and v), exact for parameterisations that are
conformal or stretch along the u and v axes.

Measured against the hierarchical integrator (:mod:`faceskin.render.subsurface`,
eps = 0.02, order 2, on the texel surfels), skin-like coefficients (Rd = (0.55, 0.35,
0.25), 1/sigma_tr = (1.79, 1.03, 0.65) mm), relative RMS over covered texels
(``||M_fast - M_h|| / ||M_h||``) and max relative error over texels with
``M_h`` above 1 % of its maximum:

    ===================================  =========  ==========  ===========  ==========
    scene (texture, mm per texel)        RMS        max, M_h >  max, M_h >   RMS, all
                                         interior   1 % peak    10 % peak    covered
    ===================================  =========  ==========  ===========  ==========
    (i) plane 64 mm, 128^2 (0.50)        0.28 %     7.0 %       7.0 %        4.1 %
    (i) plane 64 mm, 256^2 (0.25)        0.14 %     16.5 %      2.7 %        3.5 %
    (ii) cap R = 30 mm, 128^2 (0.46-0.69) 0.20 %    2.0 %       0.5 %        6.9 %
    (ii) cap R = 30 mm, 256^2 (0.23-0.35) 0.14 %    2.5 %       0.5 %        5.9 %
    ===================================  =========  ==========  ===========  ==========

(i) a flat square, uv = its own coordinates, light 30 mm above the centre,
hard shadow for x > 8 mm; interior = more than 10 mm from the mesh border.
(ii) a spherical cap (half-angle 70 deg) with a stereographic (conformal) uv
map, point light at 100 mm, 40 deg off the cap's axis, so the terminator
crosses the cap; interior = polar angle < 50 deg.  In the lit interior the
two agree to ~0.1 %; the largest relative differences are in the shadow's
tail (the Gaussians' tails fall faster than the dipole's exponential:
+25 % at 2 mm, +80 % at 3 mm into the shadow for the blue channel, where
``M`` is below 1 % of its peak) and at the shadow edge at 0.5 mm texels;
"all covered" is dominated by the mesh border, where the hierarchical
result darkens and the fast path, by design, does not.

References
----------
.. [1] E. d'Eon, D. Luebke, "Advanced Techniques for Realistic Real-Time Skin
   Rendering", GPU Gems 3, ch. 14, 2007 (sum-of-Gaussians diffusion profiles,
   texture-space diffusion, stretch correction).
.. [2] H. W. Jensen, S. R. Marschner, M. Levoy, P. Hanrahan, "A Practical
   Model for Subsurface Light Transport", SIGGRAPH 2001, Eqs. 4-5.
.. [3] H. Knutsson, C.-F. Westin, "Normalized and Differential Convolution",
   CVPR 1993 (normalisation by the blurred coverage).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numba
import numpy as np
from scipy import ndimage
from scipy.optimize import nnls

from faceskin.errors import GeometryError, InputError
from faceskin.model import dipole
from faceskin.model.fresnel import ETA_SKIN, A
from faceskin.model.mesh import TriMesh

__all__ = [
    "COARSE_SIGMA_TEXELS",
    "DEFAULT_VARIANCES_MM2",
    "GaussianFit",
    "SoGTable",
    "build_sog_table",
    "default_sog_table",
    "diffuse_texture",
    "diffuse_texture_from_maps",
    "fit_sum_of_gaussians",
    "gaussian_profile",
    "sog_weights",
    "stretch_map",
    "TextureDiffusion",
]

DEFAULT_VARIANCES_MM2 = np.geomspace(2.5e-4, 40.0, 10)
"""The fixed Gaussian variances (mm^2) of the sum-of-Gaussians fit (module docstring)."""

_DEFAULT_TRUNCATE = 4.0  # kernel radius in standard deviations
COARSE_SIGMA_TEXELS = 2.0
"""A blur whose input is already this smooth (standard deviations, in texels of a grid 2x coarser) runs on that grid."""


# ----------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------
def _as_float_array(x, name: str) -> np.ndarray:
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a real array: {exc}") from None


def _check_variances(variances_mm2) -> np.ndarray:
    v = _as_float_array(variances_mm2, "variances_mm2")
    if v.ndim != 1 or v.size < 1:
        raise InputError(f"variances_mm2 must be a non-empty 1-D array (mm^2), got shape {v.shape}")
    if not np.all(np.isfinite(v)) or np.any(v <= 0.0) or np.any(np.diff(v) <= 0.0):
        raise InputError("variances_mm2 must be finite, > 0 and strictly increasing (mm^2)")
    return v


def _check_rd_translucency(rd, translucency_mm) -> tuple[np.ndarray, np.ndarray]:
    r = _as_float_array(rd, "rd")
    t = _as_float_array(translucency_mm, "translucency_mm")
    if not np.all(np.isfinite(r)) or np.any(r <= 0.0) or np.any(r >= 1.0):
        raise InputError("rd (total diffuse reflectance, albedo) must lie in (0, 1)")
    if not np.all(np.isfinite(t)) or np.any(t <= 0.0):
        raise InputError("translucency_mm (1/sigma_tr) must be finite and > 0 (mm)")
    try:
        r, t = np.broadcast_arrays(r, t)
    except ValueError:
        raise InputError(f"rd {r.shape} and translucency_mm {t.shape} do not broadcast") from None
    return r, t


# ----------------------------------------------------------------------------
# the sum-of-Gaussians fit
# ----------------------------------------------------------------------------
def gaussian_profile(r_mm, weights, variances_mm2) -> np.ndarray:
    """Sum of normalised 2-D Gaussians ``sum_k w_k exp(-r^2 / 2 v_k) / (2 pi v_k)`` (mm^-2).

    Parameters
    ----------
    r_mm : (n,) array_like, mm
    weights : (..., K) array_like
    variances_mm2 : (K,) array_like, mm^2

    Returns
    -------
    profile : ndarray, shape ``(n,) + weights.shape[:-1]``, mm^-2
    """
    r = _as_float_array(r_mm, "r_mm").ravel()
    v = _check_variances(variances_mm2)
    w = _as_float_array(weights, "weights")
    if w.shape[-1:] != v.shape:
        raise InputError(f"weights {w.shape} must end in the number of variances {v.size}")
    g = np.exp(-(r[:, None] ** 2) / (2.0 * v)) / (2.0 * np.pi * v)  # (n, K)
    return np.tensordot(g, w, axes=([1], [-1]))


@dataclass(frozen=True)
class GaussianFit:
    """Result of :func:`fit_sum_of_gaussians`; leading shape = broadcast of the inputs.

    Attributes
    ----------
    weights : (..., K) ndarray
        Non-negative weights; ``weights.sum(-1) == rd`` (exact total).
    variances_mm2 : (K,) ndarray, mm^2
    rel_l2 : (...) ndarray
        ``sqrt(∫ (fit - Rd)^2 r dr / ∫ Rd^2 r dr)`` after the rescaling.
    misplaced_energy : (...) ndarray
        ``∫ |fit - Rd| dA / Rd_total``.
    energy_rescale : (...) ndarray
        ``Rd_total / sum(w_nnls)``: the factor applied to the NNLS weights.
    """

    weights: np.ndarray
    variances_mm2: np.ndarray
    rel_l2: np.ndarray
    misplaced_energy: np.ndarray
    energy_rescale: np.ndarray


def _fit_one(rd: float, translucency: float, v: np.ndarray, eta: float, n_samples: int):
    """NNLS fit of one profile: returns (weights, rel_l2, misplaced energy, rescale)."""
    s, a = dipole.coefficients_from_rd_translucency(rd, translucency, eta)
    s, a = float(s), float(a)
    zr = 1.0 / (s + a)
    zv = zr * (1.0 + (4.0 / 3.0) * float(A(eta)))
    # log-spaced radii: ∫ f r dr = ∫ f r^2 du with r = e^u; rectangle rule in u
    r_min = 0.01 * min(zr, math.sqrt(v[0]))
    r_max = 15.0 * translucency + 10.0 * zv + 4.0 * math.sqrt(v[-1])
    u = np.linspace(math.log(r_min), math.log(r_max), n_samples)
    r = np.exp(u)
    q = r * r * (u[1] - u[0])  # quadrature weights of r dr
    prof = dipole.radial_profile(r, s, a, eta)
    g = np.exp(-(r[:, None] ** 2) / (2.0 * v)) / (2.0 * np.pi * v)
    sq = np.sqrt(q)
    w, _ = nnls(g * sq[:, None], prof * sq)
    total = float(w.sum())
    if total <= 0.0:
        raise InputError(f"no non-negative sum of Gaussians fits Rd = {rd}, 1/sigma_tr = {translucency} mm")
    rescale = rd / total
    w = w * rescale  # exact total: sum_k w_k = Rd_total (each G_k integrates to 1)
    fit = g @ w
    rel_l2 = math.sqrt(float(np.sum(q * (fit - prof) ** 2) / np.sum(q * prof**2)))
    misplaced = float(2.0 * np.pi * np.sum(q * np.abs(fit - prof)) / rd)
    return w, rel_l2, misplaced, rescale


def fit_sum_of_gaussians(
    rd,
    translucency_mm,
    *,
    variances_mm2=DEFAULT_VARIANCES_MM2,
    eta=ETA_SKIN,
    n_samples: int = 400,
) -> GaussianFit:
    """Fit ``Rd(r) ~ sum_k w_k G_{v_k}(r)`` with fixed variances (d'Eon & Luebke 2007 §14.4.2).

    Parameters
    ----------
    rd : float or array_like
        Total diffuse reflectance (the albedo map's value), in (0, 1); with
        ``eta`` it fixes ``alpha' = Rd^-1(rd)`` (Jensen et al. 2001 Eq. 5).
    translucency_mm : float or array_like, broadcast, mm
        ``1 / sigma_tr`` (> 0).  ``(rd, translucency)`` determine
        ``(sigma_s', sigma_a)`` (:func:`faceskin.model.dipole.coefficients_from_rd_translucency`).
    variances_mm2 : (K,) array_like, keyword-only, mm^2
        Strictly increasing Gaussian variances (default
        :data:`DEFAULT_VARIANCES_MM2`).
    eta : float, keyword-only
        ``n_skin / n_air``.
    n_samples : int, keyword-only
        Log-spaced radii of the least-squares fit (>= 2 K).

    Returns
    -------
    GaussianFit

    Notes
    -----
    Minimises ``∫_0^inf (Rd(r) - sum_k w_k G_k(r))^2 r dr`` over ``w >= 0``:
    samples at log-spaced radii ``r_i`` (from ``0.01 min(zr, sqrt(v_1))`` to
    beyond the tail) with quadrature weights ``q_i = r_i^2 du`` (since
    ``r dr = r^2 du``, ``u = log r``); rows scaled by ``sqrt(q_i)``; scipy
    ``nnls``.  The weights are then rescaled by ``Rd_total / sum_k w_k`` so
    that the blur conserves energy exactly.

    Examples
    --------
    >>> fit = fit_sum_of_gaussians(0.4, 1.0)
    >>> bool(abs(fit.weights.sum() - 0.4) < 1e-15), bool(fit.rel_l2 < 0.02)
    (True, True)
    """
    r, t = _check_rd_translucency(rd, translucency_mm)
    v = _check_variances(variances_mm2)
    n = int(n_samples)
    if n < 2 * v.size:
        raise InputError(f"n_samples must be >= 2 x the number of variances ({2 * v.size}), got {n_samples!r}")
    e = float(eta)
    shape = r.shape
    w = np.empty(shape + (v.size,))
    l2 = np.empty(shape)
    mis = np.empty(shape)
    res = np.empty(shape)
    for idx in np.ndindex(shape):
        w[idx], l2[idx], mis[idx], res[idx] = _fit_one(float(r[idx]), float(t[idx]), v, e, n)
    return GaussianFit(w, v.copy(), l2, mis, res)


@dataclass(frozen=True)
class SoGTable:
    """Sum-of-Gaussians fits tabulated over the model's maps (:func:`build_sog_table`).

    Attributes
    ----------
    rd : (n_rd,) ndarray
        Grid of total diffuse reflectance (uniform).
    log_translucency : (n_tr,) ndarray
        Grid of ``log(1/sigma_tr / 1 mm)`` (uniform).
    fractions : (n_rd, n_tr, K) ndarray
        ``w_k / Rd`` of each fit (non-negative, summing to 1).
    variances_mm2 : (K,) ndarray, mm^2
    rel_l2, misplaced_energy, energy_rescale : (n_rd, n_tr) ndarray
        The fit diagnostics of :class:`GaussianFit` at the grid nodes.
    eta : float
    """

    rd: np.ndarray
    log_translucency: np.ndarray
    fractions: np.ndarray
    variances_mm2: np.ndarray
    rel_l2: np.ndarray
    misplaced_energy: np.ndarray
    energy_rescale: np.ndarray
    eta: float

    @property
    def n_gaussians(self) -> int:
        return int(self.variances_mm2.size)


def build_sog_table(
    *,
    rd_range=(0.01, 0.95),
    translucency_range_mm=(0.2, 5.0),
    n_rd: int = 48,
    n_translucency: int = 32,
    variances_mm2=DEFAULT_VARIANCES_MM2,
    eta=ETA_SKIN,
    n_samples: int = 400,
) -> SoGTable:
    """Precompute the sum-of-Gaussians fits on a grid of ``(Rd, log 1/sigma_tr)``.

    The grid is in the model's own map quantities (albedo ``Rd`` and
    translucency ``1/sigma_tr``): ``Rd`` determines ``alpha'`` (one-to-one),
    so this is the ``(alpha', sigma_tr)`` family of profiles.

    Parameters
    ----------
    rd_range : (float, float), keyword-only
        Inside (0, 1).
    translucency_range_mm : (float, float), keyword-only, mm
        ``1/sigma_tr`` range (> 0), sampled log-uniformly.
    n_rd, n_translucency : int, keyword-only
        Grid sizes (>= 2).
    variances_mm2, eta, n_samples : as in :func:`fit_sum_of_gaussians`

    Returns
    -------
    SoGTable
    """
    lo, hi = (float(x) for x in rd_range)
    tlo, thi = (float(x) for x in translucency_range_mm)
    if not (0.0 < lo < hi < 1.0):
        raise InputError(f"rd_range must satisfy 0 < lo < hi < 1, got {rd_range!r}")
    if not (0.0 < tlo < thi and math.isfinite(thi)):
        raise InputError(f"translucency_range_mm must satisfy 0 < lo < hi (mm), got {translucency_range_mm!r}")
    if int(n_rd) < 2 or int(n_translucency) < 2:
        raise InputError("n_rd and n_translucency must be >= 2")
    rd_axis = np.linspace(lo, hi, int(n_rd))
    lt_axis = np.linspace(math.log(tlo), math.log(thi), int(n_translucency))
    fit = fit_sum_of_gaussians(
        rd_axis[:, None], np.exp(lt_axis)[None, :], variances_mm2=variances_mm2, eta=eta, n_samples=n_samples
    )
    fractions = fit.weights / rd_axis[:, None, None]
    return SoGTable(
        rd_axis, lt_axis, fractions, fit.variances_mm2, fit.rel_l2, fit.misplaced_energy,
        fit.energy_rescale, float(eta),
    )


@functools.lru_cache(maxsize=4)
def default_sog_table(eta: float = ETA_SKIN) -> SoGTable:
    """The default table (:func:`build_sog_table` defaults), computed once per ``eta`` (~1 s)."""
    return build_sog_table(eta=eta)


def sog_weights(rd, translucency_mm, *, table: SoGTable | None = None) -> np.ndarray:
    """Per-texel sum-of-Gaussians weights from the albedo and translucency maps.

    Bilinear interpolation of the table's energy fractions in
    ``(Rd, log 1/sigma_tr)`` (clamped to the table's range), times the
    texel's own ``Rd``: ``sum_k w_k = Rd`` exactly at every texel.

    Parameters
    ----------
    rd : array_like, e.g. (H, W, 3)
        Albedo (total diffuse reflectance) per texel and channel, in (0, 1).
    translucency_mm : array_like, broadcast, mm
        ``1/sigma_tr`` per texel and channel (> 0).
    table : SoGTable, keyword-only
        Default :func:`default_sog_table`.

    Returns
    -------
    weights : ndarray, shape ``broadcast + (K,)``
    """
    r, t = _check_rd_translucency(rd, translucency_mm)
    tab = default_sog_table() if table is None else table
    if not isinstance(tab, SoGTable):
        raise InputError(f"table must be a SoGTable, got {type(tab).__name__}")
    x = _grid_coordinate(r, tab.rd)
    y = _grid_coordinate(np.log(t), tab.log_translucency)
    i0 = np.floor(x).astype(np.int64)
    j0 = np.floor(y).astype(np.int64)
    i0 = np.minimum(i0, tab.rd.size - 2)
    j0 = np.minimum(j0, tab.log_translucency.size - 2)
    fx = (x - i0)[..., None]
    fy = (y - j0)[..., None]
    f = tab.fractions
    frac = ((1 - fx) * (1 - fy) * f[i0, j0] + fx * (1 - fy) * f[i0 + 1, j0]
            + (1 - fx) * fy * f[i0, j0 + 1] + fx * fy * f[i0 + 1, j0 + 1])
    frac /= frac.sum(axis=-1, keepdims=True)  # rounding only: the corners each sum to 1
    return frac * r[..., None]


def _grid_coordinate(value: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Fractional index of ``value`` on a uniform ``axis``, clamped to [0, n - 1]."""
    step = (axis[-1] - axis[0]) / (axis.size - 1)
    return np.clip((value - axis[0]) / step, 0.0, axis.size - 1)


# ----------------------------------------------------------------------------
# stretch map
# ----------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _rasterise_kernel(uv_px, faces, size_h, size_w, face_id, bary):
    """Texel-centre rasterisation of the uv triangles (later triangles win ties).

    ``uv_px`` (V, 2) in texel units (x = column, y = row); texel (i, j) has its
    centre at (j + 0.5, i + 0.5).  Writes the covering face and the
    barycentrics of the texel centre.
    """
    for f in range(faces.shape[0]):
        a = faces[f, 0]
        b = faces[f, 1]
        c = faces[f, 2]
        ax, ay = uv_px[a, 0], uv_px[a, 1]
        bx, by = uv_px[b, 0], uv_px[b, 1]
        cx, cy = uv_px[c, 0], uv_px[c, 1]
        det = (bx - ax) * (cy - ay) - (cx - ax) * (by - ay)
        if det == 0.0:
            continue
        j_lo = max(int(math.floor(min(ax, bx, cx) - 0.5)), 0)
        j_hi = min(int(math.ceil(max(ax, bx, cx) - 0.5)), size_w - 1)
        i_lo = max(int(math.floor(min(ay, by, cy) - 0.5)), 0)
        i_hi = min(int(math.ceil(max(ay, by, cy) - 0.5)), size_h - 1)
        tol = -1e-12 * abs(det)
        for i in range(i_lo, i_hi + 1):
            py = i + 0.5
            for j in range(j_lo, j_hi + 1):
                px = j + 0.5
                l1 = ((px - ax) * (cy - ay) - (cx - ax) * (py - ay)) / det
                l2 = ((bx - ax) * (py - ay) - (px - ax) * (by - ay)) / det
                l0 = 1.0 - l1 - l2
                if l0 * abs(det) >= tol and l1 * abs(det) >= tol and l2 * abs(det) >= tol:
                    face_id[i, j] = f
                    bary[i, j, 0] = l0
                    bary[i, j, 1] = l1
                    bary[i, j, 2] = l2


def _rasterise(mesh: TriMesh, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(size, size) face index (-1: none) and (size, size, 3) barycentrics of each texel centre."""
    uv_px = np.ascontiguousarray(mesh.uvs * size)
    face_id = np.full((size, size), -1, np.int64)
    bary = np.zeros((size, size, 3))
    _rasterise_kernel(uv_px, mesh.faces, size, size, face_id, bary)
    return face_id, bary


def _face_jacobians(mesh: TriMesh, size: int) -> np.ndarray:
    """(F, 3, 2) Jacobian d(position)/d(texel u, texel v) of each triangle, mm per texel."""
    v = mesh.vertices[mesh.faces]  # (F, 3, 3)
    t = mesh.uvs[mesh.faces] * size  # (F, 3, 2), texel units
    dp = np.stack([v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]], axis=-1)  # (F, 3, 2)
    dt = np.stack([t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]], axis=-1)  # (F, 2, 2)
    det = dt[:, 0, 0] * dt[:, 1, 1] - dt[:, 0, 1] * dt[:, 1, 0]
    safe = np.where(det != 0.0, det, 1.0)
    inv = np.empty_like(dt)
    inv[:, 0, 0] = dt[:, 1, 1] / safe
    inv[:, 1, 1] = dt[:, 0, 0] / safe
    inv[:, 0, 1] = -dt[:, 0, 1] / safe
    inv[:, 1, 0] = -dt[:, 1, 0] / safe
    jac = dp @ inv  # dP = J dT  =>  J = dP dT^-1
    jac[det == 0.0] = np.nan
    return jac


def stretch_map(mesh: TriMesh, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Millimetres per texel along u and v, per texel, from the mesh (d'Eon & Luebke 2007 §14.5.2).

    For each triangle the Jacobian ``J`` of the map from texel coordinates to
    3D (``dP = J dT``, from its edge vectors in 3D and in uv) gives
    ``|dP/du|`` and ``|dP/dv|``, the lengths in mm of one texel step along u
    (columns) and v (rows); the triangles are rasterised at texel centres.

    Parameters
    ----------
    mesh : TriMesh
        With per-vertex uvs in [0, 1] (glTF convention: v down, row 0 at the top).
    size : int
        Texture size (square, ``size x size``).

    Returns
    -------
    stretch : (size, size, 2) ndarray, mm per texel
        ``[..., 0]`` along u (a step in column), ``[..., 1]`` along v (a step
        in row); 0 where no triangle covers the texel.
    covered : (size, size) bool ndarray
        Texel centres inside a (non-degenerate) uv triangle.

    Raises
    ------
    InputError
        ``size < 1``.
    GeometryError
        The mesh has no uvs, or no triangle covers any texel.
    """
    if not isinstance(mesh, TriMesh):
        raise InputError(f"mesh must be a TriMesh, got {type(mesh).__name__}")
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 1:
        raise InputError(f"size must be an integer >= 1, got {size!r}")
    if mesh.uvs is None:
        raise GeometryError(f"mesh {mesh.name!r} has no uvs: a stretch map needs a uv parameterisation")
    if not np.all(np.isfinite(mesh.uvs)):
        raise GeometryError(f"mesh {mesh.name!r} has non-finite uvs")
    face_id, _ = _rasterise(mesh, int(size))
    covered = face_id >= 0
    if not np.any(covered):
        raise GeometryError(f"mesh {mesh.name!r}: no uv triangle covers a texel centre at size {size}")
    jac = _face_jacobians(mesh, int(size))
    lengths = np.linalg.norm(jac, axis=1)  # (F, 2): |dP/du|, |dP/dv|
    stretch = np.zeros((size, size, 2))
    stretch[covered] = lengths[face_id[covered]]
    return stretch, covered


# ----------------------------------------------------------------------------
# texture-space diffusion
# ----------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _tap_constants(sigma, truncate, radius, q, step):
    """Per texel of one pass: the kernel radius ``ceil(truncate sigma)`` and the constants of the weights' recurrence.

    ``g_d = exp(-d^2 / (2 sigma^2))`` comes from ``g_{d+1} = g_d q_d``,
    ``q_{d+1} = q_d step`` with ``q_0 = exp(-1 / (2 sigma^2))`` and
    ``step = exp(-1 / sigma^2)``.
    """
    h, w = sigma.shape
    for i in range(h):
        for j in range(w):
            s = sigma[i, j]
            r = int(math.ceil(truncate * s)) if s > 0.0 else 0
            radius[i, j] = r
            if r > 0:
                inv2s2 = 0.5 / (s * s)
                q[i, j] = math.exp(-inv2s2)
                step[i, j] = math.exp(-2.0 * inv2s2)
            else:
                q[i, j] = 0.0
                step[i, j] = 0.0


@numba.njit(cache=True, nogil=True, parallel=True)
def _blur_rows_t_kernel(src, radius, q_tab, step_tab, out_t, weights_k, acc):
    """1-D Gaussian blur along axis 1 of 4-channel rows with a per-output-texel width, written transposed.

    ``out_t[j, i, c] = sum_d g_d src[i, j + d, c] / sum_d g_d`` with the
    weights of :func:`_tap_constants` (``|d| <= radius[i, j]``), taps outside
    the row dropped from the sum but kept in the normalisation (the
    normalisation by blurred coverage makes the border handling
    irrelevant); per distance the left tap is added before the right one.
    With ``weights_k`` non-empty (the pass that completes a Gaussian) the
    normalised convolution is accumulated as well, in the transposed
    (original) layout: ``acc[j, i, c] += w_k[j, i, c] out[c] / out[3]`` where
    the blurred coverage ``out[3] > 1e-300``.
    """
    h, w, _ = src.shape
    do_acc = weights_k.shape[0] > 0
    for i in numba.prange(h):
        for j in range(w):
            r = radius[i, j]
            a0 = src[i, j, 0]
            a1 = src[i, j, 1]
            a2 = src[i, j, 2]
            a3 = src[i, j, 3]
            total = 1.0
            if r > 0:
                g = 1.0
                q = q_tab[i, j]
                step = step_tab[i, j]
                both = min(r, j, w - 1 - j)
                for d in range(1, both + 1):
                    g *= q
                    q *= step
                    a0 += g * src[i, j - d, 0]
                    a1 += g * src[i, j - d, 1]
                    a2 += g * src[i, j - d, 2]
                    a3 += g * src[i, j - d, 3]
                    a0 += g * src[i, j + d, 0]
                    a1 += g * src[i, j + d, 1]
                    a2 += g * src[i, j + d, 2]
                    a3 += g * src[i, j + d, 3]
                    total += 2.0 * g
                for d in range(both + 1, r + 1):
                    g *= q
                    q *= step
                    if j - d >= 0:
                        a0 += g * src[i, j - d, 0]
                        a1 += g * src[i, j - d, 1]
                        a2 += g * src[i, j - d, 2]
                        a3 += g * src[i, j - d, 3]
                    if j + d < w:
                        a0 += g * src[i, j + d, 0]
                        a1 += g * src[i, j + d, 1]
                        a2 += g * src[i, j + d, 2]
                        a3 += g * src[i, j + d, 3]
                    total += 2.0 * g
            o0 = a0 / total
            o1 = a1 / total
            o2 = a2 / total
            o3 = a3 / total
            out_t[j, i, 0] = o0
            out_t[j, i, 1] = o1
            out_t[j, i, 2] = o2
            out_t[j, i, 3] = o3
            if do_acc and o3 > 1e-300:
                acc[j, i, 0] += weights_k[j, i, 0] * o0 / o3
                acc[j, i, 1] += weights_k[j, i, 1] * o1 / o3
                acc[j, i, 2] += weights_k[j, i, 2] * o2 / o3


@numba.njit(cache=True, nogil=True, parallel=True)
def _downsample_kernel(src, out):
    """2x2 box average of ``(h, w, c)`` into ``(ceil(h/2), ceil(w/2), c)``; the last row / column repeated if odd.

    Coarse texel ``I`` covers fine texels ``2I, 2I + 1``: its centre lies at
    fine index ``2I + 0.5``, and the average adds a variance of 1/4 fine
    texel^2 along each axis (two taps at +-1/2).
    """
    h, w, nc = src.shape
    ho, wo, _ = out.shape
    for i in numba.prange(ho):
        i0 = 2 * i
        i1 = min(2 * i + 1, h - 1)
        for j in range(wo):
            j0 = 2 * j
            j1 = min(2 * j + 1, w - 1)
            for c in range(nc):
                out[i, j, c] = 0.25 * (src[i0, j0, c] + src[i0, j1, c] + src[i1, j0, c] + src[i1, j1, c])


@numba.njit(cache=True, nogil=True)
def _catmull_rom(t, w):
    """The four Catmull-Rom weights of taps -1, 0, 1, 2 at fraction ``t`` in [0, 1) (they sum to 1)."""
    t2 = t * t
    t3 = t2 * t
    w[0] = 0.5 * (-t3 + 2.0 * t2 - t)
    w[1] = 0.5 * (3.0 * t3 - 5.0 * t2 + 2.0)
    w[2] = 0.5 * (-3.0 * t3 + 4.0 * t2 + t)
    w[3] = 0.5 * (t3 - t2)


@numba.njit(cache=True, nogil=True, parallel=True)
def _upsample_accumulate_kernel(state, factor, weights_k, acc):
    """``acc += w_k * up(state[..., :3] / state[..., 3])``: a coarse level's normalised blur at every texel.

    ``state`` is a level ``factor = 2^L`` times coarser than ``acc``; fine
    texel ``i`` sits at coarse coordinate ``(i + 0.5) / factor - 0.5``
    (indices clamped to the grid). ``up`` is Catmull-Rom, clamped at 0
    (cubic: on a noisy irradiance with a hard shadow edge its 99th
    percentile error is 1.2e-4 where bilinear's is 6e-3). The ratio is 0
    where the blurred coverage is ``<= 1e-300`` (as at the finest level).
    At ``factor = 1`` this adds the ratio itself.
    """
    hc, wc, _ = state.shape
    h, w, _ = acc.shape
    ratio = np.zeros((hc, wc, 3))
    for i in numba.prange(hc):
        for j in range(wc):
            c3 = state[i, j, 3]
            if c3 > 1e-300:
                for c in range(3):
                    ratio[i, j, c] = state[i, j, c] / c3
    if factor == 1.0:
        for i in numba.prange(h):
            for j in range(w):
                for c in range(3):
                    acc[i, j, c] += weights_k[i, j, c] * ratio[i, j, c]
        return
    inv = 1.0 / factor
    xs = np.empty((w, 4), dtype=np.int64)  # per fine column: its four coarse columns and weights
    wx = np.empty((w, 4))
    for j in range(w):
        x = (j + 0.5) * inv - 0.5
        x0 = int(math.floor(x))
        _catmull_rom(x - x0, wx[j])
        for a in range(4):
            xs[j, a] = min(max(x0 - 1 + a, 0), wc - 1)
    for i in numba.prange(h):
        y = (i + 0.5) * inv - 0.5
        y0 = int(math.floor(y))
        wy = np.empty(4)
        _catmull_rom(y - y0, wy)
        ys = np.empty(4, dtype=np.int64)
        for a in range(4):
            ys[a] = min(max(y0 - 1 + a, 0), hc - 1)
        for j in range(w):
            for c in range(3):
                v = 0.0
                for a in range(4):
                    row = 0.0
                    for b in range(4):
                        row += wx[j, b] * ratio[ys[a], xs[j, b], c]
                    v += wy[a] * row
                acc[i, j, c] += weights_k[i, j, c] * max(v, 0.0)


def _pyramid_levels(variances, mpt, covered, coarse_sigma_texels, min_size: int = 16) -> list[int]:
    """The grid level of each incremental blur: 0 (the texture) or ``L`` (``2^L`` times coarser).

    Blur ``k`` acts on a state already blurred by ``v_{k-1}``; it runs at the
    coarsest level ``L`` where that blur's standard deviation is still
    ``>= coarse_sigma_texels`` of the level's texels (at the 90th percentile
    of the covered texels' size, the larger axis), so that the 2x2 averages
    down and the bilinear lookup back lose little of a signal that smooth.
    ``None`` keeps every blur on the texture. Levels never go below
    ``min_size`` texels a side.
    """
    if coarse_sigma_texels is None:
        return [0] * len(variances)
    t = float(coarse_sigma_texels)
    if not math.isfinite(t) or t <= 0.0:
        raise InputError(f"coarse_sigma_texels must be finite and > 0 (or None), got {coarse_sigma_texels!r}")
    ref = float(np.percentile(np.max(mpt[covered], axis=1), 90))
    max_level = 0
    while min(mpt.shape[:2]) / 2 ** (max_level + 1) >= min_size:
        max_level += 1
    levels, prev = [], 0.0
    for v in variances:
        smooth_texels = math.sqrt(prev) / ref
        lv = 0
        while lv < max_level and smooth_texels / 2 ** (lv + 1) >= t:
            lv += 1
        levels.append(lv)
        prev = float(v)
    return levels


def _fill_uncovered(values: np.ndarray, covered: np.ndarray) -> np.ndarray:
    """Copy each uncovered texel's value from its nearest covered texel (EDT)."""
    if np.all(covered):
        return values
    _, (ii, jj) = ndimage.distance_transform_edt(~covered, return_indices=True)
    return values[ii, jj]


def diffuse_texture(
    irradiance_tex,
    weights_tex,
    mm_per_texel,
    coverage,
    *,
    variances_mm2=DEFAULT_VARIANCES_MM2,
    truncate: float = _DEFAULT_TRUNCATE,
    coarse_sigma_texels: float | None = COARSE_SIGMA_TEXELS,
) -> np.ndarray:
    """Texture-space diffusion: ``M_tex = (1/pi) sum_k w_k (G_k * E)`` (d'Eon & Luebke 2007 §14.5).

    Parameters
    ----------
    irradiance_tex : (H, W, 3) array_like
        Fresnel-transmitted irradiance ``E_t`` per texel (finite, >= 0).
    weights_tex : (H, W, 3, K) array_like
        Sum-of-Gaussians weights per texel and channel (:func:`sog_weights`),
        finite, >= 0.
    mm_per_texel : (H, W) or (H, W, 2) array_like, mm
        Texel size in mm, isotropic, or along u (columns) and v (rows)
        (:func:`stretch_map`).  Must be finite and > 0 on covered texels;
        ignored elsewhere (uncovered texels take their nearest covered value).
    coverage : (H, W) array_like of bool or float in [0, 1]
        Texels on the surface (1), off it (0), or partially covered.
    variances_mm2 : (K,) array_like, keyword-only, mm^2
        The variances the weights were fitted for.
    truncate : float, keyword-only
        Kernel radius in standard deviations (default 4; > 0).

    Returns
    -------
    M_tex : (H, W, 3) ndarray, float64
        Subsurface exitance per pi (units of ``E_t``; ``L = Ft(eta, wo) M``);
        0 on uncovered texels.

    Raises
    ------
    InputError
        Shapes that disagree, negative or non-finite values, no covered texel.

    Notes
    -----
    The blurs are incremental (``G_{v_k} = G_{v_k - v_{k-1}} * G_{v_{k-1}}``),
    separable (rows, then columns) and spatially varying: at the output texel
    the width is ``sqrt(v_k - v_{k-1}) / (mm per texel)`` along each axis.
    Each blur is applied to ``E c`` and to ``c`` together and the weighted
    sum uses their ratio (normalised convolution), so a uniform irradiance
    stays uniform up to the chart's edge.  Cost ~ ``sum_k 2 truncate
    sqrt(v_k - v_{k-1}) / (mm per texel)`` taps per texel and pass over 4
    channels: ~750 at 0.25 mm per texel for the default variances.

    Examples
    --------
    >>> w = np.broadcast_to(fit_sum_of_gaussians(0.4, 1.0).weights, (32, 32, 3, 10))
    >>> m = diffuse_texture(np.ones((32, 32, 3)), w, np.full((32, 32), 0.5), np.ones((32, 32)))
    >>> bool(np.allclose(m, 0.4 / np.pi))
    True
    """
    e = _as_float_array(irradiance_tex, "irradiance_tex")
    if e.ndim != 3 or e.shape[2] != 3:
        raise InputError(f"irradiance_tex must have shape (H, W, 3), got {e.shape}")
    return TextureDiffusion(weights_tex, mm_per_texel, coverage, variances_mm2=variances_mm2, truncate=truncate,
                            coarse_sigma_texels=coarse_sigma_texels, _shape=e.shape[:2])(e)


def _checked_inputs(weights_tex, mm_per_texel, coverage, variances_mm2, truncate, shape=None):
    """The checks of :func:`diffuse_texture` on everything but the irradiance; ``(wt, mpt filled, cov, v, trunc)``."""
    v = _check_variances(variances_mm2)
    wt = _as_float_array(weights_tex, "weights_tex")
    if shape is None:
        if wt.ndim != 4:
            raise InputError(f"weights_tex must have shape (H, W, 3, {v.size}), got {wt.shape}")
        shape = wt.shape[:2]
    h, w_px = shape
    if wt.shape != (h, w_px, 3, v.size):
        raise InputError(
            f"weights_tex must have shape ({h}, {w_px}, 3, {v.size}) (one weight per variance), got {wt.shape}"
        )
    if not np.all(np.isfinite(wt)) or np.any(wt < 0.0):
        raise InputError("weights_tex must be finite and >= 0")
    cov = _as_float_array(coverage, "coverage")
    if cov.shape != (h, w_px):
        raise InputError(f"coverage must have shape ({h}, {w_px}), got {cov.shape}")
    if not np.all(np.isfinite(cov)) or np.any(cov < 0.0) or np.any(cov > 1.0):
        raise InputError("coverage must lie in [0, 1]")
    covered = cov > 0.0
    if not np.any(covered):
        raise InputError("coverage is zero everywhere: no texel on the surface")
    mpt = _as_float_array(mm_per_texel, "mm_per_texel")
    if mpt.shape == (h, w_px):
        mpt = np.stack([mpt, mpt], axis=-1)
    if mpt.shape != (h, w_px, 2):
        raise InputError(f"mm_per_texel must have shape ({h}, {w_px}) or ({h}, {w_px}, 2), got {mpt.shape}")
    if not np.all(np.isfinite(mpt[covered])) or np.any(mpt[covered] <= 0.0):
        raise InputError("mm_per_texel must be finite and > 0 on covered texels")
    try:
        trunc = float(truncate)
    except (TypeError, ValueError):
        raise InputError(f"truncate must be a real number, got {truncate!r}") from None
    if not math.isfinite(trunc) or trunc <= 0.0:
        raise InputError(f"truncate must be finite and > 0, got {truncate!r}")
    return wt, _fill_uncovered(mpt, covered), cov, v, trunc


class TextureDiffusion:
    """:func:`diffuse_texture` with everything but the irradiance fixed: prepared once, applied per light.

    The checks, the fill of uncovered texels' widths, the per-pass kernel
    radii and recurrence constants and the per-variance weight planes are
    computed once; each call blurs one irradiance texture. The result equals
    :func:`diffuse_texture`'s bit for bit (the same kernels do the work).

    Parameters
    ----------
    weights_tex, mm_per_texel, coverage : as in :func:`diffuse_texture`
    variances_mm2, truncate : keyword-only, as in :func:`diffuse_texture`

    Examples
    --------
    >>> w = np.broadcast_to(fit_sum_of_gaussians(0.4, 1.0).weights, (32, 32, 3, 10))
    >>> td = TextureDiffusion(w, np.full((32, 32), 0.5), np.ones((32, 32)))
    >>> bool(np.allclose(td(np.ones((32, 32, 3))), 0.4 / np.pi))
    True
    """

    def __init__(self, weights_tex, mm_per_texel, coverage, *, variances_mm2=DEFAULT_VARIANCES_MM2,
                 truncate: float = _DEFAULT_TRUNCATE, coarse_sigma_texels: float | None = COARSE_SIGMA_TEXELS,
                 _shape=None):
        wt, mpt, cov, v, trunc = _checked_inputs(weights_tex, mm_per_texel, coverage, variances_mm2, truncate,
                                                 _shape)
        h, w_px = cov.shape
        self.shape = (h, w_px)
        self.coverage = cov
        self.uncovered = cov <= 0.0
        self.weights = np.ascontiguousarray(np.moveaxis(wt, 3, 0))  # (K, H, W, 3): one plane per Gaussian
        self.levels = _pyramid_levels(v, mpt, cov > 0.0, coarse_sigma_texels)
        mpt_level = {0: mpt}
        for lv in range(1, max(self.levels) + 1):  # mm per texel of the coarser grids (2x the finer average)
            finer = mpt_level[lv - 1]
            coarse = np.empty(((finer.shape[0] + 1) // 2, (finer.shape[1] + 1) // 2, 2))
            _downsample_kernel(finer, coarse)
            mpt_level[lv] = 2.0 * coarse
        self.passes = []  # per variance: (radius, q, step) along u, then along v (transposed), at its level
        prev = 0.0
        prev_level = 0
        for k in range(v.size):
            dv = v[k] - prev
            prev = v[k]
            sd = math.sqrt(dv)
            lv = self.levels[k]
            # the box averages down to this level already blurred by 1/4 texel^2 of each finer level
            box = sum(0.25 * 4.0 ** (m - lv) for m in range(prev_level, lv))
            prev_level = lv
            m_l = mpt_level[lv]
            inv_u = 1.0 / m_l[..., 0]  # texels per mm along u (columns)
            inv_v_t = np.ascontiguousarray((1.0 / m_l[..., 1]).T)  # along v (rows), transposed
            taps = []
            for inv in (inv_u, inv_v_t):
                sigma = sd * inv if box == 0.0 else np.sqrt(np.maximum(dv * inv * inv - box, 0.0))
                radius = np.empty(sigma.shape, dtype=np.int64)
                q = np.empty(sigma.shape)
                step = np.empty(sigma.shape)
                _tap_constants(sigma, trunc, radius, q, step)
                taps.append((radius, q, step))
            # a blur whose nearest tap weighs < 2^-60 of the centre's changes no float64 texel: skipped
            identity = coarse_sigma_texels is not None and all(float(t[1].max()) < 2.0 ** -60 for t in taps)
            self.passes.append(None if identity else tuple(taps))

    def __call__(self, irradiance_tex) -> np.ndarray:
        """``M_tex`` (H, W, 3) float64 of one irradiance texture (see :func:`diffuse_texture`)."""
        e = _as_float_array(irradiance_tex, "irradiance_tex")
        h, w_px = self.shape
        if e.shape != (h, w_px, 3):
            raise InputError(f"irradiance_tex must have shape ({h}, {w_px}, 3), got {e.shape}")
        if not np.all(np.isfinite(e)) or np.any(e < 0.0):
            raise InputError("irradiance_tex must be finite and >= 0")
        state = np.empty((h, w_px, 4))  # E c (RGB) and c, blurred incrementally
        state[..., :3] = e * self.coverage[..., None]
        state[..., 3] = self.coverage
        tmp_t = np.empty((w_px, h, 4))
        acc = np.zeros((h, w_px, 3))
        none = np.empty((0, 0, 0))
        level = 0
        for k, taps in enumerate(self.passes):
            if taps is None:  # an identity blur: accumulate the state as it is
                _upsample_accumulate_kernel(state, float(2 ** level), self.weights[k], acc)
                continue
            (ru, qu, su), (rv, qv, sv) = taps
            while level < self.levels[k]:  # the state is smooth enough for a grid twice as coarse
                coarse = np.empty(((state.shape[0] + 1) // 2, (state.shape[1] + 1) // 2, 4))
                _downsample_kernel(state, coarse)
                state = coarse
                tmp_t = np.empty((state.shape[1], state.shape[0], 4))
                level += 1
            _blur_rows_t_kernel(state, ru, qu, su, tmp_t, none, acc)  # along u, transposed out
            if level == 0:
                _blur_rows_t_kernel(tmp_t, rv, qv, sv, state, self.weights[k], acc)  # along v, back; accumulate
            else:
                _blur_rows_t_kernel(tmp_t, rv, qv, sv, state, none, acc)
                _upsample_accumulate_kernel(state, float(2 ** level), self.weights[k], acc)
        acc /= np.pi
        acc[self.uncovered] = 0.0
        return acc


def diffuse_texture_from_maps(
    irradiance_tex,
    rd_tex,
    translucency_tex,
    mm_per_texel,
    coverage,
    *,
    table: SoGTable | None = None,
    truncate: float = _DEFAULT_TRUNCATE,
) -> np.ndarray:
    """:func:`sog_weights` of the albedo / translucency maps, then :func:`diffuse_texture`.

    Parameters
    ----------
    irradiance_tex : (H, W, 3) array_like
    rd_tex : (H, W, 3) array_like
        Albedo ``Rd`` per texel, in (0, 1) on covered texels (uncovered
        texels are not used; any value is replaced).
    translucency_tex : (H, W, 3) array_like, mm
        ``1/sigma_tr`` per texel (> 0 on covered texels).
    mm_per_texel, coverage, truncate : as in :func:`diffuse_texture`
    table : SoGTable, keyword-only
        Default :func:`default_sog_table`.

    Returns
    -------
    M_tex : (H, W, 3) ndarray
    """
    cov = _as_float_array(coverage, "coverage")
    rd = _as_float_array(rd_tex, "rd_tex").copy()
    tr = _as_float_array(translucency_tex, "translucency_tex").copy()
    if rd.shape != tr.shape or rd.ndim != 3 or rd.shape[:2] != cov.shape:
        raise InputError(
            f"rd_tex {rd.shape} and translucency_tex {tr.shape} must both be (H, W, 3) with (H, W) = {cov.shape}"
        )
    off = ~(cov > 0.0)
    rd[off] = 0.5
    tr[off] = 1.0
    tab = default_sog_table() if table is None else table
    weights = sog_weights(rd, tr, table=tab)
    return diffuse_texture(
        irradiance_tex, weights, mm_per_texel, cov, variances_mm2=tab.variances_mm2, truncate=truncate
    )
