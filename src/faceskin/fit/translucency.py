"""Translucency ``1/sigma_tr`` from the contact-sensor profiles (PAPER.md §5; Weyrich et al. 2006 §8).

Per profile and RGB channel
---------------------------
The subsurface model's radial profile ``Rd(r)`` (by name, :mod:`faceskin.model.bssrdf`;
the paper's dipole by default, :func:`faceskin.model.dipole.radial_profile`) is fitted to the detector-fibre readings, in log space (the readings span
four to eight decades; the noise of an HDR reading is multiplicative):

    min  sum_i ( log m(r_i) - log v_i )^2,   m(r) = mean over the fibre core of Rd(r + x)

over ``(sigma_tr, alpha')``, and then ``sigma_t' = sigma_tr / sqrt(3 (1 - alpha'))``,
``sigma_s' = alpha' sigma_t'``, ``sigma_a = sigma_t' - sigma_s'`` (PAPER.md §1, §5:
``sigma_tr = sqrt(3 sigma_a (sigma_a + sigma_s'))``). The reading of a fibre
is the profile averaged across its core (diameter from the profile's
``metadata["fibre_core_mm"]``, 5-point Gauss-Legendre; 0 = a point); the
source fibre is treated as a point.

* The albedo is **not known** by default: both ``sigma_tr`` and ``alpha'``
  are fitted to the calibrated (absolute) profile, as in the paper, which
  measures ``sigma_s'`` and ``sigma_a``. With ``albedo={location: Rd (3,)}``
  (e.g. the fitted albedo map under the sensor) ``alpha' = Rd^-1(Rd)`` is
  fixed and only ``sigma_tr`` is fitted (a 1-D problem; the profile's
  absolute level is then not used to find the albedo).
* The optimiser is a dense log-spaced grid (``sigma_tr`` 0.05-20 mm^-1,
  ``1 - alpha'`` 1e-4-0.9) followed by a bounded trust-region polish from
  the best grid point (scipy ``least_squares``): the log-misfit has a long
  curved valley in ``(sigma_s', sigma_a)`` in which a local optimiser started
  elsewhere stops early.
* Readings below ``floor_relative`` (1e-4) times the channel's largest one are
  under the HDR imaging's noise floor and are not used (``n_below_floor``).
  A reading that is NaN / Inf / <= 0 while a farther fibre of the same
  channel is still above the floor is a **dead fibre**: skipped, its index
  reported in ``dead_fibres`` and a warning added to the result.

Over the face
-------------
The sites' ``1/sigma_tr`` are interpolated over the surfels by Shepard
inverse-distance weighting of the 3-D Euclidean distances,
``w_i = 1 / (d_i^2 + s^2)^(p/2)`` with ``p = 2`` and softening ``s = 2`` mm:
a convex combination (the map stays within the measured range), equal to a
site's value at the site up to the softening (0.05 % on the test capture),
smooth elsewhere. Geodesic distance would be more faithful across the nose;
the three sites are far apart compared with the face's curvature, so the
Euclidean distance is used. By default (``mirror=True``) every site is also
placed at its mirror image across the sagittal plane ``x = x_head`` of the
rig's head centre: the paper measures one cheek, and a face is nearly
symmetric.

The interpolation between three points is a model, not a measurement: its
error grows with the contrast between the sites (measured:
``docs/experiments.md``, "The translucency map").
"""

from __future__ import annotations

import warnings as _warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from faceskin.errors import InputError
from faceskin.io.capture_bundle import SensorProfile
from faceskin.model import bssrdf
from faceskin.model.fresnel import ETA_SKIN

__all__ = [
    "FLOOR_RELATIVE",
    "SiteFit",
    "TranslucencyResult",
    "estimate_translucency",
    "fit_site",
    "interpolate_translucency",
]

FLOOR_RELATIVE = 1e-4
"""Readings below this fraction of the channel's largest are under the noise floor."""
_GRID_SIGMA_TR = np.geomspace(0.05, 20.0, 121)
_GRID_ONE_MINUS_ALPHA = np.geomspace(1e-4, 0.9, 81)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)


@dataclass(eq=False)
class SiteFit:
    """The dipole fitted to one contact-sensor profile; arrays are per RGB channel.

    Attributes
    ----------
    location : str
    position, normal : (3,) float64 (mm; unit)
    sigma_tr : (3,) float64, mm^-1 (NaN where the channel failed)
    translucency : (3,) float64, mm (``1 / sigma_tr``)
    sigma_s_prime, sigma_a : (3,) float64, mm^-1
    alpha_prime : (3,) float64
    albedo_known : bool
        ``alpha'`` came from a given albedo rather than from the fit.
    residual : (3,) float64
        RMS of the log-residuals over the used fibres.
    n_used, n_below_floor : (3,) int64
    dead_fibres : tuple of int
        Indices of dead fibres (in any channel).
    success : (3,) bool
    """

    location: str
    position: np.ndarray
    normal: np.ndarray
    sigma_tr: np.ndarray
    translucency: np.ndarray
    sigma_s_prime: np.ndarray
    sigma_a: np.ndarray
    alpha_prime: np.ndarray
    albedo_known: bool
    residual: np.ndarray
    n_used: np.ndarray
    n_below_floor: np.ndarray
    dead_fibres: tuple
    success: np.ndarray


