"""The dipole diffusion model of subsurface scattering (Jensen et al. 2001).

Everything the rest of faceskin needs about the dipole (PAPER.md §1, §3, §5;
ARCHITECTURE.md "The model"):

* :func:`radial_profile` -- the diffuse reflectance profile ``Rd(r)`` (mm^-2)
  for a point source, Jensen et al. 2001 Eq. 4 with the dipole of §2.4;
* :func:`total_diffuse_reflectance` -- its integral over the plane, the
  closed form ``Rd(alpha')`` (Jensen et al. 2001 Eq. 5, PAPER.md §3);
* :func:`reduced_albedo_from_rd` -- the inverse ``alpha'(Rd)``;
* :func:`coefficients_from_rd_translucency` /
  :func:`rd_translucency_from_coefficients` / :func:`sigma_tr` -- the
  conversions between the model's maps (``Rd``, ``1/sigma_tr``) and the
  scattering coefficients (``sigma_s'``, ``sigma_a``);
* :func:`fit_profile` -- the least-squares fit of ``(sigma_s', sigma_a)`` to a
  contact-sensor profile (Weyrich et al. 2006 §8, PAPER.md §5).

Symbols follow pbrt's ``bssrdf.cpp``: ``sigma_s_prime`` (sigma_s'),
``sigma_t_prime = sigma_a + sigma_s'``, ``alpha_prime = sigma_s' / sigma_t'``,
``sigma_tr = sqrt(3 sigma_a sigma_t')``, ``zr = 1 / sigma_t'`` (depth of the
real source), ``zv = zr (1 + 4 A / 3)`` (height of the virtual source).
Lengths are millimetres, coefficients mm^-1.  ``eta`` (default 1.3) enters
only through ``A`` (:func:`faceskin.model.fresnel.A`).

References
----------
.. [1] H. W. Jensen, S. R. Marschner, M. Levoy, P. Hanrahan, "A Practical
   Model for Subsurface Light Transport", SIGGRAPH 2001.
.. [2] T. Weyrich et al., "Analysis of Human Faces using a Measurement-Based
   Skin Reflectance Model", SIGGRAPH 2006, §6 and §8.
"""

from __future__ import annotations

import math

from dataclasses import dataclass

import numba
import numpy as np
from scipy.optimize import least_squares

from faceskin.errors import InputError
from faceskin.model.checks import as_real, broadcast
from faceskin.model.fresnel import ETA_SKIN, A, check_eta

__all__ = [
    "ProfileFit",
    "check_alpha_prime",
    "check_coefficients",
    "check_distances",
    "check_translucency",
    "coefficients_from_alpha_translucency",
    "coefficients_from_rd_translucency",
    "fit_profile",
    "radial_profile",
    "rd_profile_r2",
    "rd_profile_scalar",
    "rd_translucency_from_coefficients",
    "reduced_albedo",
    "reduced_albedo_from_rd",
    "sigma_tr",
    "total_diffuse_reflectance",
]

_SQRT3 = float(np.sqrt(3.0))


# ----------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------
def check_coefficients(sigma_s_prime, sigma_a) -> tuple[np.ndarray, np.ndarray]:
    """Validate coefficients (mm^-1): finite, non-negative, broadcastable, not both zero; float64 arrays out."""
    s = as_real(sigma_s_prime, "sigma_s_prime")
    a = as_real(sigma_a, "sigma_a")
    for name, v in (("sigma_s_prime", s), ("sigma_a", a)):
        if not np.all(np.isfinite(v)) or np.any(v < 0.0):
            raise InputError(f"{name} must be finite and >= 0 (mm^-1)")
    s, a = broadcast(sigma_s_prime=s, sigma_a=a)
    if np.any(s + a <= 0.0):
        raise InputError("sigma_s_prime + sigma_a must be > 0 (the medium has no extinction)")
    return s, a


def check_alpha_prime(alpha_prime) -> np.ndarray:
    """The reduced albedo as a float64 array in [0, 1]; InputError otherwise (NaN included)."""
    ap = as_real(alpha_prime, "alpha_prime")
    if np.any(np.isnan(ap)) or np.any(ap < 0.0) or np.any(ap > 1.0):
        raise InputError("alpha_prime (reduced albedo) must lie in [0, 1] and not be NaN")
    return ap


