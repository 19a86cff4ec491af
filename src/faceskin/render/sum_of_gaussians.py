"""Sum-of-Gaussians fits of a subsurface profile (d'Eon & Luebke 2007, §14.4): the dipole, or any model of :mod:`faceskin.model.bssrdf`.

Texture-space diffusion (:mod:`faceskin.render.diffusion`) approximates the
Jensen et al. 2001 dipole profile of every texel by a sum of Gaussians with
fixed variances ``v_k`` and per-texel weights ``w_k``,

    ``Rd(r) ~ sum_k w_k G_{v_k}(r)``,  ``G_v(r) = exp(-r^2 / 2v) / (2 pi v)``
    (unit integral over the plane),

so that the subsurface exitance becomes a weighted sum of Gaussian blurs of
the irradiance texture.  This module makes the weights:

* :func:`fit_sum_of_gaussians` -- non-negative least squares fit of the
  weights to the profile, ``min ∫ (Rd - sum w_k G_k)^2 r dr`` (scipy ``nnls``
  on r-weighted samples), then rescaled so that ``sum_k w_k = Rd_total``
  exactly (energy conservation, since each G_k has unit integral);
* :class:`SoGTable` / :func:`build_sog_table` / :func:`default_sog_table` --
  the fits precomputed on a grid of the model's maps (``Rd``,
  ``log(1/sigma_tr)``), stored as energy fractions ``w_k / Rd``;
  :func:`sog_weights` interpolates them bilinearly per texel and channel and
  multiplies by the texel's ``Rd`` (so the total is exact at every texel);
* :func:`gaussian_profile` -- the fitted profile ``sum_k w_k G_{v_k}(r)``.

Variances
---------
``DEFAULT_VARIANCES_MM2`` = 10 variances log-spaced from 2.5e-4 to 40 mm^2
(ratio 3.79, widths 0.016-6.3 mm).  The dipole's near peak has width
``zr = 1/sigma_t'``, 0.01-0.3 mm for Rd in [0.05, 0.9] and 1/sigma_tr in
[0.25, 4] mm, and its tail decays like ``exp(-sigma_tr r)``, reaching
~15 mm at 1/sigma_tr = 4 mm: the smallest width resolves the peak of bright,
thin skin, the largest the red tail, and widths in steps of ~2 keep the fit
error near 1 % in the skin range.  Gaussians narrower than a texel cost
nothing (identity blur).  The fit errors over the default table's grid, and
the variance sets tried before these (measured: ``docs/experiments.md``,
"The sum-of-Gaussians fit").

References
----------
.. [1] E. d'Eon, D. Luebke, "Advanced Techniques for Realistic Real-Time Skin
   Rendering", GPU Gems 3, ch. 14, 2007 (sum-of-Gaussians diffusion profiles).
.. [2] H. W. Jensen, S. R. Marschner, M. Levoy, P. Hanrahan, "A Practical
   Model for Subsurface Light Transport", SIGGRAPH 2001, Eqs. 4-5.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from faceskin.errors import InputError
from faceskin.model import bssrdf
from faceskin.model.checks import as_real, broadcast, open_unit, positive
from faceskin.model.fresnel import ETA_SKIN, A

__all__ = [
    "DEFAULT_VARIANCES_MM2",
    "GaussianFit",
    "SoGTable",
    "build_sog_table",
    "check_variances",
    "default_sog_table",
    "fit_sum_of_gaussians",
    "gaussian_profile",
    "sog_weights",
]

DEFAULT_VARIANCES_MM2 = np.geomspace(2.5e-4, 40.0, 10)
"""The fixed Gaussian variances (mm^2) of the sum-of-Gaussians fit (module docstring)."""


# ----------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------
def check_variances(variances_mm2) -> np.ndarray:
    """``variances_mm2`` as a non-empty 1-D float64 array, finite, > 0 and strictly increasing (mm^2); else InputError."""
    v = as_real(variances_mm2, "variances_mm2")
    if v.ndim != 1 or v.size < 1:
        raise InputError(f"variances_mm2 must be a non-empty 1-D array (mm^2), got shape {v.shape}")
    positive(v, "variances_mm2")
    if np.any(np.diff(v) <= 0.0):
        raise InputError("variances_mm2 must be strictly increasing (mm^2)")
    return v


def _check_rd_translucency(rd, translucency_mm) -> tuple[np.ndarray, np.ndarray]:
    r = open_unit(rd, "rd")
    t = positive(translucency_mm, "translucency_mm")
    r, t = broadcast(rd=r, translucency_mm=t)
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
    r = as_real(r_mm, "r_mm").ravel()
    v = check_variances(variances_mm2)
    w = as_real(weights, "weights")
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


def _fit_one(rd: float, translucency: float, v: np.ndarray, eta: float, n_samples: int, model):
    """NNLS fit of one profile of ``model`` (a :class:`faceskin.model.bssrdf.SubsurfaceModel`).

    Returns (weights, rel_l2, misplaced energy, rescale).
    """
    s, a = model.coefficients_from_rd_translucency(rd, translucency, eta)
    s, a = float(s), float(a)
    zr = 1.0 / (s + a)
    zv = zr * (1.0 + (4.0 / 3.0) * float(A(eta)))
    # log-spaced radii: ∫ f r dr = ∫ f r^2 du with r = e^u; rectangle rule in u
    r_min = 0.01 * min(zr, math.sqrt(v[0]))
    r_max = 15.0 * translucency + 10.0 * zv + 4.0 * math.sqrt(v[-1])
    u = np.linspace(math.log(r_min), math.log(r_max), n_samples)
    r = np.exp(u)
    q = r * r * (u[1] - u[0])  # quadrature weights of r dr
    prof = model.profile(r, s, a, eta)
    # A profile with a single-scattering core (~1/r near 0) is fitted in r^2 dr, else the core's divergent
    # share of the r dr norm sets every weight (energy misplaced: 4.3 % against 8.8 % at Rd 0.25,
    # 1/sigma_tr 0.65 mm); the dipole keeps r dr.
    fit_q = q if model.name == "dipole" else q * r
    sq = np.sqrt(fit_q)
    g = np.exp(-(r[:, None] ** 2) / (2.0 * v)) / (2.0 * np.pi * v)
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
    model: str = "dipole",
) -> GaussianFit:
    """Fit ``Rd(r) ~ sum_k w_k G_{v_k}(r)`` with fixed variances (d'Eon & Luebke 2007 §14.4.2).

    Parameters
    ----------
    rd : float or array_like
        Total diffuse reflectance (the albedo map's value), in (0, 1); with
        ``eta`` it fixes ``alpha' = Rd^-1(rd)`` (Jensen et al. 2001 Eq. 5).
    translucency_mm : float or array_like, broadcast, mm
        ``1 / sigma_tr`` (> 0).  ``(rd, translucency)`` determine
        ``(sigma_s', sigma_a)`` (the ``model``'s ``coefficients_from_rd_translucency``).
    variances_mm2 : (K,) array_like, keyword-only, mm^2
        Strictly increasing Gaussian variances (default
        :data:`DEFAULT_VARIANCES_MM2`).
    eta : float, keyword-only
        ``n_skin / n_air``.
    n_samples : int, keyword-only
        Log-spaced radii of the least-squares fit (>= 2 K).
    model : str, keyword-only
        The subsurface model whose profile is fitted, by name
        (:func:`faceskin.model.bssrdf.names`; default the paper's ``"dipole"``):
        it also turns ``(rd, translucency)`` into coefficients.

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
    v = check_variances(variances_mm2)
    n = int(n_samples)
    if n < 2 * v.size:
        raise InputError(f"n_samples must be >= 2 x the number of variances ({2 * v.size}), got {n_samples!r}")
    e = float(eta)
    m = bssrdf.get(model)
    shape = r.shape
    w = np.empty(shape + (v.size,))
    l2 = np.empty(shape)
    mis = np.empty(shape)
    res = np.empty(shape)
    for idx in np.ndindex(shape):
        w[idx], l2[idx], mis[idx], res[idx] = _fit_one(float(r[idx]), float(t[idx]), v, e, n, m)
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
    model : str
        The subsurface model fitted (:mod:`faceskin.model.bssrdf`).
    """

    rd: np.ndarray
    log_translucency: np.ndarray
    fractions: np.ndarray
    variances_mm2: np.ndarray
    rel_l2: np.ndarray
    misplaced_energy: np.ndarray
    energy_rescale: np.ndarray
    eta: float
    model: str = "dipole"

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
    model: str = "dipole",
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
    variances_mm2, eta, n_samples, model : as in :func:`fit_sum_of_gaussians`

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
        rd_axis[:, None], np.exp(lt_axis)[None, :], variances_mm2=variances_mm2, eta=eta, n_samples=n_samples,
        model=model,
    )
    fractions = fit.weights / rd_axis[:, None, None]
    return SoGTable(
        rd_axis, lt_axis, fractions, fit.variances_mm2, fit.rel_l2, fit.misplaced_energy,
        fit.energy_rescale, float(eta), model,
    )


@functools.lru_cache(maxsize=8)
def default_sog_table(eta: float = ETA_SKIN, model: str = "dipole") -> SoGTable:
    """The default table (:func:`build_sog_table` defaults) of ``model``, computed once per ``eta`` (~1 s)."""
    return build_sog_table(eta=eta, model=model)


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
