"""Statistics over the faces' albedo histograms: PCA, and a nearest-centroid classification of skin type (§10.2).

The paper stores each face's (or region's) histogram vector ``H`` (256 x 31 x
3) as a row of a matrix ``M_h`` and runs PCA on it; every point of the reduced
space "corresponds to the albedo of a particular person". Here the rows are
the *normalised* histograms (each band and channel scaled to sum 1,
:func:`faceskin.analysis.histograms.normalize_histograms`, so that maps of
different sizes and faces of different skin areas compare), flattened
(:func:`histogram_pca`, scikit-learn's PCA).

How much of a face's skin type the histograms carry is measured by a
nearest-centroid classifier (scikit-learn's ``NearestCentroid``, Euclidean)
of the Fitzpatrick *group* -- I-II, III-IV, V-VI (:func:`fitzpatrick_group`) --
on the normalised vectors, with leave-one-out accuracy
(:func:`nearest_centroid_loo`): each face is classified by the centroids of
all the others.
"""

from __future__ import annotations

import numpy as np

from faceskin.errors import InputError

__all__ = ["FITZPATRICK_GROUPS", "cumulative_histograms", "fitzpatrick_group", "histogram_pca", "nearest_centroid_loo"]

FITZPATRICK_GROUPS = {"I": "I-II", "II": "I-II", "III": "III-IV", "IV": "III-IV", "V": "V-VI", "VI": "V-VI"}
"""Fitzpatrick type -> the group classified."""


def fitzpatrick_group(fitzpatrick_type: str) -> str:
    """``"I".."VI"`` -> ``"I-II"``, ``"III-IV"`` or ``"V-VI"``."""
    try:
        return FITZPATRICK_GROUPS[str(fitzpatrick_type).upper()]
    except KeyError:
        raise InputError(f"not a Fitzpatrick type (I-VI): {fitzpatrick_type!r}") from None


def histogram_pca(vectors, *, n_components: int = 5, seed: int = 0) -> dict:
    """PCA of the rows of ``vectors (F, D)``: ``{"scores" (F, c), "explained_variance_ratio" (c,), "components" (c, D), "mean" (D,)}``."""
    from sklearn.decomposition import PCA

    X = np.asarray(vectors, dtype=np.float64).reshape(len(vectors), -1)
    if X.shape[0] < 2:
        raise InputError(f"PCA over faces needs at least 2 faces, got {X.shape[0]}")
    c = max(1, min(int(n_components), X.shape[0] - 1, X.shape[1]))
    if not np.any(X != X[0]):  # identical faces: no variance to explain
        return {"scores": np.zeros((X.shape[0], c)), "explained_variance_ratio": np.zeros(c),
                "components": np.zeros((c, X.shape[1])), "mean": X[0].copy()}
    pca = PCA(n_components=c, svd_solver="full", random_state=seed).fit(X)
    return {"scores": pca.transform(X), "explained_variance_ratio": pca.explained_variance_ratio_,
            "components": pca.components_, "mean": pca.mean_}


def cumulative_histograms(H) -> np.ndarray:
    """Normalised histograms ``(F, 256, n_bands, 3)`` as their cumulative distributions along the bins.

    ``C[f, i] = sum_{j <= i} H[f, j]``: the same information as ``H``, in a
    space where the Euclidean distance of two faces grows with the shift
    between their distributions (the L2 distance of two CDFs, a
    Cramer-von Mises distance), so PCA and nearest centroids see a
    change of mean colour, which the L2 distance of two histograms does
    not once they stop overlapping.
    """
    h = np.asarray(H, dtype=np.float64)
    if h.ndim < 2:
        raise InputError(f"histograms must be (F, bins, ...), got shape {h.shape}")
    return np.cumsum(h, axis=1)


def nearest_centroid_loo(vectors, labels) -> dict:
    """Leave-one-out nearest-centroid classification of ``labels`` from ``vectors (F, D)``.

    Faces whose label is unique (no other face to form its centroid) are
    still classified (they cannot be right) and counted. Returns
    ``{"accuracy", "n_faces", "predictions", "labels", "classes", "confusion"}``
    (``confusion[i][j]``: faces of ``classes[i]`` predicted ``classes[j]``).
    """
    import warnings

    from sklearn.neighbors import NearestCentroid

    X = np.asarray(vectors, dtype=np.float64).reshape(len(vectors), -1)
    y = np.asarray([str(v) for v in labels])
    if X.shape[0] != y.size or y.size < 3:
        raise InputError(f"classification needs >= 3 labelled faces, got {X.shape[0]} vectors, {y.size} labels")
    classes = sorted(set(y.tolist()))
    if len(classes) < 2:
        raise InputError(f"classification needs at least two classes, got {classes}")
    pred = []
    for i in range(y.size):
        keep = np.arange(y.size) != i
        if len(set(y[keep].tolist())) < 2:
            pred.append(y[keep][0])
            continue
        with warnings.catch_warnings():  # sklearn's (unused) per-feature deviations divide by zero on
            warnings.simplefilter("ignore")  # histogram bins that are empty in every face of a class
            pred.append(str(NearestCentroid().fit(X[keep], y[keep]).predict(X[i:i + 1])[0]))
    pred = np.asarray(pred)
    confusion = [[int(((y == a) & (pred == b)).sum()) for b in classes] for a in classes]
    return {"accuracy": float((pred == y).mean()), "n_faces": int(y.size), "predictions": pred.tolist(),
            "labels": y.tolist(), "classes": classes, "confusion": confusion}