@dataclass(eq=False)
class TranslucencyResult:
    """Sensor fits and the dense translucency.

    Attributes
    ----------
    sites : list of SiteFit
    translucency : (N, 3) float64 or None
        ``1/sigma_tr`` (mm) at the given points (None if none were given).
    warnings : list of str
        Dead fibres, failed channels, sites left out.
    power, softening_mm, mirror : the interpolation's options
    n_dead_fibres : int (property)
        Dead fibres skipped, summed over the sites.
    """

    sites: list
    translucency: np.ndarray | None
    warnings: list = field(default_factory=list)
    power: float = 2.0
    softening_mm: float = 2.0
    mirror: bool = True

    @property
    def n_dead_fibres(self) -> int:
        return int(sum(len(s.dead_fibres) for s in self.sites))


def _core_profile(r: np.ndarray, core_mm: float, s: np.ndarray, a: np.ndarray, eta: float, model) -> np.ndarray:
    """(K, F) profile of ``model`` for K coefficient pairs at F fibres, averaged across the fibre core."""
    if core_mm > 0:
        rr = np.abs(r[:, None] + 0.5 * core_mm * _GL_X[None])  # (F, 5)
        prof = model.profile(rr[None], s[:, None, None], a[:, None, None], eta)
        return np.einsum("kfg,g->kf", prof, _GL_W / 2.0)
    return model.profile(r[None], s[:, None], a[:, None], eta)


def _coefficients(sigma_tr, one_minus_alpha):
    """(sigma_tr, 1 - alpha') -> (sigma_s', sigma_a): sigma_t' = sigma_tr / sqrt(3 (1 - alpha')) (PAPER.md §5)."""
    sigma_t_prime = sigma_tr / np.sqrt(3.0 * one_minus_alpha)
    sigma_a = one_minus_alpha * sigma_t_prime
    return sigma_t_prime - sigma_a, sigma_a


def _fit_channel(r, v, core_mm, eta, one_minus_alpha_known, model):
    """Grid + trust-region fit of one channel; returns (sigma_tr, 1 - alpha', rms log residual) or None."""
    log_v = np.log(v)
    known = one_minus_alpha_known is not None
    oma_grid = np.array([one_minus_alpha_known]) if known else _GRID_ONE_MINUS_ALPHA
    st, oma = np.meshgrid(_GRID_SIGMA_TR, oma_grid, indexing="ij")
    s, a = _coefficients(st.ravel(), oma.ravel())
    with np.errstate(divide="ignore"):
        lm = np.log(_core_profile(r, core_mm, s, a, eta, model))
    cost = np.sum((lm - log_v[None]) ** 2, axis=1)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    j = int(np.argmin(cost))
    if not np.isfinite(cost[j]):
        return None
    x0 = [np.log(st.ravel()[j])] + ([] if known else [np.log(oma.ravel()[j])])

    def residuals(x):
        s_tr = np.exp(x[0])
        o = one_minus_alpha_known if known else np.exp(x[1])
        ss, aa = _coefficients(np.array([s_tr]), np.array([o]))
        with np.errstate(divide="ignore"):
            return np.log(_core_profile(r, core_mm, ss, aa, eta, model)[0]) - log_v

    lo = [np.log(1e-3)] + ([] if known else [np.log(1e-6)])
    hi = [np.log(1e3)] + ([] if known else [np.log(0.999)])
    res = least_squares(residuals, np.clip(x0, np.add(lo, 1e-9), np.subtract(hi, 1e-9)), bounds=(lo, hi),
                        method="trf", xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=200)
    x = res.x if np.isfinite(res.cost) and 2 * res.cost <= cost[j] else np.array(x0)
    s_tr = float(np.exp(x[0]))
    o = float(one_minus_alpha_known) if known else float(np.exp(x[1]))
    rms = float(np.sqrt(np.mean(residuals(x) ** 2)))
    return s_tr, o, rms


