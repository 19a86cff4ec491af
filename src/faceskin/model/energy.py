"""Energy conservation of the surface term: the directional albedo of ``Fr fs`` per texel, and its projection.

The surface term of a texel with coefficients ``c >= 0`` reflects, for light
arriving at polar angle ``theta_i``,

    A(c, theta_i) = Fr(eta, cos theta_i) ∫ fs_c(wi, wo) cos(theta_o) dω_o,

(``Fr`` only when the model's ``surface_fresnel`` is True, PAPER.md §1). It
conserves energy when ``max_theta A <= cap`` (``cap = 1``).

* linear space, ``fs_c = sum_k c_k b_k``: ``A = Fr sum_k c_k a_k(theta)`` with
  the basis' directional albedos ``a_k`` (:func:`faceskin.model.brdf.directional_albedo`);
* cube-root space, ``fs_c = (sum_k c_k t_k)^3`` (``t_k = b_k^(1/3)``): ``A`` is
  the cube of an L3 norm, ``A = || sum_k c_k t_k ||_3^3`` over the measure
  ``Fr cos dω_o``, so Minkowski's inequality bounds it by the basis' own
  albedos, ``A <= (sum_k c_k a_k^(1/3))^3``; texels whose bound exceeds the cap
  are evaluated exactly on the half-vector quadrature
  (:func:`faceskin.model.brdf.halfvector_quadrature`).

:func:`energy_project` scales each violating texel's coefficients down to the
cap (by ``cap / A`` in the linear space, ``(cap / A)^(1/3)`` in the cube-root
space, where ``A`` is homogeneous of degree 3): the radial projection onto
the set of energy-conserving coefficient vectors; texels within the bound are
returned unchanged. The same rule, with a cap of 0.9, makes the synthetic
subjects (:mod:`faceskin.synth.subject`).
"""

from __future__ import annotations

import math

import numpy as np

from faceskin.errors import InputError
from faceskin.model.brdf import BRDFBasis, directional_albedo, halfvector_quadrature
from faceskin.model.fresnel import fresnel_reflectance

__all__ = ["ENERGY_THETAS", "energy_project", "energy_rows", "energy_target", "peak_surface_albedo"]

ENERGY_THETAS = np.radians(np.concatenate([np.linspace(0.0, 88.0, 23), [89.0, 89.5]]))
"""Incidence angles (radians) at which the directional albedo is checked (25, up to 89.5 degrees)."""


def _fresnel(theta, eta, surface_fresnel: bool) -> np.ndarray:
    return fresnel_reflectance(np.cos(theta), eta) if surface_fresnel else np.ones_like(theta)


def _exact_cube_root(flat: np.ndarray, basis: BRDFBasis, theta, fr, n: int) -> np.ndarray:
    """``max_theta A`` of the cube-root rows ``flat (N, K)`` on the half-vector quadrature."""
    peak = np.zeros(flat.shape[0])
    for m, t in enumerate(theta):
        wo, w = halfvector_quadrature(float(t), int(n), 2 * int(n))
        wi = np.broadcast_to(np.array([[math.sin(t), 0.0, math.cos(t)]]), wo.shape)
        vals = basis.gather(wi, wo, interpolation="trilinear").astype(np.float64)  # (Q, K): b^(1/3)
        for s in range(0, flat.shape[0], 4096):
            f = np.maximum(flat[s:s + 4096] @ vals.T, 0.0) ** 3
            peak[s:s + 4096] = np.maximum(peak[s:s + 4096], fr[m] * (f @ w))
    return peak