def check_distances(r_mm) -> np.ndarray:
    """Distances from the point of incidence as a float64 array, finite and >= 0 (mm); InputError otherwise."""
    r = as_real(r_mm, "r_mm")
    if not np.all(np.isfinite(r)) or np.any(r < 0.0):
        raise InputError("r_mm must be finite and >= 0 (distance in mm)")
    return r


def check_translucency(translucency_mm) -> np.ndarray:
    """The translucency ``1/sigma_tr`` as a float64 array, finite and > 0 (mm); InputError otherwise."""
    t = as_real(translucency_mm, "translucency_mm")
    if not np.all(np.isfinite(t)) or np.any(t <= 0.0):
        raise InputError("translucency_mm (1/sigma_tr) must be finite and > 0 (mm)")
    return t


# ----------------------------------------------------------------------------
# closed forms
# ----------------------------------------------------------------------------
def sigma_tr(sigma_s_prime, sigma_a) -> np.ndarray:
    """Effective transport coefficient ``sigma_tr = sqrt(3 sigma_a (sigma_a + sigma_s'))``.

    Jensen et al. 2001 §2.4; PAPER.md §5.  Translucency is ``1 / sigma_tr``.

    Parameters
    ----------
    sigma_s_prime, sigma_a : float or ndarray, broadcast, mm^-1
        Reduced scattering and absorption coefficients (finite, >= 0).

    Returns
    -------
    sigma_tr : ndarray, float64, mm^-1
    """
    s, a = check_coefficients(sigma_s_prime, sigma_a)
    return np.sqrt(3.0 * a * (a + s))


def reduced_albedo(sigma_s_prime, sigma_a) -> np.ndarray:
    """Reduced albedo ``alpha' = sigma_s' / (sigma_s' + sigma_a)`` (Jensen et al. 2001 §2.4).

    Parameters
    ----------
    sigma_s_prime, sigma_a : float or ndarray, broadcast, mm^-1
        Finite, >= 0, not both zero.

    Returns
    -------
    alpha_prime : ndarray, float64, in [0, 1]
    """
    s, a = check_coefficients(sigma_s_prime, sigma_a)
    return s / (s + a)


def _total_rd(alpha_prime: np.ndarray, a_coef: np.ndarray) -> np.ndarray:
    """Closed-form Rd(alpha') kernel (Jensen et al. 2001 Eq. 5)."""
    s = np.sqrt(3.0 * (1.0 - alpha_prime))  # sigma_tr zr = sqrt(3 (1 - alpha'))
    return 0.5 * alpha_prime * (1.0 + np.exp(-(4.0 / 3.0) * a_coef * s)) * np.exp(-s)


def total_diffuse_reflectance(alpha_prime, eta=ETA_SKIN) -> np.ndarray:
    """Total diffuse reflectance of the dipole, ``Rd(alpha')`` in closed form.

    ``Rd = (alpha'/2) (1 + exp(-(4/3) A sqrt(3 (1 - alpha')))) exp(-sqrt(3 (1 - alpha')))``
    (Jensen et al. 2001 Eq. 5; PAPER.md §3), the integral of
    :func:`radial_profile` over the plane.  Strictly increasing from
    ``Rd(0) = 0`` to ``Rd(1) = 1``.

    Parameters
    ----------
    alpha_prime : float or ndarray
        Reduced albedo in [0, 1].
    eta : float or ndarray, broadcast
        ``n_skin / n_air`` (> 0), through ``A(eta)``.

    Returns
    -------
    rd : ndarray, float64, in [0, 1], dimensionless

    Raises
    ------
    InputError
        ``alpha_prime`` outside [0, 1] or NaN; bad ``eta``.

    Examples
    --------
    >>> round(float(total_diffuse_reflectance(0.5)), 6)
    0.074507
    """
    ap = check_alpha_prime(alpha_prime)
    return _total_rd(ap, A(eta))


