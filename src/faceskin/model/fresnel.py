"""Unpolarised dielectric Fresnel terms of the skin's oil layer (PAPER.md §1).

The skin model weighs the surface BRDF by ``Fr(eta, wi)`` and the subsurface
term by ``Ft(eta, wi) Ft(eta, wo)`` with ``Ft = 1 - Fr`` and a relative index
of refraction ``eta = 1.3`` (Weyrich et al. 2006, §3).  The dipole's boundary
condition needs the diffuse Fresnel reflectance ``F_dr`` and
``A = (1 + F_dr) / (1 - F_dr)`` (Jensen et al. 2001, §2.4).

Conventions
-----------
``eta`` is always the index of the medium (skin) relative to the outside
(air): ``eta = n_skin / n_air``.  ``inside=False`` (the default) is light
arriving from the outside onto the medium; ``inside=True`` is light arriving at
the boundary from within the medium (relative index ``1 / eta``), where total
internal reflection gives ``Fr = 1`` beyond the critical angle.  Passing
``eta < 1`` with ``inside=False`` is the same as ``inside=True`` with
``1 / eta``: the formulas hold for any relative index.

``cos_theta`` is the cosine between the direction and the surface normal, on
the side the light arrives from.  It is clipped to ``[0, 1]``: values above 1
(rounding) count as normal incidence, values ``<= 0`` (at or below the
horizon) as grazing incidence, where ``Fr = 1`` and ``Ft = 0``.  NaN
propagates.

References
----------
.. [1] M. Born, E. Wolf, "Principles of Optics", 7th ed., §1.5.2 (Fresnel
   formulae).
.. [2] H. W. Jensen, S. R. Marschner, M. Levoy, P. Hanrahan, "A Practical
   Model for Subsurface Light Transport", SIGGRAPH 2001, §2.4.
.. [3] W. G. Egan, T. W. Hilgeman, "Optical Properties of Inhomogeneous
   Materials", Academic Press 1979 (the F_dr polynomial).
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.model.checks import as_real

__all__ = [
    "A",
    "ETA_SKIN",
    "check_eta",
    "diffuse_fresnel_reflectance",
    "diffuse_fresnel_reflectance_exact",
    "fr_dielectric_scalar",
    "fresnel_moment",
    "fresnel_reflectance",
    "fresnel_reflectance_inside",
    "fresnel_transmittance",
]

ETA_SKIN = 1.3
"""Relative index of refraction of skin used by Weyrich et al. 2006 (§3)."""

_GAUSS_LEGENDRE_ORDER = 96


# ----------------------------------------------------------------------------
# validation
# ----------------------------------------------------------------------------
def check_eta(eta) -> np.ndarray:
    """``eta`` as a float64 array; a real number (or array), finite and > 0, else InputError."""
    try:
        e = np.asarray(eta, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"eta must be a real number, got {eta!r}") from None
    if not np.all(np.isfinite(e)) or np.any(e <= 0.0):
        raise InputError(f"eta must be finite and > 0 (relative index of refraction), got {eta!r}")
    return e


# ----------------------------------------------------------------------------
# kernels
# ----------------------------------------------------------------------------
def _fr_dielectric(cos_i: np.ndarray, eta_rel: np.ndarray) -> np.ndarray:
    """Unpolarised Fresnel reflectance, numpy kernel (Born & Wolf §1.5.2).

    ``cos_i`` already clipped to [0, 1] (NaN allowed), ``eta_rel = n_t / n_i``.
    """
    cos_i, eta_rel = np.broadcast_arrays(cos_i, eta_rel)
    # Snell: sin^2(theta_t) = sin^2(theta_i) / eta^2
    sin2_t = (1.0 - cos_i * cos_i) / (eta_rel * eta_rel)
    tir = sin2_t >= 1.0  # total internal reflection (and grazing at eta == 1)
    cos_t = np.sqrt(np.maximum(1.0 - sin2_t, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        # amplitude coefficients, perpendicular (s) and parallel (p) polarisation
        r_s = (cos_i - eta_rel * cos_t) / (cos_i + eta_rel * cos_t)
        r_p = (eta_rel * cos_i - cos_t) / (eta_rel * cos_i + cos_t)
        fr = 0.5 * (r_s * r_s + r_p * r_p)  # unpolarised: mean of the two powers
    return np.where(tir, 1.0, fr)


@numba.njit(cache=True, nogil=True)
def fr_dielectric_scalar(cos_theta: float, eta_rel: float) -> float:
    """Scalar Fresnel reflectance for use inside other numba kernels.

    Same mathematics and clipping as :func:`fresnel_reflectance`; ``eta_rel`` is
    the relative index ``n_t / n_i`` (pass ``1 / eta`` for light from inside).
    No validation: the caller guarantees ``eta_rel > 0``.
    """
    c = min(max(cos_theta, 0.0), 1.0)
    sin2_t = (1.0 - c * c) / (eta_rel * eta_rel)
    if sin2_t >= 1.0:
        return 1.0
    cos_t = np.sqrt(1.0 - sin2_t)
    r_s = (c - eta_rel * cos_t) / (c + eta_rel * cos_t)
    r_p = (eta_rel * c - cos_t) / (eta_rel * c + cos_t)
    return 0.5 * (r_s * r_s + r_p * r_p)


# ----------------------------------------------------------------------------
# public API
# ----------------------------------------------------------------------------
def fresnel_reflectance(cos_theta, eta=ETA_SKIN, *, inside: bool = False) -> np.ndarray:
    """Unpolarised dielectric Fresnel reflectance ``Fr``.

    Parameters
    ----------
    cos_theta : float or ndarray, any shape
        Cosine of the angle of incidence, measured on the side the light comes
        from.  Clipped to [0, 1]: ``<= 0`` is grazing (``Fr = 1``).
    eta : float or ndarray, broadcast against ``cos_theta``
        Index of the medium relative to the outside, ``n_skin / n_air`` (> 0).
    inside : bool, keyword-only
        False: light arrives from the outside (relative index ``eta``).
        True: light arrives from within the medium (relative index ``1/eta``);
        beyond the critical angle ``arcsin(1/eta)`` the result is exactly 1.

    Returns
    -------
    Fr : ndarray, float64, broadcast shape of ``cos_theta`` and ``eta``
        Reflected fraction of the incident power, in [0, 1].

    Raises
    ------
    InputError
        ``eta`` not finite or not > 0; ``cos_theta`` not numeric.

    Notes
    -----
    With ``eta_rel = n_t / n_i``, ``cos_t = sqrt(1 - (1 - cos_i^2) / eta_rel^2)``,
    ``r_s = (cos_i - eta_rel cos_t) / (cos_i + eta_rel cos_t)``,
    ``r_p = (eta_rel cos_i - cos_t) / (eta_rel cos_i + cos_t)`` and
    ``Fr = (r_s^2 + r_p^2) / 2`` [1]_.  At normal incidence
    ``Fr = ((eta - 1) / (eta + 1))^2``.

    References
    ----------
    .. [1] M. Born, E. Wolf, "Principles of Optics", §1.5.2.

    Examples
    --------
    >>> float(fresnel_reflectance(1.0, 1.5))  # doctest: +ELLIPSIS
    0.04...
    >>> float(fresnel_reflectance(0.1, 1.3, inside=True))  # beyond the critical angle
    1.0
    """
    e = check_eta(eta)
    c = np.clip(as_real(cos_theta, "cos_theta"), 0.0, 1.0)
    eta_rel = 1.0 / e if inside else e
    return _fr_dielectric(c, eta_rel)


def fresnel_reflectance_inside(cos_theta, eta=ETA_SKIN) -> np.ndarray:
    """Fresnel reflectance for light arriving from within the medium.

    Same as ``fresnel_reflectance(cos_theta, eta, inside=True)``: relative index
    ``1 / eta``, total internal reflection (``Fr = 1``) for
    ``cos_theta < sqrt(1 - 1/eta^2)``.

    Parameters
    ----------
    cos_theta : float or ndarray
        Cosine of the angle of incidence inside the medium, clipped to [0, 1].
    eta : float or ndarray
        ``n_skin / n_air`` (> 0).

    Returns
    -------
    Fr : ndarray, float64, in [0, 1]
    """
    return fresnel_reflectance(cos_theta, eta, inside=True)


def fresnel_transmittance(cos_theta, eta=ETA_SKIN, *, inside: bool = False) -> np.ndarray:
    """Fresnel transmittance ``Ft = 1 - Fr`` (PAPER.md §1, ARCHITECTURE.md).

    Parameters
    ----------
    cos_theta : float or ndarray
        Cosine of the angle of incidence, clipped to [0, 1] (``<= 0``: ``Ft = 0``).
    eta : float or ndarray
        ``n_skin / n_air`` (> 0).
    inside : bool, keyword-only
        As in :func:`fresnel_reflectance`.

    Returns
    -------
    Ft : ndarray, float64, in [0, 1]
    """
    return 1.0 - fresnel_reflectance(cos_theta, eta, inside=inside)


def diffuse_fresnel_reflectance(eta=ETA_SKIN) -> np.ndarray:
    """Diffuse Fresnel reflectance ``F_dr``, the polynomial of Jensen et al. 2001.

    ``F_dr = -1.440 / eta^2 + 0.710 / eta + 0.668 + 0.0636 eta`` (Jensen et al.
    2001, §2.4, after Egan & Hilgeman 1979; PAPER.md §3).

    Parameters
    ----------
    eta : float or ndarray
        ``n_skin / n_air`` (> 0).  The fit is meant for ``eta`` >~ 1 (it is
        within 0.1 % of the integral for eta in [1.3, 2] and 0.6 % at 1.1).

    Returns
    -------
    F_dr : ndarray, float64
        The fraction of diffuse (cosine-weighted) light **inside** the medium
        that the boundary reflects back inside: it approximates
        ``diffuse_fresnel_reflectance_exact(eta, inside=True)`` (0.4448 vs.
        0.4445 at eta = 1.3), not the external reflectance (0.061).

    Examples
    --------
    >>> round(float(diffuse_fresnel_reflectance(1.3)), 6)
    0.444763
    """
    e = check_eta(eta)
    return -1.440 / (e * e) + 0.710 / e + 0.668 + 0.0636 * e


def diffuse_fresnel_reflectance_exact(eta=ETA_SKIN, *, inside: bool = True) -> np.ndarray:
    """Diffuse Fresnel reflectance by numerical integration over the hemisphere.

    ``F_dr = (1/pi) ∫ Fr(cos) cos dω = 2 ∫_0^1 Fr(mu) mu dmu``.

    Parameters
    ----------
    eta : float or ndarray
        ``n_skin / n_air`` (> 0).
    inside : bool, keyword-only
        True (default, Jensen's definition, what the polynomial of
        :func:`diffuse_fresnel_reflectance` approximates): diffuse light inside
        the medium, relative index ``1/eta``.  False: diffuse light arriving
        from the outside.

    Returns
    -------
    F_dr : ndarray, float64, shape of ``eta``
        Accurate to ~1e-14 absolute.

    Notes
    -----
    The external integrand ``Fr(mu, eta) mu`` (eta > 1) is smooth on [0, 1]
    and is integrated by Gauss-Legendre quadrature of order 96.  The internal
    one has total internal reflection for ``mu < mu_c = sqrt(1 - 1/eta^2)``
    and a square-root kink at ``mu_c``; changing variables to the cosine on
    the outside (Snell: ``eta^2 mu_i dmu_i = mu_t dmu_t``, and Fresnel
    reflectance is the same either way through the boundary) gives
    ``F_dr,in = mu_c^2 + F_dr,out / eta^2 = 1 - (1 - F_dr,out) / eta^2``,
    again a smooth integral.  For ``eta < 1`` the roles swap.
    """
    e = check_eta(eta)
    x, w = np.polynomial.legendre.leggauss(_GAUSS_LEGENDRE_ORDER)
    mu = 0.5 * (x + 1.0)  # nodes on [0, 1]
    w = 0.5 * w
    # the side on which the integrand is smooth: light arriving from the less dense side
    dense_inside = e >= 1.0
    n_rel = np.where(dense_inside, e, 1.0 / e)  # >= 1
    fr = _fr_dielectric(mu[(None,) * e.ndim], n_rel[..., None])
    f_from_thin = 2.0 * np.sum(w * fr * mu, axis=-1)  # 2 ∫ Fr mu dmu from the thin side
    f_from_dense = 1.0 - (1.0 - f_from_thin) / (n_rel * n_rel)  # the change of variables above
    # inside=True asks for the medium's side; the medium is the dense side when eta >= 1
    want_dense = dense_inside if inside else ~dense_inside
    return np.where(want_dense, f_from_dense, f_from_thin)


def fresnel_moment(eta=ETA_SKIN, i: int = 1) -> np.ndarray:
    """The ``i``-th Fresnel moment of the boundary, seen from inside the medium.

    ``F_i = ∫_0^1 Fr_in(mu) mu^i dmu`` (pbrt-v3 §11.4.1, ``FresnelMoment1/2``;
    ``2 F_1`` is Jensen's internal ``F_dr``), with ``Fr_in`` the reflectance for
    light inside a medium of relative index ``eta`` (total internal reflection
    below ``mu_c = sqrt(1 - 1/eta^2)``). The photon-beam-diffusion boundary
    condition (Habel et al. 2013) uses ``F_1`` and ``F_2``.

    Computed exactly (to ~1e-13), not by pbrt's polynomial: with the cosine
    outside, ``mu_t``, as the variable (Snell: ``eta^2 mu dmu = mu_t dmu_t``,
    and ``Fr`` is the same either way through the boundary)
    ``F_i = mu_c^(i+1) / (i+1) + eta^-2 ∫_0^1 Fr_out(mu_t) mu(mu_t)^(i-1) mu_t dmu_t``,
    a smooth integrand (Gauss-Legendre, order 96). For ``eta < 1`` there is
    no total internal reflection and the integral is taken directly.

    >>> round(float(2 * fresnel_moment(1.3, 1)), 6) == round(float(diffuse_fresnel_reflectance_exact(1.3)), 6)
    True
    """
    e = check_eta(eta)
    if isinstance(i, bool) or int(i) != i or i < 0:
        raise InputError(f"the moment i must be an integer >= 0, got {i!r}")
    i = int(i)
    x, w = np.polynomial.legendre.leggauss(_GAUSS_LEGENDRE_ORDER)
    mu = 0.5 * (x + 1.0)[(None,) * e.ndim]
    w = 0.5 * w
    ee = e[..., None]
    dense = ee >= 1.0
    # eta >= 1: through the outside cosine; eta < 1: Fr_in has no TIR, integrate directly
    mu_c2 = np.where(dense, 1.0 - 1.0 / (ee * ee), 0.0)
    mu_in = np.sqrt(np.maximum(1.0 - (1.0 - mu * mu) / (ee * ee), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):  # mu_in > 0 where eta >= 1, the only place it is used
        via_out = np.sum(w * _fr_dielectric(mu, ee) * mu_in ** (i - 1) * mu, axis=-1) / (e * e)
    direct = np.sum(w * _fr_dielectric(mu, 1.0 / ee) * mu ** i, axis=-1)
    mc = np.sqrt(mu_c2[..., 0])
    return np.where(e >= 1.0, mc ** (i + 1) / (i + 1) + via_out, direct)


def A(eta=ETA_SKIN) -> np.ndarray:  # noqa: N802  (the paper's symbol)
    """Internal-reflection parameter ``A = (1 + F_dr) / (1 - F_dr)``.

    Jensen et al. 2001, §2.4 (PAPER.md §3), with ``F_dr`` the polynomial of
    :func:`diffuse_fresnel_reflectance`.

    Parameters
    ----------
    eta : float or ndarray
        ``n_skin / n_air`` (> 0).

    Returns
    -------
    A : ndarray, float64 (2.6021 at eta = 1.3)
    """
    f_dr = diffuse_fresnel_reflectance(eta)
    return (1.0 + f_dr) / (1.0 - f_dr)