def energy_rows(basis: BRDFBasis, *, eta: float = 1.3, surface_fresnel: bool = True, n: int = 48) -> np.ndarray:
    """The per-angle rows ``(len(ENERGY_THETAS), K)`` whose products with ``c`` give ``A`` or its bound (module docstring).

    Linear space: ``A(c, theta) = c . row(theta)``, ``row = Fr a_k``, exactly;
    cube-root space: ``A <= (c . row(theta))^3``, ``row = (Fr a_k)^(1/3)``
    (Minkowski). The web viewer's trait blend projects with these rows.
    """
    fr = _fresnel(ENERGY_THETAS, eta, surface_fresnel)
    a = directional_albedo(basis, ENERGY_THETAS, n=n)  # (T, K), linear albedos of the basis BRDFs
    if basis.space == "linear":
        return fr[:, None] * a
    return np.cbrt(np.maximum(fr[:, None] * a, 0.0))


def energy_target(cap: float = 1.0) -> float:
    """The peak albedo :func:`energy_project` scales a texel to: ``cap`` less a margin of 1e-4 of it.

    The margin keeps the float32 result and the quadrature's rounding within the cap.
    """
    if not (0 < float(cap) <= 1.0):
        raise InputError(f"the energy cap must be in (0, 1], got {cap!r}")
    return float(cap) * (1.0 - 1e-4)


def peak_surface_albedo(coeffs, basis: BRDFBasis, *, eta: float = 1.3, surface_fresnel: bool = True,
                        n: int = 48, exact: bool = True) -> np.ndarray:
    """``max_theta A(c, theta)`` (module docstring) of coefficient vectors ``(..., K)`` -> ``(...)``.

    ``exact=False`` returns the Minkowski bound in the cube-root space (the
    exact value in the linear one).
    """
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"basis must be a BRDFBasis, got {type(basis).__name__}")
    c = np.asarray(coeffs, dtype=np.float64)
    if c.shape[-1] != basis.n_basis:
        raise InputError(f"coefficients have {c.shape[-1]} channels for a basis of {basis.n_basis} BRDFs")
    flat = np.maximum(c.reshape(-1, basis.n_basis), 0.0)
    rows = energy_rows(basis, eta=eta, surface_fresnel=surface_fresnel, n=n)
    if basis.space == "linear":
        return (flat @ rows.T).max(axis=1).reshape(c.shape[:-1])
    bound = ((flat @ rows.T) ** 3).max(axis=1)
    if not exact:
        return bound.reshape(c.shape[:-1])
    out = bound.copy()
    check = np.flatnonzero(bound > 0)
    if check.size:
        fr = _fresnel(ENERGY_THETAS, eta, surface_fresnel)
        out[check] = _exact_cube_root(flat[check], basis, ENERGY_THETAS, fr, n)
    return out.reshape(c.shape[:-1])


def energy_project(coeffs, basis: BRDFBasis, *, eta: float = 1.3, surface_fresnel: bool = True,
                   cap: float = 1.0, n: int = 48, exact: bool = True) -> tuple[np.ndarray, int]:
    """Coefficients ``(..., K)`` clamped at 0 and scaled down where ``max_theta A > cap`` (module docstring).

    Returns the coefficients (float32) and how many texels were scaled.
    ``exact=False`` scales by the Minkowski bound in the cube-root space
    (more than needed where it exceeds the exact albedo; the web viewer's
    shader does this); the linear space's bound is exact either way.
    """
    target = energy_target(cap)
    c = np.asarray(coeffs, dtype=np.float64)
    if c.shape[-1] != basis.n_basis:
        raise InputError(f"coefficients have {c.shape[-1]} channels for a basis of {basis.n_basis} BRDFs")
    flat = np.maximum(c.reshape(-1, basis.n_basis), 0.0)
    kw = dict(eta=eta, surface_fresnel=surface_fresnel, n=n)
    bound = peak_surface_albedo(flat, basis, exact=False, **kw)  # exact in the linear space
    over = np.flatnonzero(bound > target)
    peak = bound[over]
    if over.size and basis.space == "cube-root" and exact:
        peak = peak_surface_albedo(flat[over], basis, exact=True, **kw)
        over, peak = over[peak > target], peak[peak > target]
    if over.size:
        s = target / peak
        flat[over] *= (np.cbrt(s) if basis.space == "cube-root" else s)[:, None]
    return flat.reshape(c.shape).astype(np.float32), int(over.size)
