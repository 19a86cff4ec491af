"""A subject's translucency: ``sigma_tr`` drawn at three sites (Weyrich et al. 2006 Table 2), spread over the face.

The paper measures the translucency ``1/sigma_tr`` with a contact sensor at
the cheek, the forehead and below the chin (PAPER.md §5, §7). A synthetic
subject draws its ``sigma_tr`` at those three sites from the table's
statistics (:func:`sample_sigma_tr`) and spreads them over the face by
Shepard interpolation of the 3D distances to the landmarks
(:func:`translucency_at`).

References
----------
.. [1] T. Weyrich et al., "Analysis of human faces using a measurement-based
   skin reflectance model", SIGGRAPH 2006, Table 2 (PAPER.md §7).
"""

from __future__ import annotations

import numpy as np
from scipy.stats import truncnorm

from faceskin.errors import InputError
from faceskin.synth.face import FaceLandmarks

__all__ = ["SIGMA_TR_TABLE2", "sample_sigma_tr", "translucency_at"]

SIGMA_TR_TABLE2 = {
    "mean": {"cheek": (0.5572, 0.9751, 1.5494), "forehead": (0.5443, 0.9831, 1.5499),
             "neck": (0.6911, 1.2488, 1.9159)},
    "var": {"cheek": (0.1727, 0.2089, 0.1881), "forehead": (0.0756, 0.1696, 0.2607),
            "neck": (0.2351, 0.3686, 0.4230)},
    "min": (0.3558, 0.7932, 1.5173),
    "max": (0.9171, 1.5682, 1.6569),
}
"""``sigma_tr`` (mm^-1, RGB) over dataset B, Weyrich et al. 2006 Table 2 (PAPER.md §7)."""
_SITES = ("cheek", "forehead", "neck")  # of SIGMA_TR_TABLE2; the neck is measured below the chin


def sample_sigma_tr(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draw one subject's ``sigma_tr`` (mm^-1, RGB) at the cheek, forehead and neck.

    Each site and channel is a normal distribution with the mean and variance
    ("var" column, taken as the variance) of PAPER.md Table 2, truncated to
    the table's overall [min, max] of that channel (rejection-free: the
    inverse-CDF of the truncated normal), so every value lies inside the
    reported range.

    Returns
    -------
    dict "cheek", "forehead", "neck" -> (3,) float64
    """
    lo = np.array(SIGMA_TR_TABLE2["min"])
    hi = np.array(SIGMA_TR_TABLE2["max"])
    out = {}
    for site in _SITES:
        mean = np.array(SIGMA_TR_TABLE2["mean"][site])
        sd = np.sqrt(np.array(SIGMA_TR_TABLE2["var"][site]))
        a, b = (lo - mean) / sd, (hi - mean) / sd
        u = rng.uniform(size=3)
        out[site] = np.clip(truncnorm.ppf(u, a, b, loc=mean, scale=sd), lo, hi)
    return out


def translucency_at(points, landmarks: FaceLandmarks, sites: dict) -> np.ndarray:
    """``1/sigma_tr`` (mm, RGB) at face points: Shepard interpolation (power 4) of the three sites' ``sigma_tr``.

    Weights ``w_i = 1 / (d_i^2 + (5 mm)^2)^2`` of the 3D distances to the
    cheek (nearer of the two), forehead and below-chin landmarks; a convex
    combination, so the result stays within the sites' range.

    Parameters
    ----------
    points : (N, 3) array_like, mm
    landmarks : FaceLandmarks
    sites : dict "cheek", "forehead", "neck" -> (3,) array_like, mm^-1
        A subject's ``sigma_tr`` (:func:`sample_sigma_tr`).

    Returns
    -------
    (N, 3) float64 ndarray, mm
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    if not isinstance(landmarks, FaceLandmarks):
        raise InputError(f"landmarks must be a FaceLandmarks, got {type(landmarks).__name__}")
    missing = [k for k in _SITES if k not in sites]
    if missing:
        raise InputError(f"sites lacks {missing} (needs {list(_SITES)})")
    d_cheek = np.minimum(np.linalg.norm(points - landmarks.cheek_left, axis=1),
                         np.linalg.norm(points - landmarks.cheek_right, axis=1))
    d = np.stack([d_cheek, np.linalg.norm(points - landmarks.forehead, axis=1),
                  np.linalg.norm(points - landmarks.below_chin, axis=1)], axis=1)
    w = 1.0 / (d ** 2 + 25.0) ** 2
    w /= w.sum(axis=1, keepdims=True)
    s = np.stack([sites["cheek"], sites["forehead"], sites["neck"]])  # (3 sites, 3 channels)
    return 1.0 / (w @ s)