# ----------------------------------------------------------------------------
# inverse: alpha'(Rd)
# ----------------------------------------------------------------------------
@numba.njit(cache=True, nogil=True)
def _rd_of_u(u: float, k: float) -> tuple[float, float]:
    """Rd and dRd/du in the variable ``u = sqrt(3) - sqrt(3 (1 - alpha'))`` (``k = 4 A / 3``).

    With ``s = sqrt(3) - u = sqrt(3 (1 - alpha'))`` (= ``sigma_tr zr``), Eq. 5 reads
    ``Rd = (alpha'/2) (1 + e^{-k s}) e^{-s}`` and ``alpha' = 1 - s^2/3 = u (2 sqrt(3) - u) / 3``,
    the last form free of cancellation as alpha' -> 0.
    """
    sqrt3 = np.sqrt(3.0)
    s = sqrt3 - u
    ap = u * (2.0 * sqrt3 - u) / 3.0
    e_s = np.exp(-s)
    e_ks = np.exp(-k * s)
    g = (1.0 + e_ks) * e_s
    dg_ds = -(k * e_ks + 1.0 + e_ks) * e_s
    dap_ds = -2.0 * s / 3.0
    return 0.5 * ap * g, -0.5 * (dap_ds * g + ap * dg_ds)  # du = -ds


@numba.njit(cache=True, nogil=True)
def _invert_rd_kernel(rd: np.ndarray, k: np.ndarray, out: np.ndarray) -> None:
    """alpha'(Rd) by safeguarded Newton iteration in ``u`` (flat arrays, ``k = 4 A / 3``).

    In ``u = sqrt(3) - sqrt(3 (1 - alpha'))`` on [0, sqrt(3)] the closed form is
    smooth and strictly increasing with a derivative bounded away from 0 at
    both ends (in alpha' it is infinite at alpha' = 1), and alpha' is
    recovered from u without cancellation near 0 and near 1.  A bracket
    [lo, hi] always holds the root; a Newton step leaving it is replaced by
    bisection.
    """
    sqrt3 = np.sqrt(3.0)
    for i in range(rd.size):
        target = rd[i]
        kk = k[i]
        if target <= 0.0:
            out[i] = 0.0
            continue
        if target >= 1.0:
            out[i] = 1.0
            continue
        # initial guess from the two ends of the curve, whichever fits better:
        # Rd ~ c0 alpha' ~ c0 (2/sqrt(3)) u near alpha' = 0 (c0 = dRd/dalpha' there),
        # Rd ~ 1 - (k + 2) s / 2 near alpha' = 1
        c0 = 0.5 * (1.0 + np.exp(-kk * sqrt3)) * np.exp(-sqrt3)
        u_dark = min(target / (c0 * 2.0 / sqrt3), sqrt3)
        u_bright = max(sqrt3 - 2.0 * (1.0 - target) / (kk + 2.0), 0.0)
        f_dark, _ = _rd_of_u(u_dark, kk)
        f_bright, _ = _rd_of_u(u_bright, kk)
        u = u_dark if abs(f_dark - target) < abs(f_bright - target) else u_bright
        lo = 0.0  # Rd(lo) <= target
        hi = sqrt3  # Rd(hi) >= target
        for _ in range(200):
            f, df = _rd_of_u(u, kk)
            f -= target
            if f == 0.0:
                break
            if f < 0.0:
                lo = u
            else:
                hi = u
            delta = f / df if df > 0.0 else np.inf
            if abs(delta) <= 4e-16 * u:  # Newton step below ~2 ulp: converged
                u = min(max(u - delta, lo), hi)
                break
            u_new = u - delta
            if not (lo < u_new < hi):  # safeguard: bisect
                u_new = 0.5 * (lo + hi)
            u = u_new
            if hi - lo <= 4e-16 * hi:
                break
        out[i] = u * (2.0 * sqrt3 - u) / 3.0


