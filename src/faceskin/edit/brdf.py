"""Surface-BRDF edits: a combination of trait vectors added to the per-texel coefficients (§11).

The trait combination ``d = (sum_t w_t u_t) N`` is a change of the full-basis
coefficients (:func:`faceskin.analysis.trait_vectors.delta_coefficients`:
``u_t`` the trait vectors in the database's NMF space, ``N`` its NMF
components). A model whose basis *is* the full basis (same names, same fit
space) adds it as it is; a fitted model over ``k`` NMF BRDFs ``t'_j = sum_K
H_jK t_K`` (``basis.metadata["nmf_H"]``) adds the least-squares change of its
own coefficients, ``d' = argmin ||d' H - d||`` (the part of ``d`` its basis
can express). Per texel, with the region weight ``r`` (1 for the whole face):

    c' = project(c + r d'),

``project`` clamping at 0 and scaling the texel down where its surface term
would reflect more than it receives (:func:`faceskin.model.energy.energy_project`:
``max_theta Fr(theta) ∫ fs cos <= 1``). Only texels with ``r > 0`` change.
"""

from __future__ import annotations

import numpy as np

from faceskin.analysis.trait_vectors import TraitVectors, delta_coefficients
from faceskin.errors import InputError
from faceskin.model.energy import energy_project
from faceskin.model.skin import SkinModel

__all__ = ["coefficient_change", "edit_coefficients"]


def coefficient_change(model: SkinModel, tv: TraitVectors, weights: dict) -> np.ndarray:
    """The change ``(n_basis,)`` of ``model``'s coefficients for the trait combination (module docstring)."""
    d = delta_coefficients(tv, weights)
    b = model.basis
    if b.space != tv.space:
        raise InputError(f"the model's fit space is {b.space!r}, the database's {tv.space!r}")
    if tuple(b.names) == tuple(tv.basis_names):
        return d
    H = b.metadata.get("nmf_H") if isinstance(b.metadata, dict) else None
    if H is None or tuple(b.metadata.get("nmf_source_names", ())) != tuple(tv.basis_names):
        raise InputError("the model's basis is neither the database's full basis nor an NMF basis over it")
    H = np.asarray(H, dtype=np.float64)
    return np.linalg.lstsq(H.T, d, rcond=None)[0]


def edit_coefficients(model: SkinModel, tv: TraitVectors, weights: dict, *, region_weight=None
                      ) -> tuple[np.ndarray, int]:
    """Edited coefficient maps ``(H, W, n_basis)`` float32 and how many texels the energy bound scaled."""
    c = np.asarray(model.coeffs, dtype=np.float64)
    d = coefficient_change(model, tv, weights)
    r = np.ones(c.shape[:2]) if region_weight is None else np.clip(np.asarray(region_weight, dtype=np.float64), 0, 1)
    if r.shape != c.shape[:2]:
        raise InputError(f"region weight {r.shape} does not match the maps {c.shape[:2]}")
    out = np.asarray(model.coeffs, dtype=np.float32).copy()
    sel = r > 0
    if not sel.any() or not np.any(d):
        return out, 0
    new = c[sel] + r[sel][:, None] * d[None]
    proj, n = energy_project(new, model.basis, eta=model.eta, surface_fresnel=model.surface_fresnel)
    out[sel] = proj
    return out, n
