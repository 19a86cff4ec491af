"""Translucency statistics of a database: the layout of Weyrich et al. 2006 Table 2 (§10.3).

The paper measures ``sigma_tr`` (mm^-1) with the contact sensor at three
points, cheek, forehead and below the chin (neck), and reports its mean and
variance over dataset B per channel. Here ``sigma_tr = 1 / translucency`` of
the model's map; per face the *region mean* is the mean of ``sigma_tr`` over
the skin texels whose region weight exceeds 0.5 (:func:`region_sigma_tr`);
across faces (:func:`table2`) the mean, the variance (population,
``ddof = 0``: the faces are the population analysed) and the standard
deviation of those region means. A face without texels in a region is left
out of that region's statistics (its count is reported).

The faces of lowest and highest translucency (Figure 17) are ranked by the
mean over the three channels of the face's mean ``sigma_tr`` over all its
skin texels (:func:`face_sigma_tr`).
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import InputError

__all__ = ["REGION_THRESHOLD", "TABLE2_REGIONS", "face_sigma_tr", "region_sigma_tr", "table2"]

TABLE2_REGIONS = {"cheek": "cheeks", "forehead": "forehead", "neck": "neck"}
"""Table 2's columns and the region weight each reads."""
REGION_THRESHOLD = 0.5
"""A texel belongs to a region where the region's weight exceeds this."""


def _sigma(translucency, mask) -> np.ndarray:
    t = np.asarray(translucency, dtype=np.float64)
    if t.ndim != 3 or t.shape[2] != 3 or np.shape(mask) != t.shape[:2]:
        raise InputError(f"translucency must be (H, W, 3) with an (H, W) mask, got {t.shape}, {np.shape(mask)}")
    v = t[np.asarray(mask, dtype=bool)]
    v = v[(v > 0).all(axis=1) & np.isfinite(v).all(axis=1)]
    return (1.0 / v).mean(axis=0) if v.size else np.full(3, np.nan)


def face_sigma_tr(translucency, skin) -> np.ndarray:
    """``(3,)`` mean ``sigma_tr`` (mm^-1) over a face's skin texels."""
    return _sigma(translucency, skin)


def region_sigma_tr(translucency, skin, weights: dict, *, regions=TABLE2_REGIONS,
                    threshold: float = REGION_THRESHOLD) -> dict[str, np.ndarray]:
    """Per Table 2 column, the ``(3,)`` mean ``sigma_tr`` over skin texels with region weight > ``threshold``.

    ``weights`` maps region names (:data:`TABLE2_REGIONS` values) to ``(H, W)``
    weights; NaN where a region has no texel.
    """
    skin = np.asarray(skin, dtype=bool)
    out = {}
    for column, name in regions.items():
        if name not in weights:
            raise InputError(f"no region weight {name!r} for Table 2's {column!r} (have {sorted(weights)})")
        out[column] = _sigma(translucency, skin & (np.asarray(weights[name]) > threshold))
    return out


def table2(per_face) -> dict:
    """Mean, variance (ddof 0) and std across faces of per-face region means ``(F, 3)`` (NaN rows skipped)."""
    v = np.asarray(per_face, dtype=np.float64).reshape(-1, 3)
    v = v[np.isfinite(v).all(axis=1)]
    if v.shape[0] == 0:
        nan = [float("nan")] * 3
        return {"mean": nan, "var": nan, "std": nan, "n_faces": 0}
    return {"mean": v.mean(axis=0).tolist(), "var": v.var(axis=0).tolist(), "std": v.std(axis=0).tolist(),
            "n_faces": int(v.shape[0])}
