"""Trait vectors of a face database (Weyrich et al. 2006 §11): mean of the faces with a trait minus those without.

Traits are binary labels of the faces (:func:`trait_membership`), read from
the labels of :func:`faceskin.experiments.population_analysis.face_labels`:

==================  ==========================================================
label               traits
==================  ==========================================================
condition           ``normal``, ``cold``, ``hot``, ``sweat``, ``lotion``, ``makeup``, ``powder``
gender              ``male``, ``female``
group               ``caucasian``, ``asian``, ``asian-subcontinental``
fitzpatrick         ``type-I`` .. ``type-VI``
fitzpatrick_group   ``types-I-II``, ``types-III-IV``, ``types-V-VI``
age                 ``age-20s``, ``age-30s``, ... (decades)
==================  ==========================================================

A trait is kept when at least one face has it and one does not. For trait
``t`` with member faces ``T`` and the others ``T'``, in each of three spaces:

* **albedo** (PCA of the histograms, §10.2): the normalised histograms ``H``
  (each band and channel sums to 1) of the whole skin and of the beard /
  no-beard regions, flattened, have a PCA per region with every component
  the faces span (``min(F - 1, 32)``, scikit-learn); the trait vector is
  ``v_t = mean_T s - mean_T' s`` of the faces' scores ``s``. Back in
  histogram space (:func:`delta_histogram`), ``dH = sum_t w_t P^T v_t``,
  which with all components is exactly the difference of the group means
  of ``H``.
* **albedo, quantiles** (what the editor uses): the same difference of
  group means taken over the faces' *quantile functions*
  ``Q(p) = C^{-1}(p)`` (in bins, at ``p = (j + 1/2) / 256``,
  :func:`histogram_quantiles`) instead of the histograms themselves
  (``quantile_vectors``). Adding histogram differences moves mass without
  moving it: a face of one skin type plus "type VI minus the rest" has two
  bumps, its own and the target's, a histogram no albedo map has and no
  matching reaches in every band at once; adding quantile differences moves
  each bump (displacement interpolation) -- :func:`delta_quantiles`.
* **albedo, location and scale** (what the editor uses): per band and
  channel, the difference of group means of each face's location
  ``m = mean_p Q(p)`` (bins) and log-scale ``log s``, ``s = std_p Q(p)``
  (the mean and standard deviation of the band's distribution;
  :func:`quantile_moments`), ``location_vectors`` and ``log_scale_vectors``
  (:func:`delta_moments`); a face with an empty histogram (no beard) is left
  out of its group's mean. The editor moves each band of the source by
  these and keeps the band's standardised shape (its quantile function up to
  an affine map, :func:`faceskin.edit.albedo.albedo_target`): the shape
  differences that the quantile vectors add can only be imposed by a curved
  monotone map of the image, which folds new contours into the finest bands
  (``docs/experiments.md``, Editing).
* **BRDF** (NMF of the coefficients, §10.1): the database's NMF basis is
  scikit-learn's NMF (``k`` components: the level-off ``k`` of the database
  curve) of the pooled full-basis coefficient vectors sampled on every face;
  each face's vectors are projected onto it with the components fixed
  (``non_negative_factorization(update_H=False)``: non-negative least
  squares for ``W``), the face's mean NMF coefficients ``m_f = mean W_f``, and
  ``u_t = mean_T m - mean_T' m``. In the full basis (:func:`delta_coefficients`)
  the trait moves a texel by ``sum_t w_t u_t N`` (``N`` the NMF components).
* **translucency** (beyond the paper): the per-face means of ``sigma_tr``
  (mm^-1) over the whole skin and the Table 2 regions (cheek, forehead,
  neck); the trait vector is the difference of the group means, and of the
  group means' logarithms (:func:`sigma_tr_ratio` uses the latter so that
  ``sigma_tr`` stays positive: ``sigma' = sigma exp(sum_t w_t dlog_t)``).

Everything the editor needs -- the vectors, the PCA and NMF bases, the
histogram edges and the colour space -- is one ``traits.npz``
(:func:`write_trait_vectors`, :func:`read_trait_vectors`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from faceskin.analysis.histograms import ColorSpace, normalize_histograms
from faceskin.errors import InputError
from faceskin.io.atomic import atomic_file

__all__ = ["HIST_REGIONS", "MAX_PCA_COMPONENTS", "TRAITS_FORMAT", "TraitVectors", "check_trait_weights",
           "PCA_KEYS", "compute_trait_vectors", "delta_coefficients", "delta_histogram", "delta_moments",
           "delta_quantiles", "histogram_quantiles", "quantile_moments", "nmf_coefficients", "histogram_scores",
           "read_trait_vectors", "sigma_tr_ratio", "trait_membership", "write_trait_vectors"]

HIST_REGIONS = ("skin", "beard", "no_beard")
"""The histogram regions with a PCA of their own (the analysis' ``H_<region>``)."""
MAX_PCA_COMPONENTS = 32
"""At most this many PCA components per region (the faces span at most ``F - 1``)."""
TRAITS_FORMAT = "faceskin.traits/2"


@dataclass
class TraitVectors:
    """Trait vectors of a database and the bases they live in (module docstring).

    Attributes
    ----------
    face_ids : list of str
    names : list of str, the traits
    membership : (F, T) bool, face has trait
    pca : dict region -> {"mean" (D,), "components" (c, D), "scores" (F, c), "vectors" (T, c),
          "quantile_vectors" (T, 256, n_bands, 3), "location_vectors" (T, n_bands, 3),
          "log_scale_vectors" (T, n_bands, 3)}
    nmf_components : (k, K) float64, the database's NMF basis over the full basis ``basis_names``
    nmf_face_means : (F, k) float64
    nmf_vectors : (T, k) float64
    basis_names : list of str
    space : str, the coefficients' fit space
    sigma_regions : list of str, ``["skin", "cheek", "forehead", "neck"]``
    sigma_face_means : (F, R, 3) float64, mm^-1
    sigma_vectors : (T, R, 3) float64, mm^-1 (difference of group means)
    sigma_log_vectors : (T, R, 3) float64 (difference of the logarithms of the group means)
    edges : (n_bands, 3, 257) float64, the histograms' bin edges
    color_space : ColorSpace
    band_names : list of str
    meta : dict (beard threshold, NMF k, provenance)
    """

    face_ids: list
    names: list
    membership: np.ndarray
    pca: dict
    nmf_components: np.ndarray
    nmf_face_means: np.ndarray
    nmf_vectors: np.ndarray
    basis_names: list
    space: str
    sigma_regions: list
    sigma_face_means: np.ndarray
    sigma_vectors: np.ndarray
    sigma_log_vectors: np.ndarray
    edges: np.ndarray
    color_space: ColorSpace
    band_names: list
    meta: dict = field(default_factory=dict)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise InputError(f"unknown trait {name!r}; this database's traits: {', '.join(self.names)}") from None

    def summary(self) -> dict:
        """JSON-able: each trait's number of faces with it, and the vector norms."""
        out = {}
        for t, name in enumerate(self.names):
            out[name] = {"n_with": int(self.membership[:, t].sum()),
                         "n_without": int((~self.membership[:, t]).sum()),
                         "nmf_norm": float(np.linalg.norm(self.nmf_vectors[t])),
                         "hpca_norm": {r: float(np.linalg.norm(p["vectors"][t])) for r, p in self.pca.items()},
                         "sigma_tr_skin_diff": self.sigma_vectors[t, 0].tolist()}
        return out


PCA_KEYS = ("mean", "components", "scores", "vectors", "quantile_vectors", "location_vectors", "log_scale_vectors")
"""The arrays of each histogram region's statistics (``TraitVectors.pca[region]``)."""


def _age_band(age) -> str | None:
    if age is None:
        return None
    return f"age-{int(age) // 10 * 10}s"


def trait_membership(labels: list) -> tuple[list, np.ndarray]:
    """Trait names and the ``(F, T)`` membership matrix from per-face label dicts (module docstring table)."""
    per_face = []
    for lab in labels:
        names = set()
        for key in ("condition", "gender", "group"):
            if lab.get(key) is not None:
                names.add(str(lab[key]).lower())
        if lab.get("fitzpatrick") is not None:
            names.add(f"type-{lab['fitzpatrick']}")
        if lab.get("fitzpatrick_group") is not None:
            names.add(f"types-{lab['fitzpatrick_group']}")
        band = _age_band(lab.get("age"))
        if band is not None:
            names.add(band)
        per_face.append(names)
    every = sorted(set().union(*per_face)) if per_face else []
    F = len(labels)
    m = np.array([[n in s for n in every] for s in per_face], dtype=bool).reshape(F, len(every))
    keep = [j for j in range(len(every)) if 0 < m[:, j].sum() < F]
    return [every[j] for j in keep], m[:, keep]


def _group_difference(x: np.ndarray, member: np.ndarray) -> np.ndarray:
    """``mean x[member] - mean x[~member]`` along the first axis (0 where a side is empty)."""
    if member.all() or not member.any():
        return np.zeros(x.shape[1:])
    return x[member].mean(axis=0) - x[~member].mean(axis=0)


def _nan_group_difference(x: np.ndarray, member: np.ndarray) -> np.ndarray:
    """:func:`_group_difference` over the faces where ``x`` is finite (0 where a side has none)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN side: no face of it has the region
        d = np.nanmean(x[member], axis=0) - np.nanmean(x[~member], axis=0)
    return np.where(np.isfinite(d), d, 0.0)


def _pca(X: np.ndarray, seed: int) -> dict:
    from sklearn.decomposition import PCA

    c = max(1, min(X.shape[0] - 1, MAX_PCA_COMPONENTS, X.shape[1]))
    if X.shape[0] < 2 or not np.any(X != X[0]):
        return {"mean": X.mean(axis=0), "components": np.zeros((c, X.shape[1])), "scores": np.zeros((X.shape[0], c))}
    pca = PCA(n_components=c, svd_solver="full", random_state=seed).fit(X)
    return {"mean": pca.mean_, "components": pca.components_, "scores": pca.transform(X)}


def _nmf_basis(X: np.ndarray, k: int, seed: int) -> np.ndarray:
    from sklearn.decomposition import NMF
    from sklearn.exceptions import ConvergenceWarning

    k = max(1, min(int(k), *X.shape))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model = NMF(n_components=k, init="nndsvda", solver="cd", max_iter=400, tol=1e-4, random_state=seed).fit(X)
    return np.asarray(model.components_, dtype=np.float64)


def _nmf_project(X: np.ndarray, components: np.ndarray) -> np.ndarray:
    """Non-negative ``W`` of ``X ~ W N`` with the components ``N`` fixed."""
    from sklearn.decomposition import non_negative_factorization
    from sklearn.exceptions import ConvergenceWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        W, _, _ = non_negative_factorization(np.ascontiguousarray(X, dtype=np.float64), H=components,
                                             n_components=components.shape[0], init="custom",
                                             update_H=False, solver="cd", max_iter=400, tol=1e-6)
    return W


def compute_trait_vectors(face_ids, labels, *, histograms: dict, coeff_samples, basis_names, space: str,
                          n_nmf: int, sigma_face_means, sigma_regions, edges, color_space: ColorSpace,
                          band_names, seed: int = 0, nmf_max_points: int = 50_000, meta: dict | None = None
                          ) -> TraitVectors:
    """The trait vectors of a database (module docstring).

    Parameters
    ----------
    face_ids : list of str, F faces
    labels : list of dict, per face (``face_labels``)
    histograms : dict region -> (F, 256, n_bands, 3) counts, regions :data:`HIST_REGIONS`
    coeff_samples : list of (P_f, K) arrays, full-basis coefficient vectors per face
    basis_names, space : the full basis' names and fit space
    n_nmf : int, NMF components of the database basis
    sigma_face_means : (F, R, 3), per-face mean sigma_tr per region (``sigma_regions``)
    edges, color_space, band_names : of the histograms
    """
    ids = list(face_ids)
    F = len(ids)
    names, member = trait_membership(labels)
    if not names:
        raise InputError("the database's faces share every label: no trait has faces with and without it")
    pca = {}
    for region in HIST_REGIONS:
        if region not in histograms:
            continue
        X = normalize_histograms(histograms[region]).reshape(F, -1)
        p = _pca(X, seed)
        p["vectors"] = np.stack([_group_difference(p["scores"], member[:, t]) for t in range(len(names))])
        Q = histogram_quantiles(histograms[region])
        p["quantile_vectors"] = np.stack([_group_difference(Q, member[:, t]) for t in range(len(names))])
        loc, log_scale = quantile_moments(histograms[region])
        p["location_vectors"] = np.stack([_nan_group_difference(loc, member[:, t]) for t in range(len(names))])
        p["log_scale_vectors"] = np.stack([_nan_group_difference(log_scale, member[:, t])
                                           for t in range(len(names))])
        pca[region] = p
    pooled = np.concatenate([np.asarray(c, dtype=np.float64) for c in coeff_samples])
    if pooled.shape[0] > nmf_max_points:
        rows = np.sort(np.random.default_rng([seed, 2]).choice(pooled.shape[0], nmf_max_points, replace=False))
        pooled = pooled[rows]
    if not (pooled > 0).any():  # sklearn's NMF raises a bare ValueError ("full of zeros") on this
        raise InputError(f"the faces' BRDF coefficients are zero on every sampled skin texel (basis "
                         f"{', '.join(map(str, basis_names[:4]))}{' ...' if len(basis_names) > 4 else ''}): "
                         "no NMF basis and no BRDF trait can be computed from this database")
    comps = _nmf_basis(np.maximum(pooled, 0.0), n_nmf, seed)
    face_means = np.stack([_nmf_project(np.maximum(c, 0.0), comps).mean(axis=0) for c in coeff_samples])
    nmf_vectors = np.stack([_group_difference(face_means, member[:, t]) for t in range(len(names))])
    sig = np.asarray(sigma_face_means, dtype=np.float64)
    sig_v = np.stack([_group_difference(sig, member[:, t]) for t in range(len(names))])
    logs = []
    for t in range(len(names)):
        with np.errstate(invalid="ignore", divide="ignore"):
            a = np.nanmean(sig[member[:, t]], axis=0)
            b = np.nanmean(sig[~member[:, t]], axis=0)
            d = np.log(a) - np.log(b)
        logs.append(np.where(np.isfinite(d), d, 0.0))
    return TraitVectors(face_ids=ids, names=names, membership=member, pca=pca, nmf_components=comps,
                        nmf_face_means=face_means, nmf_vectors=nmf_vectors, basis_names=list(basis_names),
                        space=str(space), sigma_regions=list(sigma_regions), sigma_face_means=sig,
                        sigma_vectors=np.nan_to_num(sig_v), sigma_log_vectors=np.stack(logs),
                        edges=np.asarray(edges, dtype=np.float64), color_space=color_space,
                        band_names=list(band_names), meta=dict(meta or {}, n_nmf=int(comps.shape[0])))


def nmf_coefficients(tv: TraitVectors, coefficients) -> np.ndarray:
    """Full-basis coefficient vectors ``(N, K)`` projected onto the database's NMF basis, ``(N, k)`` (non-negative)."""
    X = np.asarray(coefficients, dtype=np.float64).reshape(-1, tv.nmf_components.shape[1])
    return _nmf_project(np.maximum(X, 0.0), tv.nmf_components)


def check_trait_weights(weights: dict, names) -> dict:
    """``{trait: w}`` checked: known traits, each ``w`` in [-1, 1], ``sum |w| <= 1`` (a convex combination)."""
    names = list(names)
    out = {}
    for t, w in dict(weights).items():
        if t not in names:
            raise InputError(f"unknown trait {t!r}; this database's traits: {', '.join(names)}")
        w = float(w)
        if not np.isfinite(w) or abs(w) > 1.0:
            raise InputError(f"trait weight {t}={w} is outside [-1, 1]")
        out[t] = w
    total = sum(abs(w) for w in out.values())
    if total > 1.0 + 1e-9:
        raise InputError(f"the trait weights' absolute values sum to {total:.3g}; a convex combination allows at most 1")
    return out


def _combination(tv: TraitVectors, weights: dict, vectors: np.ndarray) -> np.ndarray:
    w = check_trait_weights(weights, tv.names)
    out = np.zeros(vectors.shape[1:])
    for t, wt in w.items():
        out = out + wt * vectors[tv.index(t)]
    return out


def histogram_scores(tv: TraitVectors, H, region: str = "skin") -> np.ndarray:
    """PCA scores ``(c,)`` of one face's histograms ``H (256, n_bands, 3)`` (counts or normalised) in ``region``'s basis."""
    p = tv.pca[region]
    x = normalize_histograms(H).reshape(-1)
    return p["components"] @ (x - p["mean"])


def delta_histogram(tv: TraitVectors, weights: dict, region: str = "skin") -> np.ndarray:
    """``dH = P^T sum_t w_t v_t`` in normalised-histogram space, ``(256, n_bands, 3)``."""
    if region not in tv.pca:
        raise InputError(f"no histogram PCA for region {region!r}; regions: {', '.join(tv.pca)}")
    p = tv.pca[region]
    d = _combination(tv, weights, p["vectors"]) @ p["components"]
    return d.reshape(256, len(tv.band_names), 3)


def histogram_quantiles(H) -> np.ndarray:
    """Quantile functions ``(..., 256, n_bands, 3)`` in bins (0..256) of histograms ``H (..., 256, n_bands, 3)``.

    ``Q_j = C^{-1}((j + 1/2) / 256)``, ``C`` the cumulative histogram, linear
    within a bin; an empty histogram gives the middle, 128.
    """
    Hn = normalize_histograms(H)
    n = Hn.shape[-3]
    C = np.cumsum(Hn, axis=-3)
    p = (np.arange(n) + 0.5) / n
    flat = np.moveaxis(C, -3, -1).reshape(-1, n)
    out = np.full(flat.shape, n / 2.0)
    for r in range(flat.shape[0]):
        c = np.concatenate([[0.0], flat[r]])
        if c[-1] > 0:
            c = c / c[-1] + 1e-12 * np.arange(n + 1)
            out[r] = np.interp(p, c / c[-1], np.arange(n + 1.0))
    return np.moveaxis(out.reshape(np.moveaxis(C, -3, -1).shape), -1, -3)


def delta_quantiles(tv: TraitVectors, weights: dict, region: str = "skin") -> np.ndarray:
    """``dQ = sum_t w_t (mean_T Q - mean_T' Q)`` ``(256, n_bands, 3)``, in bins (module docstring)."""
    if region not in tv.pca:
        raise InputError(f"no histogram statistics for region {region!r}; regions: {', '.join(tv.pca)}")
    return _combination(tv, weights, tv.pca[region]["quantile_vectors"])


def quantile_moments(H) -> tuple[np.ndarray, np.ndarray]:
    """Location ``mean_p Q`` and log-scale ``log std_p Q`` ``(..., n_bands, 3)`` in bins of histograms ``H (..., 256, n_bands, 3)``.

    Of the quantile functions of :func:`histogram_quantiles` (the mean and
    standard deviation of each band's distribution, linear within a bin);
    NaN for an empty histogram.
    """
    H = np.asarray(H, dtype=np.float64)
    Q = histogram_quantiles(H)
    empty = H.sum(axis=-3) <= 0
    with np.errstate(divide="ignore"):
        log_scale = np.log(Q.std(axis=-3))
    return np.where(empty, np.nan, Q.mean(axis=-3)), np.where(empty, np.nan, log_scale)


def delta_moments(tv: TraitVectors, weights: dict, region: str = "skin") -> tuple[np.ndarray, np.ndarray]:
    """``(sum_t w_t dm_t, sum_t w_t dlog s_t)``, each ``(n_bands, 3)``: location (bins) and log-scale (module docstring)."""
    if region not in tv.pca:
        raise InputError(f"no histogram statistics for region {region!r}; regions: {', '.join(tv.pca)}")
    return (_combination(tv, weights, tv.pca[region]["location_vectors"]),
            _combination(tv, weights, tv.pca[region]["log_scale_vectors"]))


def delta_coefficients(tv: TraitVectors, weights: dict) -> np.ndarray:
    """The full-basis coefficient change ``(K,)`` of the combination: ``(sum_t w_t u_t) N``."""
    return _combination(tv, weights, tv.nmf_vectors) @ tv.nmf_components


def sigma_tr_ratio(tv: TraitVectors, weights: dict, region: str = "skin") -> np.ndarray:
    """Per-channel factor ``exp(sum_t w_t dlog_t)`` ``(3,)`` on ``sigma_tr`` (module docstring)."""
    r = tv.sigma_regions.index(region) if region in tv.sigma_regions else 0
    return np.exp(_combination(tv, weights, tv.sigma_log_vectors[:, r]))


def write_trait_vectors(path, tv: TraitVectors) -> Path:
    """``traits.npz`` (atomic): every array of ``tv`` (module docstring)."""
    import json

    arrays = {"format": np.array(TRAITS_FORMAT), "face_ids": np.array(tv.face_ids), "names": np.array(tv.names),
              "membership": tv.membership, "nmf_components": tv.nmf_components,
              "nmf_face_means": tv.nmf_face_means, "nmf_vectors": tv.nmf_vectors,
              "basis_names": np.array(tv.basis_names), "space": np.array(tv.space),
              "sigma_regions": np.array(tv.sigma_regions), "sigma_face_means": tv.sigma_face_means,
              "sigma_vectors": tv.sigma_vectors, "sigma_log_vectors": tv.sigma_log_vectors, "edges": tv.edges,
              "color_matrix": tv.color_space.matrix, "color_mean": tv.color_space.mean,
              "band_names": np.array(tv.band_names), "meta": np.array(json.dumps(tv.meta)),
              "pca_regions": np.array(list(tv.pca))}
    for region, p in tv.pca.items():
        for key in PCA_KEYS:
            arrays[f"pca_{region}_{key}"] = p[key]
    path = Path(path)
    with atomic_file(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return path


def read_trait_vectors(path) -> TraitVectors:
    """The :class:`TraitVectors` of a ``traits.npz`` (:func:`write_trait_vectors`)."""
    import json

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no trait vectors (run `faceskin analyze` on the database)")
    try:
        z = np.load(path, allow_pickle=False)
        if str(z["format"]) != TRAITS_FORMAT:
            raise InputError(f"{path}: not a {TRAITS_FORMAT} file (format {str(z['format'])!r}; "
                             "run `faceskin analyze` on the database again)")
        pca = {str(r): {k: z[f"pca_{r}_{k}"] for k in PCA_KEYS}
               for r in z["pca_regions"].tolist()}
        return TraitVectors(
            face_ids=z["face_ids"].tolist(), names=z["names"].tolist(), membership=z["membership"], pca=pca,
            nmf_components=z["nmf_components"], nmf_face_means=z["nmf_face_means"], nmf_vectors=z["nmf_vectors"],
            basis_names=z["basis_names"].tolist(), space=str(z["space"]), sigma_regions=z["sigma_regions"].tolist(),
            sigma_face_means=z["sigma_face_means"], sigma_vectors=z["sigma_vectors"],
            sigma_log_vectors=z["sigma_log_vectors"], edges=z["edges"],
            color_space=ColorSpace(matrix=z["color_matrix"], mean=z["color_mean"]),
            band_names=z["band_names"].tolist(), meta=json.loads(str(z["meta"])))
    except KeyError as exc:
        raise InputError(f"{path}: trait vectors lack {exc}") from None
