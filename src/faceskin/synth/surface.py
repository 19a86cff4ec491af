"""The ground truth's own surface reflection: an oily dielectric layer, not drawn from the fit's basis.

The virtual world must not be made of the model the fit inverts (issue "an
honest virtual world"). Its surface term is an analytic oil layer over the
skin (Weyrich et al. 2006 §4 describe the surface reflection as that of a thin
oily film):

* a GGX microfacet lobe with Smith masking-shadowing and its own dielectric
  Fresnel at the oil's index ``OIL_ETA`` = 1.42 (Walter et al. 2007; the
  library's ``ggx`` family), per texel of roughness ``alpha`` from the
  subject's maps, represented as the mix of the two tabulated roughnesses
  ``OIL_ROUGHNESS`` that bracket it, linearly in ``log alpha``; its weight is
  the layer's coverage, at most 1, so the lobe conserves energy at every
  incidence;
* forward scattering at grazing angles (Marschner et al. 1999 measured it on
  skin), a Henyey-Greenstein lobe of ``g = FORWARD_G`` behind a Fresnel
  interface (the library's ``hg`` family, normalised to a largest albedo of
  0.9), of weight ``FORWARD_WEIGHT``.

None of these lobes is in the default basis (its GGX lobes have other
roughnesses and indices, its forward lobes other ``g``), so the fit meets a
surface it cannot represent exactly. The paper's surface term is
``Fr(eta, n.wi) fs`` (PAPER.md §1); the oil lobes carry their own Fresnel, so
the ground truth's SkinModel has ``surface_fresnel=False``: its surface term is
the lobes themselves. (Dividing the tables by ``Fr(n.wi)`` instead would break
them: a MERL table stores one value for ``(wi, wo)`` and ``(wo, wi)``.)
"""

from __future__ import annotations

import functools

import numpy as np

from faceskin.errors import InputError
from faceskin.model.angular import incidence_gain
from faceskin.model.brdf import BRDFBasis, directional_albedo
from faceskin.model.fresnel import ETA_SKIN, fresnel_transmittance
from faceskin.model.library import LobeSpec, tabulate_lobes

__all__ = ["FORWARD_G", "FORWARD_WEIGHT", "OIL_ETA", "OIL_ROUGHNESS", "oil_basis", "oil_lobe_specs",
           "oil_weights", "whole_albedo"]

OIL_ETA = 1.42
"""Relative index of refraction of the skin's oil layer (sebum: 1.38-1.45)."""
OIL_ROUGHNESS = (0.15, 0.21, 0.29, 0.41, 0.58)
"""GGX ``alpha`` of the tabulated oil lobes (the maps' roughness lies in 0.2-0.5)."""
FORWARD_G = 0.5
"""Henyey-Greenstein asymmetry of the forward-scattering lobe."""
FORWARD_WEIGHT = 0.05
"""Weight of the forward-scattering lobe (its largest directional albedo is 0.9)."""


def oil_lobe_specs() -> tuple[LobeSpec, ...]:
    """The oil layer's lobes: the GGX ladder of ``OIL_ROUGHNESS``, then the forward-scattering lobe."""
    specs = [LobeSpec(f"oil_ggx_a{a:.2f}_eta{OIL_ETA:.2f}", "ggx", (a, OIL_ETA)) for a in OIL_ROUGHNESS]
    specs.append(LobeSpec(f"oil_hg_forward_g{FORWARD_G:.2f}", "hg", (FORWARD_G, OIL_ETA)))
    return tuple(specs)


@functools.lru_cache(maxsize=1)
def oil_basis() -> BRDFBasis:
    """The oil lobes as a basis, their own Fresnel and masking in the tables (a model with ``surface_fresnel=False``)."""
    return tabulate_lobes(oil_lobe_specs())


def oil_weights(roughness, weight, *, forward: float = FORWARD_WEIGHT) -> np.ndarray:
    """Coefficients over :func:`oil_basis` of a layer of GGX ``roughness`` and specular ``weight``.

    ``roughness`` and ``weight`` (the maps' :class:`~faceskin.synth.maps.SurfaceParams`,
    any shape ``S``) give ``S + (6,)``. The film covers the fraction
    ``1 - exp(-weight)`` of the skin (a film of mean thickness proportional to
    the weight, spread at random: 0.63 at the normal condition's weight 1,
    0.89 for lotion on the forehead), split between the two tabulated
    roughnesses that bracket ``alpha`` (linear in ``log alpha``, clamped to the
    ladder's ends); ``forward`` goes to the forward-scattering lobe.
    """
    a = np.asarray(roughness, dtype=np.float64)
    w = 1.0 - np.exp(-np.maximum(np.asarray(weight, dtype=np.float64), 0.0))
    if a.shape != w.shape:
        raise InputError(f"roughness {a.shape} and weight {w.shape} must have one shape")
    if not (np.isfinite(a).all() and (a > 0).all()):
        raise InputError("roughness must be finite and > 0")
    if not 0.0 <= forward <= 1.0:
        raise InputError(f"forward must lie in [0, 1], got {forward}")
    ladder = np.log(np.asarray(OIL_ROUGHNESS))
    u = np.clip(np.log(a), ladder[0], ladder[-1])
    j = np.clip(np.searchsorted(ladder, u) - 1, 0, ladder.size - 2)
    t = (u - ladder[j]) / (ladder[j + 1] - ladder[j])
    out = np.zeros(a.shape + (ladder.size + 1,), dtype=np.float32)
    for k in range(ladder.size):
        out[..., k] = w * np.where(j == k, 1.0 - t, 0.0) + w * np.where(j + 1 == k, t, 0.0)
    out[..., -1] = forward
    return out


def whole_albedo(coeffs, rd, theta_i, *, eta: float = ETA_SKIN, weighting_scale: float = 1.0,
                 alpha_prime=None) -> np.ndarray:
    """Directional albedo of a texel's whole reflectance: the oil layer plus the subsurface term.

    ``coeffs`` (N, 6) over :func:`oil_basis`, ``rd`` (N, 3) the true diffuse
    reflectance; at incidences ``theta_i`` (M,) radians: ``(M, N, 3)`` of
    ``sum_k c_k a_k(theta_i) + Ft(eta, theta_i) a(alpha', theta_i) Rd``: the
    subsurface term under the normalised weighting (``weighting_scale``
    times that under another), with the angular weighting's incidence gain
    ``a`` (:func:`faceskin.model.angular.incidence_gain`) where
    ``alpha_prime`` (N, 3) is given. ``a_k`` is the lobes' own albedo
    (half-vector quadrature, 64 x 128).
    """
    theta = np.atleast_1d(np.asarray(theta_i, dtype=np.float64))
    a = directional_albedo(oil_basis(), theta, n=64)
    c = np.asarray(coeffs, dtype=np.float64)
    surface = np.einsum("mk,nk->mn", a.reshape(theta.size, -1), c)
    ft = fresnel_transmittance(np.cos(theta), eta)[:, None, None]
    if alpha_prime is not None:
        ft = ft * incidence_gain(np.asarray(alpha_prime)[None], np.cos(theta)[:, None, None], eta)
    return surface[..., None] + weighting_scale * ft * np.asarray(rd, np.float64)[None]