def reduced_albedo_from_rd(rd, eta=ETA_SKIN) -> np.ndarray:
    """Invert the closed form: reduced albedo ``alpha'`` from total diffuse reflectance.

    The inverse of :func:`total_diffuse_reflectance` (Weyrich et al. 2006 §6,
    ARCHITECTURE.md "Rd -> alpha' by inverting the closed form").

    Parameters
    ----------
    rd : float or ndarray
        Total diffuse reflectance, in the attainable range ``[0, Rd(1)] = [0, 1]``.
    eta : float or ndarray, broadcast against ``rd``
        ``n_skin / n_air`` (> 0).

    Returns
    -------
    alpha_prime : ndarray, float64, broadcast shape, in [0, 1]
        ``total_diffuse_reflectance(alpha_prime, eta)`` reproduces ``rd`` to
        rounding (~1e-16); ``alpha'`` itself is exact to ~1e-15.

    Raises
    ------
    InputError
        ``rd`` NaN or outside [0, 1] (clip first if a noisy estimate may
        overshoot); bad ``eta``.

    Notes
    -----
    Solved per element by safeguarded Newton iterations (numba kernel) in
    ``u = sqrt(3) - sqrt(3 (1 - alpha'))``, in which Eq. 5 has a derivative
    bounded away from 0 on the whole range and alpha' keeps full relative
    precision near 0 and full absolute precision near 1.

    Examples
    --------
    >>> round(float(reduced_albedo_from_rd(0.07450687591693184)), 12)
    0.5
    """
    r = as_real(rd, "rd")
    e = check_eta(eta)
    if np.any(np.isnan(r)):
        raise InputError("rd contains NaN; the attainable range of Rd is [0, Rd(1)] = [0, 1]")
    if np.any(r < 0.0) or np.any(r > 1.0):
        raise InputError(
            f"rd must lie in the attainable range [0, Rd(1)] = [0, 1]; got values in "
            f"[{np.nanmin(r):.6g}, {np.nanmax(r):.6g}]"
        )
    k = (4.0 / 3.0) * A(e)
    r, k = np.broadcast_arrays(r, k)
    r_flat = np.ascontiguousarray(r, dtype=np.float64).ravel()
    k_flat = np.ascontiguousarray(k, dtype=np.float64).ravel()
    out = np.empty_like(r_flat)
    _invert_rd_kernel(r_flat, k_flat, out)
    return out.reshape(r.shape)


# ----------------------------------------------------------------------------
# conversions between the model's maps and the coefficients
# ----------------------------------------------------------------------------
def coefficients_from_rd_translucency(rd, translucency_mm, eta=ETA_SKIN) -> tuple[np.ndarray, np.ndarray]:
    """Scattering coefficients from the model's maps: ``(Rd, 1/sigma_tr) -> (sigma_s', sigma_a)``.

    ARCHITECTURE.md "The model" and PAPER.md §1/§6:
    ``alpha' = Rd^-1(rd)``, ``sigma_t' = sigma_tr / sqrt(3 (1 - alpha'))``,
    ``sigma_s' = alpha' sigma_t'``, ``sigma_a = sigma_t' - sigma_s'``.

    Parameters
    ----------
    rd : float or ndarray
        Total diffuse reflectance (albedo), in [0, 1).
    translucency_mm : float or ndarray, broadcast, mm
        ``1 / sigma_tr``, finite and > 0.
    eta : float or ndarray, broadcast
        ``n_skin / n_air`` (> 0).

    Returns
    -------
    sigma_s_prime, sigma_a : ndarray, float64, broadcast shape, mm^-1

    Raises
    ------
    InputError
        ``rd`` outside [0, 1] or NaN; ``rd == 1`` (no absorption: ``sigma_tr``
        would be 0 and ``sigma_s'`` undetermined); translucency not finite
        and > 0.
    """
    check_translucency(translucency_mm)  # before the inversion, as the docstring orders the errors
    return coefficients_from_alpha_translucency(reduced_albedo_from_rd(rd, eta), translucency_mm)


def coefficients_from_alpha_translucency(alpha_prime, translucency_mm) -> tuple[np.ndarray, np.ndarray]:
    """``(alpha', 1/sigma_tr) -> (sigma_s', sigma_a)`` mm^-1, the relations of every subsurface model's maps.

    ``sigma_t' = sigma_tr / sqrt(3 (1 - alpha'))``, ``sigma_s' = alpha' sigma_t'``,
    ``sigma_a = sigma_t' - sigma_s'`` (PAPER.md §5: the translucency map is
    ``1/sigma_tr`` of classical diffusion, whichever model maps ``Rd`` to
    ``alpha'``). InputError for ``alpha' = 1`` (no absorption: ``sigma_s'``
    undetermined) or a translucency not finite and > 0.
    """
    t = check_translucency(translucency_mm)
    alpha_prime = check_alpha_prime(alpha_prime)
    if np.any(alpha_prime >= 1.0):
        raise InputError(
            "rd at the model's largest value means no absorption (sigma_a = 0, infinite translucency): "
            "sigma_s' is undetermined; use a smaller rd"
        )
    alpha_prime, t = np.broadcast_arrays(alpha_prime, t)
    s_tr = 1.0 / t
    sigma_t_prime = s_tr / np.sqrt(3.0 * (1.0 - alpha_prime))  # sigma_tr = sigma_t' sqrt(3 (1 - alpha'))
    sigma_s_prime = alpha_prime * sigma_t_prime
    sigma_a = sigma_t_prime - sigma_s_prime
    return sigma_s_prime, sigma_a


