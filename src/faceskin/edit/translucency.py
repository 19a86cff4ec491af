"""Translucency edits (beyond the paper, which keeps translucency constant): a trait combination or a plain scale.

The translucency map holds ``1/sigma_tr`` (mm). A trait combination scales
``sigma_tr`` per channel by ``exp(sum_t w_t dlog_t)``, ``dlog_t`` the difference
of the logarithms of the group means of ``sigma_tr``
(:func:`faceskin.analysis.trait_vectors.sigma_tr_ratio`), so it stays positive.
With the face's region weights (``cheeks``, ``forehead``, ``neck``) each texel
takes the Table 2 regions' own differences, blended by its weights, and the
whole skin's for the rest:

    log f(x) = sum_r g_r(x) dlog_r + (1 - sum_r g_r(x)) dlog_skin,
    g_r = w_r / max(1, sum_r w_r);

a plain per-channel scale ``s`` multiplies the translucency map itself
(``s > 0``: 2 makes that channel twice as translucent). Both apply where the
region weight is positive, blended by it: ``t' = t f^r``.
"""

from __future__ import annotations

import numpy as np

from faceskin.analysis.trait_vectors import TraitVectors, sigma_tr_ratio
from faceskin.errors import InputError

__all__ = ["TABLE2_WEIGHTS", "edit_translucency"]


TABLE2_WEIGHTS = {"cheek": "cheeks", "forehead": "forehead", "neck": "neck"}
"""Table 2's regions and the face region weight each reads."""


def edit_translucency(translucency, *, tv: TraitVectors | None = None, weights: dict | None = None,
                      scale=None, region_weight=None, face_weights: dict | None = None) -> np.ndarray:
    """Edited translucency map ``(H, W, 3)`` float32 (module docstring).

    ``face_weights``: the face's region weights (:func:`faceskin.edit.regions.face_region_weights`),
    for the per-region trait differences; without them the whole skin's apply everywhere.
    """
    t = np.asarray(translucency, dtype=np.float64)
    if t.ndim != 3 or t.shape[2] != 3:
        raise InputError(f"translucency must be (H, W, 3), got {t.shape}")
    factor = np.ones(t.shape)
    if weights:
        if tv is None:
            raise InputError("a translucency edit by traits needs the database's trait vectors")
        log_skin = np.log(sigma_tr_ratio(tv, weights, "skin"))
        log_f = np.broadcast_to(log_skin, t.shape).copy()
        if face_weights is not None:
            g = {r: np.clip(np.asarray(face_weights[w], dtype=np.float64), 0, 1)
                 for r, w in TABLE2_WEIGHTS.items() if r in tv.sigma_regions and w in face_weights}
            if g:
                total = sum(g.values())
                norm = np.maximum(total, 1.0)
                log_f = (1.0 - total / norm)[..., None] * log_skin
                for r, gr in g.items():
                    log_f = log_f + (gr / norm)[..., None] * np.log(sigma_tr_ratio(tv, weights, r))
        factor = np.exp(-log_f)  # translucency = 1 / sigma_tr
    if scale is not None:
        s = np.asarray(scale, dtype=np.float64).reshape(-1)
        if s.size != 3 or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise InputError(f"the translucency scale must be three positive numbers r,g,b, got {list(s)}")
        factor = factor * s
    r = np.ones(t.shape[:2]) if region_weight is None else np.clip(np.asarray(region_weight, dtype=np.float64), 0, 1)
    out = t * factor ** r[..., None]
    return out.astype(np.float32)
