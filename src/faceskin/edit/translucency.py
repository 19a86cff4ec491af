"""Translucency edits (beyond the paper, which keeps translucency constant): a trait combination or a plain scale.

The translucency map holds ``1/sigma_tr`` (mm). A trait combination scales
``sigma_tr`` per channel by ``exp(sum_t w_t dlog_t)``, ``dlog_t`` the difference
of the logarithms of the group means of ``sigma_tr``
(:func:`faceskin.analysis.trait_vectors.sigma_tr_ratio`), so it stays positive;
a plain per-channel scale ``s`` multiplies the translucency map itself
(``s > 0``: 2 makes that channel twice as translucent). Both apply where the
region weight is positive, blended by it: ``t' = t f^r``.
"""

from __future__ import annotations

import numpy as np

from faceskin.analysis.trait_vectors import TraitVectors, sigma_tr_ratio
from faceskin.errors import InputError

__all__ = ["edit_translucency"]


def edit_translucency(translucency, *, tv: TraitVectors | None = None, weights: dict | None = None,
                      scale=None, region_weight=None) -> np.ndarray:
    """Edited translucency map ``(H, W, 3)`` float32 (module docstring)."""
    t = np.asarray(translucency, dtype=np.float64)
    if t.ndim != 3 or t.shape[2] != 3:
        raise InputError(f"translucency must be (H, W, 3), got {t.shape}")
    factor = np.ones(3)
    if weights:
        if tv is None:
            raise InputError("a translucency edit by traits needs the database's trait vectors")
        factor = factor / sigma_tr_ratio(tv, weights)
    if scale is not None:
        s = np.asarray(scale, dtype=np.float64).reshape(-1)
        if s.size != 3 or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise InputError(f"the translucency scale must be three positive numbers r,g,b, got {list(s)}")
        factor = factor * s
    r = np.ones(t.shape[:2]) if region_weight is None else np.clip(np.asarray(region_weight, dtype=np.float64), 0, 1)
    out = t * factor[None, None, :] ** r[..., None]
    return out.astype(np.float32)