def rd_translucency_from_coefficients(sigma_s_prime, sigma_a, eta=ETA_SKIN) -> tuple[np.ndarray, np.ndarray]:
    """The model's maps from scattering coefficients: ``(sigma_s', sigma_a) -> (Rd, 1/sigma_tr)``.

    ``alpha' = sigma_s' / (sigma_s' + sigma_a)``, ``Rd = Rd(alpha')`` (Eq. 5),
    ``1 / sigma_tr = 1 / sqrt(3 sigma_a (sigma_a + sigma_s'))`` (PAPER.md §5).

    Parameters
    ----------
    sigma_s_prime, sigma_a : float or ndarray, broadcast, mm^-1
        Finite, >= 0, not both zero.
    eta : float or ndarray, broadcast
        ``n_skin / n_air`` (> 0).

    Returns
    -------
    rd : ndarray, float64, in [0, 1]
    translucency_mm : ndarray, float64, mm (``inf`` where ``sigma_a == 0``)
    """
    s, a = check_coefficients(sigma_s_prime, sigma_a)
    alpha_prime = s / (s + a)
    rd = _total_rd(alpha_prime, A(eta))
    s_tr = np.sqrt(3.0 * a * (a + s))
    translucency = np.divide(1.0, s_tr, out=np.full_like(s_tr, np.inf), where=s_tr > 0.0)
    return rd, translucency


# ----------------------------------------------------------------------------
# the radial profile Rd(r)
# ----------------------------------------------------------------------------
def _profile(r: np.ndarray, s: np.ndarray, a: np.ndarray, a_coef: np.ndarray) -> np.ndarray:
    """Dipole Rd(r) of broadcast arrays: :func:`rd_profile_scalar` element by element."""
    r, s, a, a_coef = np.broadcast_arrays(*(np.asarray(x, dtype=np.float64) for x in (r, s, a, a_coef)))
    out = np.empty(r.shape)
    _profile_kernel(np.ascontiguousarray(r).ravel(), np.ascontiguousarray(s).ravel(), np.ascontiguousarray(a).ravel(),
                    np.ascontiguousarray(a_coef).ravel(), out.reshape(-1))
    return out


@numba.njit(cache=True, nogil=True)
def _profile_kernel(r, s, a, a_coef, out):  # pragma: no cover - numba kernel
    for i in range(r.size):
        out[i] = rd_profile_scalar(r[i], s[i], a[i], a_coef[i])


_INV_4PI = 1.0 / (4.0 * math.pi)


@numba.njit(cache=True, nogil=True)
def rd_profile_r2(r2: float, alpha_prime: float, sigma_tr: float, zr: float, zv: float) -> float:
    """Dipole ``Rd(r)`` in mm^-2 from the squared distance ``r2 = r^2`` (mm^2) and the dipole's constants.

    Jensen et al. 2001 Eq. 4 -- the one copy of the profile, called by every
    other form here and by the renderer's integrators:
    ``Rd(r) = alpha'/(4 pi) [zr (1 + sigma_tr d_r) e^{-sigma_tr d_r} / d_r^3
    + zv (1 + sigma_tr d_v) e^{-sigma_tr d_v} / d_v^3]``,
    ``d_r = sqrt(r^2 + zr^2)``, ``d_v = sqrt(r^2 + zv^2)``, ``zr = 1/sigma_t'``,
    ``zv = zr (1 + 4A/3)``. Finite at ``r = 0`` (``d_r = zr > 0``). No validation.
    """
    d_r = math.sqrt(r2 + zr * zr)
    d_v = math.sqrt(r2 + zv * zv)
    real = zr * (1.0 + sigma_tr * d_r) * math.exp(-sigma_tr * d_r) / (d_r * d_r * d_r)
    virtual = zv * (1.0 + sigma_tr * d_v) * math.exp(-sigma_tr * d_v) / (d_v * d_v * d_v)
    return alpha_prime * _INV_4PI * (real + virtual)


