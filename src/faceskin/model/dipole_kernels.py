"""Numba scalar kernels of the dipole profile and its disk integral, for the integrators.

The subsurface integrators (:mod:`faceskin.render.subsurface`,
:mod:`faceskin.render.diffusion`) evaluate the Jensen et al. 2001 radial
profile ``Rd(r)`` billions of times with the same per-point coefficients, so
they precompute, per point and colour channel, the four **dipole constants**

    ``[alpha', sigma_tr, zr, zv]``      (index ``I_ALPHA``, ``I_SIGMA_TR``, ``I_ZR``, ``I_ZV``)

with ``sigma_t' = sigma_s' + sigma_a``, ``alpha' = sigma_s' / sigma_t'``,
``sigma_tr = sqrt(3 sigma_a sigma_t')``, ``zr = 1 / sigma_t'`` (depth of the
real source) and ``zv = zr (1 + 4 A / 3)`` (height of the virtual source;
Jensen et al. 2001 §2.4), and then call the scalar kernels here:

* :func:`faceskin.model.dipole.rd_profile_r2` -- ``Rd(r)`` (mm^-2) from the
  **squared** distance (Jensen et al. 2001 Eq. 4), the model's one copy;
* :func:`profile_r2_derivatives` -- it and its first two derivatives in ``r^2``;
* :func:`disk_integral` -- ``∫_0^R Rd(r) 2 pi r dr``, the fraction of the
  incident power that leaves within distance ``R`` of the point of incidence,
  in closed form (derivation in its docstring).  ``R -> inf`` gives the total
  diffuse reflectance ``Rd(alpha')`` of Jensen et al. 2001 Eq. 5.

These kernels do no validation: callers check their inputs
(:func:`faceskin.render.subsurface.dipole_constants` does).

References
----------
.. [1] H. W. Jensen, S. R. Marschner, M. Levoy, P. Hanrahan, "A Practical
   Model for Subsurface Light Transport", SIGGRAPH 2001, Eqs. 4-5, §2.4.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from faceskin.model.dipole import rd_profile_r2

__all__ = [
    "I_ALPHA",
    "I_SIGMA_TR",
    "I_ZR",
    "I_ZV",
    "N_CONSTANTS",
    "constants_from_coefficients",
    "disk_integral",
    "disk_integral_array",
    "profile_array",
    "profile_r2_derivatives",
]

I_ALPHA = 0
I_SIGMA_TR = 1
I_ZR = 2
I_ZV = 3
N_CONSTANTS = 4

_INV_4PI = 1.0 / (4.0 * math.pi)


def constants_from_coefficients(sigma_s_prime: np.ndarray, sigma_a: np.ndarray, a_coef) -> np.ndarray:
    """Dipole constants ``[alpha', sigma_tr, zr, zv]`` (numpy, no validation).

    Parameters
    ----------
    sigma_s_prime, sigma_a : ndarray, broadcast, mm^-1
        Non-negative, ``sigma_s' + sigma_a > 0`` (checked by the caller).
    a_coef : float or ndarray, broadcast
        ``A(eta)`` (:func:`faceskin.model.fresnel.A`).

    Returns
    -------
    constants : ndarray, float64, shape ``broadcast + (4,)``
    """
    s = np.asarray(sigma_s_prime, dtype=np.float64)
    a = np.asarray(sigma_a, dtype=np.float64)
    a_coef = np.asarray(a_coef, dtype=np.float64)
    s, a, a_coef = np.broadcast_arrays(s, a, a_coef)
    sigma_t_prime = s + a
    out = np.empty(s.shape + (N_CONSTANTS,), dtype=np.float64)
    out[..., I_ALPHA] = s / sigma_t_prime  # reduced albedo, §2.4
    out[..., I_SIGMA_TR] = np.sqrt(3.0 * a * sigma_t_prime)  # effective transport coefficient
    out[..., I_ZR] = 1.0 / sigma_t_prime  # real source one reduced mean free path deep
    out[..., I_ZV] = out[..., I_ZR] * (1.0 + (4.0 / 3.0) * a_coef)  # virtual source, zr + 4 A D
    return out


@numba.njit(cache=True, nogil=True)
def profile_r2_derivatives(r2: float, alpha_prime: float, sigma_tr: float, zr: float, zv: float):
    """``Rd``, ``dRd/d(r^2)`` and ``d^2Rd/d(r^2)^2`` at ``r2 = r^2`` (mm^-2, mm^-4, mm^-6).

    Differentiating Eq. 4 term by term in ``s = r^2`` (``dD/ds = 1 / (2 D)``,
    ``D = sqrt(s + z^2)`` for each source height ``z``):

    ``d/ds [z (1 + sigma D) e^{-sigma D} / D^3]
    = -z e^{-sigma D} (sigma^2 D^2 + 3 sigma D + 3) / (2 D^5)``,

    ``d^2/ds^2 [...] = z e^{-sigma D} (sigma^3 D^3 + 6 sigma^2 D^2 + 15 sigma D + 15) / (4 D^7)``,

    each times ``alpha' / (4 pi)``.  Used by the second-order (quadrupole)
    correction of the hierarchical integrator.
    """
    f = 0.0
    f_s = 0.0
    f_ss = 0.0
    for z in (zr, zv):
        d = math.sqrt(r2 + z * z)
        sd = sigma_tr * d
        ez = z * math.exp(-sd)
        d2 = d * d
        d3 = d2 * d
        f += ez * (1.0 + sd) / d3
        f_s -= ez * (sd * sd + 3.0 * sd + 3.0) / (2.0 * d3 * d2)
        f_ss += ez * (((sd + 6.0) * sd + 15.0) * sd + 15.0) / (4.0 * d3 * d3 * d)
    c = alpha_prime * _INV_4PI
    return c * f, c * f_s, c * f_ss


@numba.njit(cache=True, nogil=True)
def _source_disk_term(radius: float, sigma_tr: float, z: float) -> float:
    """``e^{-sigma_tr z} - (z / D) e^{-sigma_tr D}``, ``D = sqrt(R^2 + z^2)``, without cancellation.

    With ``delta = D - z = R^2 / (D + z)`` (exact, no cancellation):
    ``= e^{-sigma_tr z} [(1 - e^{-sigma_tr delta}) + e^{-sigma_tr delta} delta / D]``,
    a sum of two non-negative terms (``expm1`` for the first).
    """
    d = math.sqrt(radius * radius + z * z)
    delta = radius * radius / (d + z)
    e_delta = math.exp(-sigma_tr * delta)
    return math.exp(-sigma_tr * z) * (-math.expm1(-sigma_tr * delta) + e_delta * delta / d)


@numba.njit(cache=True, nogil=True)
def disk_integral(radius: float, alpha_prime: float, sigma_tr: float, zr: float, zv: float) -> float:
    """``∫_0^R Rd(r) 2 pi r dr`` in closed form (dimensionless, in [0, Rd(alpha')]).

    Derivation (Jensen et al. 2001 Eq. 4, one source of height ``z``): with
    ``d = sqrt(r^2 + z^2)``, ``r dr = d dd`` and
    ``d/dd [-e^{-sigma_tr d} / d] = (1 + sigma_tr d) e^{-sigma_tr d} / d^2``,

    ``∫_0^R z (1 + sigma_tr d) e^{-sigma_tr d} / d^3 2 pi r dr
    = 2 pi z [e^{-sigma_tr z} / z - e^{-sigma_tr D} / D]``,  ``D = sqrt(R^2 + z^2)``,

    so ``∫_0^R Rd 2 pi r dr = (alpha'/2) [T(zr) + T(zv)]`` with
    ``T(z) = e^{-sigma_tr z} - (z / D) e^{-sigma_tr D}``.  As ``R -> inf``,
    ``T(z) -> e^{-sigma_tr z}`` and, since ``sigma_tr zr = sqrt(3 (1 - alpha'))``
    and ``zv = zr (1 + 4A/3)``, the limit is Eq. 5, ``Rd(alpha')``.
    """
    if radius <= 0.0:
        return 0.0
    return 0.5 * alpha_prime * (_source_disk_term(radius, sigma_tr, zr) + _source_disk_term(radius, sigma_tr, zv))


@numba.njit(cache=True, nogil=True)
def profile_array(r: np.ndarray, constants: np.ndarray, out: np.ndarray) -> None:
    """``out[i, c] = Rd(r[i])`` with ``constants[i, c, :]`` (flat helper for tests and tables).

    ``r`` (n,) mm, ``constants`` (n, C, 4), ``out`` (n, C) mm^-2.
    """
    for i in range(r.shape[0]):
        r2 = r[i] * r[i]
        for c in range(constants.shape[1]):
            k = constants[i, c]
            out[i, c] = rd_profile_r2(r2, k[I_ALPHA], k[I_SIGMA_TR], k[I_ZR], k[I_ZV])


@numba.njit(cache=True, nogil=True)
def disk_integral_array(radius: np.ndarray, constants: np.ndarray, out: np.ndarray) -> None:
    """``out[i, c] = ∫_0^{radius[i]} Rd 2 pi r dr`` with ``constants[i, c, :]``.

    ``radius`` (n,) mm, ``constants`` (n, C, 4), ``out`` (n, C).
    """
    for i in range(radius.shape[0]):
        for c in range(constants.shape[1]):
            k = constants[i, c]
            out[i, c] = disk_integral(radius[i], k[I_ALPHA], k[I_SIGMA_TR], k[I_ZR], k[I_ZV])