def fit_site(
    profile: SensorProfile,
    *,
    eta: float = ETA_SKIN,
    albedo: np.ndarray | None = None,
    floor_relative: float = FLOOR_RELATIVE,
    core_mm: float | None = None,
    subsurface: str = "dipole",
) -> tuple[SiteFit, list[str]]:
    """Fit the subsurface model's profile to one contact-sensor profile, per RGB channel (PAPER.md §5).

    Parameters
    ----------
    profile : SensorProfile
    eta : float, keyword-only
    albedo : (3,) array_like, optional, keyword-only
        Known ``Rd`` under the sensor: fixes ``alpha'`` (module docstring).
    floor_relative : float, keyword-only
        Noise floor relative to the channel's largest reading (``FLOOR_RELATIVE``).
    core_mm : float, optional, keyword-only
        Detector-fibre core diameter; default ``profile.metadata["fibre_core_mm"]`` or 0.
    subsurface : str, keyword-only
        The model whose profile is fitted (:mod:`faceskin.model.bssrdf`;
        default the paper's dipole).

    Returns
    -------
    fit : SiteFit
    warnings : list of str
    """
    if not isinstance(profile, SensorProfile):
        raise InputError(f"fit_site needs a SensorProfile, got {type(profile).__name__}")
    where = f"sensor profile {profile.location!r}"
    model = bssrdf.get(subsurface)
    r = np.asarray(profile.distances_mm, dtype=np.float64)
    v = np.asarray(profile.values, dtype=np.float64)
    if r.ndim != 1 or v.shape != (r.size, 3):
        raise InputError(f"{where}: values must be ({r.size}, 3), got {v.shape}")
    if not (np.isfinite(r).all() and (r > 0).all()):
        raise InputError(f"{where}: fibre distances must be finite and > 0 mm")
    floor_relative = float(floor_relative)
    if not 0.0 <= floor_relative < 1.0:
        raise InputError(f"floor_relative must lie in [0, 1), got {floor_relative}")
    if core_mm is None:
        core_mm = float(profile.metadata.get("fibre_core_mm", 0.0)) if isinstance(profile.metadata, dict) else 0.0
    core_mm = float(core_mm)
    if not (np.isfinite(core_mm) and core_mm >= 0):
        raise InputError(f"{where}: fibre core diameter must be >= 0 mm, got {core_mm}")
    oma_known = None
    if albedo is not None:
        rd = np.asarray(albedo, dtype=np.float64).reshape(-1)
        if rd.shape != (3,) or not (np.isfinite(rd).all() and (rd > 0).all() and (rd < 1).all()):
            raise InputError(f"{where}: albedo must be 3 numbers in (0, 1), got {albedo!r}")
        oma_known = 1.0 - model.reduced_albedo_from_rd(rd, eta)

    out = {k: np.full(3, np.nan) for k in ("sigma_tr", "oma", "residual")}
    n_used = np.zeros(3, np.int64)
    n_below = np.zeros(3, np.int64)
    success = np.zeros(3, bool)
    dead: set[int] = set()
    msgs: list[str] = []
    for c in range(3):
        vc = v[:, c]
        good = np.isfinite(vc) & (vc > 0)
        if not good.any():
            msgs.append(f"{where}: channel {'RGB'[c]} has no positive reading; not fitted")
            continue
        floor = floor_relative * vc[good].max()
        above = good & (vc >= floor)
        last = int(np.flatnonzero(above).max())
        bad_inside = np.flatnonzero(~good[: last + 1])
        dead.update(int(i) for i in bad_inside)
        n_below[c] = int(np.count_nonzero(good & ~above))
        n_used[c] = int(np.count_nonzero(above))
        need = 2 if oma_known is not None else 3
        if n_used[c] < need:
            msgs.append(f"{where}: channel {'RGB'[c]} has {n_used[c]} usable fibres (need {need}); not fitted")
            continue
        fit = _fit_channel(r[above], vc[above], core_mm, float(eta), None if oma_known is None else oma_known[c],
                           model)
        if fit is None:
            msgs.append(f"{where}: channel {'RGB'[c]}: the {model.name} model cannot represent the profile; "
                        "not fitted")
            continue
        out["sigma_tr"][c], out["oma"][c], out["residual"][c] = fit
        success[c] = True
    if dead:
        msgs.insert(0, f"{where}: dead fibre(s) {sorted(dead)} (NaN / non-positive readings inside the measured "
                       "range) skipped")
    s, a = _coefficients(out["sigma_tr"], out["oma"])
    site = SiteFit(location=profile.location, position=np.asarray(profile.position, np.float64),
                   normal=np.asarray(profile.normal, np.float64), sigma_tr=out["sigma_tr"],
                   translucency=1.0 / out["sigma_tr"], sigma_s_prime=s, sigma_a=a, alpha_prime=1.0 - out["oma"],
                   albedo_known=oma_known is not None, residual=out["residual"], n_used=n_used,
                   n_below_floor=n_below, dead_fibres=tuple(sorted(dead)), success=success)
    return site, msgs