@numba.njit(cache=True, nogil=True)
def rd_profile_scalar(r: float, sigma_s_prime: float, sigma_a: float, a_coef: float) -> float:
    """Scalar dipole ``Rd(r)`` (mm^-2) for use inside other numba kernels.

    Same mathematics as :func:`radial_profile` (through :func:`rd_profile_r2`);
    ``a_coef`` is ``A(eta)`` (:func:`faceskin.model.fresnel.A`), precomputed
    by the caller. No validation: the caller guarantees non-negative
    coefficients, not both 0.
    """
    sigma_t_prime = sigma_a + sigma_s_prime
    zr = 1.0 / sigma_t_prime
    return rd_profile_r2(r * r, sigma_s_prime / sigma_t_prime, math.sqrt(3.0 * sigma_a * sigma_t_prime), zr,
                         zr * (1.0 + (4.0 / 3.0) * a_coef))


def radial_profile(r_mm, sigma_s_prime, sigma_a, eta=ETA_SKIN) -> np.ndarray:
    """Dipole diffuse reflectance profile ``Rd(r)`` of a point source, in mm^-2.

    Jensen et al. 2001 Eq. 4 with the dipole of §2.4:

    ``Rd(r) = alpha'/(4 pi) [ zr (1 + sigma_tr d_r) e^{-sigma_tr d_r} / d_r^3
    + zv (1 + sigma_tr d_v) e^{-sigma_tr d_v} / d_v^3 ]``,

    ``d_r = sqrt(r^2 + zr^2)``, ``d_v = sqrt(r^2 + zv^2)``, ``zr = 1/sigma_t'``,
    ``zv = zr (1 + 4A/3)``.  Its integral over the plane, ``∫ Rd(r) 2 pi r dr``,
    is :func:`total_diffuse_reflectance` of ``alpha'``.

    Parameters
    ----------
    r_mm : float or ndarray, mm
        Distance from the point of incidence (finite, >= 0).
    sigma_s_prime, sigma_a : float or ndarray, mm^-1
        Reduced scattering and absorption coefficients (finite, >= 0, not
        both 0).  All arguments broadcast by numpy's rules: per-channel
        coefficients of shape ``(3,)`` with distances ``r_mm[:, None]`` give
        an ``(n, 3)`` profile.
    eta : float or ndarray, broadcast
        ``n_skin / n_air`` (> 0).

    Returns
    -------
    rd_r : ndarray, float64, broadcast shape, mm^-2 (exitant radiant exitance
        per unit incident power)

    Raises
    ------
    InputError
        Negative or non-finite ``r_mm`` or coefficients, bad ``eta``,
        shapes that do not broadcast.

    Examples
    --------
    >>> r = np.array([0.5, 1.0, 2.0])
    >>> radial_profile(r[:, None], [0.74, 0.88, 1.01], [0.032, 0.17, 0.48]).shape
    (3, 3)
    """
    r = check_distances(r_mm)
    s, a = check_coefficients(sigma_s_prime, sigma_a)
    a_coef = A(eta)
    try:
        np.broadcast_shapes(r.shape, s.shape, a_coef.shape)
    except ValueError:
        raise InputError(
            f"r_mm {r.shape}, coefficients {s.shape} and eta {a_coef.shape} do not broadcast "
            "(for per-channel coefficients pass r_mm[:, None])"
        ) from None
    return _profile(r, s, a, a_coef)


# ----------------------------------------------------------------------------
# fitting the dipole to a contact-sensor profile
# ----------------------------------------------------------------------------
@dataclass(frozen=True)
class ProfileFit:
    """Result of :func:`fit_profile`; every field has shape ``values.shape[1:]``.

    Attributes
    ----------
    sigma_s_prime, sigma_a : ndarray, mm^-1
        Fitted coefficients (NaN where ``success`` is False).
    rd : ndarray
        Total diffuse reflectance of the fit, ``Rd(alpha')``.
    translucency : ndarray, mm
        ``1 / sigma_tr`` of the fit.
    scale : ndarray
        Fitted multiplicative scale (1 unless ``fit_scale=True``).
    residual : ndarray
        Relative RMS misfit ``sqrt(mean((model / value - 1)^2))`` over the
        samples used.
    n_used : ndarray of int
        Samples used (finite, > 0, non-zero weight).
    success : ndarray of bool
        The optimiser converged and there were enough samples.
    """

    sigma_s_prime: np.ndarray
    sigma_a: np.ndarray
    rd: np.ndarray
    translucency: np.ndarray
    scale: np.ndarray
    residual: np.ndarray
    n_used: np.ndarray
    success: np.ndarray


# the coarse start-up grid: sigma_tr (mm^-1) x (1 - alpha'), log-spaced
_GRID_SIGMA_TR = np.geomspace(0.02, 30.0, 40)
_GRID_ONE_MINUS_ALPHA = np.geomspace(1e-5, 0.999, 40)


def _log_model(log_params: np.ndarray, r: np.ndarray, a_coef: float, fit_scale: bool) -> np.ndarray:
    s = np.exp(log_params[0])
    a = np.exp(log_params[1])
    m = _profile(r, s, a, a_coef)
    with np.errstate(divide="ignore"):
        lm = np.log(m)
    if fit_scale:
        lm = lm + log_params[2]
    return lm


def _initial_guess(r: np.ndarray, log_v: np.ndarray, w: np.ndarray, a_coef: float, fit_scale: bool):
    """Best point of a coarse (sigma_tr, 1 - alpha') grid in weighted log-misfit."""
    s_tr, oma = np.meshgrid(_GRID_SIGMA_TR, _GRID_ONE_MINUS_ALPHA, indexing="ij")
    s_tr = s_tr.ravel()
    oma = oma.ravel()
    sigma_t_prime = s_tr / np.sqrt(3.0 * oma)  # sigma_tr = sigma_t' sqrt(3 (1 - alpha'))
    sig_a = oma * sigma_t_prime
    sig_s = sigma_t_prime - sig_a
    m = _profile(r[None, :], sig_s[:, None], sig_a[:, None], a_coef)
    with np.errstate(divide="ignore"):
        lm = np.log(m)
    diff = lm - log_v[None, :]
    log_scale = np.zeros(diff.shape[0])
    if fit_scale:
        log_scale = -np.sum(w * diff, axis=1) / np.sum(w)  # optimal log-scale per grid point
        diff = diff + log_scale[:, None]
    cost = np.sum(w * diff * diff, axis=1)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    j = int(np.argmin(cost))
    x0 = [np.log(sig_s[j]), np.log(sig_a[j])]
    if fit_scale:
        x0.append(log_scale[j])
    return np.array(x0)


def _fit_channel(r, v, w, a_coef, fit_scale, max_nfev):
    """Fit one channel; returns (sigma_s', sigma_a, scale, residual, n_used, success)."""
    n_params = 3 if fit_scale else 2
    use = np.isfinite(v) & (v > 0.0) & (w > 0.0)
    n_used = int(np.count_nonzero(use))
    if n_used < n_params + 1:
        return np.nan, np.nan, np.nan, np.nan, n_used, False
    r_u = r[use]
    log_v = np.log(v[use])
    w_u = w[use]
    sqrt_w = np.sqrt(w_u)
    x0 = _initial_guess(r_u, log_v, w_u, a_coef, fit_scale)

    def residuals(x):
        # weighted log-residuals: multiplicative noise over decades of dynamic range
        return sqrt_w * (_log_model(x, r_u, a_coef, fit_scale) - log_v)

    bounds_lo = [np.log(1e-6), np.log(1e-9)] + ([-np.inf] if fit_scale else [])
    bounds_hi = [np.log(1e4), np.log(1e4)] + ([np.inf] if fit_scale else [])
    x0 = np.clip(x0, np.array(bounds_lo) + 1e-9, np.array(bounds_hi) - 1e-9)
    res = least_squares(
        residuals, x0, method="trf", bounds=(bounds_lo, bounds_hi),
        xtol=1e-12, ftol=1e-12, gtol=1e-12, max_nfev=max_nfev,
    )
    s, a = float(np.exp(res.x[0])), float(np.exp(res.x[1]))
    scale = float(np.exp(res.x[2])) if fit_scale else 1.0
    model = scale * _profile(r_u, s, a, a_coef)
    rel = model / v[use] - 1.0
    residual = float(np.sqrt(np.mean(rel * rel)))
    ok = bool(res.success) and np.isfinite(residual)
    return s, a, scale, residual, n_used, ok