def interpolate_translucency(
    sites,
    points: np.ndarray,
    *,
    power: float = 2.0,
    softening_mm: float = 2.0,
    mirror: bool = True,
    head_center: np.ndarray | None = None,
) -> np.ndarray:
    """Shepard interpolation of the sites' ``1/sigma_tr`` over points (module docstring).

    Parameters
    ----------
    sites : list of SiteFit
        Channels that failed at a site are left out of that channel's interpolation.
    points : (N, 3) array_like, mm
    power : float, keyword-only
        Inverse-distance exponent ``p`` (2).
    softening_mm : float, keyword-only
        ``s`` in ``1 / (d^2 + s^2)^(p/2)`` (2 mm).
    mirror : bool, keyword-only
        Also use every site's mirror image across the plane ``x = head_center[0]`` (default True).
    head_center : (3,) array_like, optional, keyword-only
        Default the origin (the dome's head centre).

    Returns
    -------
    (N, 3) float64, mm

    Raises
    ------
    InputError
        No site has a fitted value for some channel.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or not np.isfinite(p).all():
        raise InputError(f"points must be a finite (N, 3) array, got shape {p.shape}")
    power, softening_mm = float(power), float(softening_mm)
    if not (power > 0 and np.isfinite(power)):
        raise InputError(f"power must be > 0, got {power}")
    if not (softening_mm >= 0 and np.isfinite(softening_mm)):
        raise InputError(f"softening_mm must be >= 0, got {softening_mm}")
    pos = [s.position for s in sites]
    val = [s.translucency for s in sites]
    if mirror:
        cx = 0.0 if head_center is None else float(np.asarray(head_center, dtype=np.float64).reshape(3)[0])
        pos += [np.array([2 * cx - q[0], q[1], q[2]]) for q in pos]
        val += val
    if not pos:
        raise InputError("no sensor site to interpolate the translucency from")
    pos = np.stack(pos)
    val = np.stack(val)  # (S, 3)
    d2 = np.sum((p[:, None, :] - pos[None]) ** 2, axis=2)  # (N, S)
    w = 1.0 / (d2 + softening_mm**2) ** (power / 2.0)
    out = np.empty((p.shape[0], 3))
    for c in range(3):
        ok = np.isfinite(val[:, c]) & (val[:, c] > 0)
        if not ok.any():
            raise InputError(f"no sensor site has a fitted translucency in channel {'RGB'[c]}")
        wc = w[:, ok]
        out[:, c] = (wc @ val[ok, c]) / wc.sum(axis=1)
    return out


def estimate_translucency(
    profiles,
    points: np.ndarray | None = None,
    *,
    eta: float = ETA_SKIN,
    albedo: dict | None = None,
    floor_relative: float = FLOOR_RELATIVE,
    power: float = 2.0,
    softening_mm: float = 2.0,
    mirror: bool = True,
    head_center: np.ndarray | None = None,
    warn: bool = False,
    subsurface: str = "dipole",
) -> TranslucencyResult:
    """Fit every contact-sensor profile and interpolate ``1/sigma_tr`` over the face (PAPER.md §5).

    Parameters
    ----------
    profiles : list of SensorProfile (e.g. ``capture.sensor``)
    points : (N, 3) array_like, optional
        Where to interpolate (e.g. the surfel positions); None: fits only.
    eta, floor_relative, subsurface : see :func:`fit_site`
    albedo : dict location -> (3,) Rd, optional
        Known albedo per site (fixes ``alpha'`` there).
    power, softening_mm, mirror, head_center : see :func:`interpolate_translucency`
    warn : bool
        Also issue the result's warnings as Python ``UserWarning`` (default
        False: they are in ``result.warnings``).

    Returns
    -------
    TranslucencyResult
    """
    profiles = list(profiles)
    if not profiles:
        raise InputError("no contact-sensor profile: the translucency cannot be measured")
    albedo = albedo or {}
    sites, msgs = [], []
    for prof in profiles:
        site, m = fit_site(prof, eta=eta, albedo=albedo.get(getattr(prof, "location", None)),
                           floor_relative=floor_relative, subsurface=subsurface)
        sites.append(site)
        msgs.extend(m)
    dense = None
    if points is not None:
        dense = interpolate_translucency(sites, points, power=power, softening_mm=softening_mm, mirror=mirror,
                                         head_center=head_center)
    if warn:
        for m in msgs:
            _warnings.warn(m, UserWarning, stacklevel=2)
    return TranslucencyResult(sites=sites, translucency=dense, warnings=msgs, power=power,
                              softening_mm=softening_mm, mirror=bool(mirror))