def fit_profile(
    r_mm,
    values,
    eta=ETA_SKIN,
    *,
    weights=None,
    fit_scale: bool = False,
    max_nfev: int = 400,
) -> ProfileFit:
    """Fit the dipole's ``(sigma_s', sigma_a)`` to a measured radial profile.

    Weyrich et al. 2006 §8 (PAPER.md §5): the contact sensor gives the
    diffuse reflectance at the detector fibres' distances from the source
    fibre; the dipole profile (:func:`radial_profile`) is fitted to it, per
    colour channel.

    Parameters
    ----------
    r_mm : (n,) ndarray, mm
        Detector-fibre distances from the source fibre (finite, >= 0).
    values : (n,) or (n, C) ndarray, mm^-2
        Measured profile, radiometrically calibrated (same units as
        :func:`radial_profile`).  Non-finite and non-positive samples (a dead
        fibre, an unlit one) are ignored per channel and counted in ``n_used``.
    eta : float
        ``n_skin / n_air`` (> 0).
    weights : (n,) or (n, C) ndarray, optional, keyword-only
        Non-negative weights of the squared log-residuals (default 1).
    fit_scale : bool, keyword-only
        Also fit a free multiplicative scale ``s`` (``values ~ s Rd(r)``), for
        an uncalibrated sensor.  Default False: absolute values are fitted,
        which is what determines ``alpha'`` and so ``Rd``.
    max_nfev : int, keyword-only
        Function-evaluation budget of each channel's optimisation.

    Returns
    -------
    ProfileFit
        Fields of shape ``values.shape[1:]``: ``()`` for a single profile,
        ``(C,)`` per channel.  A channel with fewer than ``n_params + 1``
        usable samples gets NaN coefficients and ``success=False``.

    Raises
    ------
    InputError
        Shapes that disagree, negative / non-finite distances, negative /
        non-finite weights, bad ``eta``.

    Notes
    -----
    Minimises ``sum_i w_i (log(s Rd(r_i)) - log(v_i))^2`` over
    ``(log sigma_s', log sigma_a [, log s])`` with
    ``scipy.optimize.least_squares`` (trust-region reflective).  Log-residuals
    treat the decades-wide dynamic range of the profile evenly and are the
    maximum-likelihood misfit for multiplicative noise.  The start is the best
    point of a coarse log-spaced grid over ``(sigma_tr, 1 - alpha')``
    (0.02-30 mm^-1, 1e-5-0.999).
    """
    r = as_real(r_mm, "r_mm")
    if r.ndim != 1:
        raise InputError(f"r_mm must be a 1-D array of distances (n,), got shape {r.shape}")
    if not np.all(np.isfinite(r)) or np.any(r < 0.0):
        raise InputError("r_mm must be finite and >= 0 (distances in mm)")
    v = as_real(values, "values")
    if v.ndim not in (1, 2) or v.shape[0] != r.shape[0]:
        raise InputError(
            f"values must have shape (n,) or (n, C) with n = {r.shape[0]} samples, got {v.shape}"
        )
    e = check_eta(eta)
    if e.ndim != 0:
        raise InputError("fit_profile takes a scalar eta")
    if weights is None:
        w = np.ones_like(v)
    else:
        w = as_real(weights, "weights")
        if w.ndim == 1 and v.ndim == 2:
            w = w[:, None]
        try:
            w = np.broadcast_to(w, v.shape)
        except ValueError:
            raise InputError(f"weights {w.shape} do not match values {v.shape}") from None
        if not np.all(np.isfinite(w)) or np.any(w < 0.0):
            raise InputError("weights must be finite and >= 0")
    if int(max_nfev) < 1:
        raise InputError("max_nfev must be >= 1")
    a_coef = float(A(e))

    v2 = v.reshape(v.shape[0], -1)
    w2 = np.asarray(w).reshape(v.shape[0], -1)
    rows = [_fit_channel(r, v2[:, c], w2[:, c], a_coef, fit_scale, int(max_nfev)) for c in range(v2.shape[1])]
    s, a, scale, residual, n_used, success = (np.array(col) for col in zip(*rows))
    ok = success & np.isfinite(s) & np.isfinite(a)
    rd = np.full(s.shape, np.nan)
    tr = np.full(s.shape, np.nan)
    if np.any(ok):
        rd[ok], tr[ok] = rd_translucency_from_coefficients(s[ok], a[ok], float(e))
    out_shape = v.shape[1:]
    return ProfileFit(
        sigma_s_prime=s.astype(np.float64).reshape(out_shape),
        sigma_a=a.astype(np.float64).reshape(out_shape),
        rd=rd.reshape(out_shape),
        translucency=tr.reshape(out_shape),
        scale=scale.astype(np.float64).reshape(out_shape),
        residual=residual.astype(np.float64).reshape(out_shape),
        n_used=n_used.astype(np.int64).reshape(out_shape),
        success=success.astype(bool).reshape(out_shape),
    )
