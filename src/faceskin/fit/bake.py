"""Per-surfel estimates -> texture maps (PAPER.md §2: push-pull; badly conditioned lumitexels filled).

* :func:`lumitexel_conditioning` measures how well a lumitexel's light
  directions constrain a fit: the reciprocal condition number
  ``lambda_min / lambda_max`` of ``sum_i wi_i wi_i^T`` (3 x 3) over its
  samples -- 0 when they span less than three dimensions (a single light
  direction, or directions in one plane through the origin), about 0.07 for
  directions filling a 30-deg cone, 1 for a uniform hemisphere.
* :func:`flag_lumitexels` marks the surfels whose estimates are not trusted
  (bit flags, thresholds exposed): fewer than ``min_samples`` samples, fewer
  than ``min_cameras`` cameras, ``rcond < min_rcond``, or a non-finite
  estimate.
* :func:`bake_maps` splats the trusted surfels' values into ``size x size``
  maps (:func:`faceskin.geometry.pushpull.splat`; texture surfels at the map's
  own resolution land exactly on their texel) and fills every other texel by
  push-pull interpolation (:func:`faceskin.geometry.pushpull.push_pull`,
  Gortler et al. 1996): the flagged lumitexels from their neighbours, and the
  texels outside the uv charts as well (so that bilinear lookups near a chart
  border do not mix in garbage). A coverage map records which is which.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.pushpull import push_pull, splat
from faceskin.io.lumitexel_store import LumitexelStore
from faceskin.model.brdf import halfvector_quadrature
from faceskin.model.fresnel import ETA_SKIN, fresnel_reflectance
from faceskin.model.surfels import SurfelSet

__all__ = [
    "pool_map",
    "surface_albedo",
    "COVERAGE_MEASURED",
    "COVERAGE_FILLED",
    "COVERAGE_EMPTY",
    "FLAG_FEW_SAMPLES",
    "FLAG_FEW_CAMERAS",
    "FLAG_ILL_CONDITIONED",
    "FLAG_NO_ESTIMATE",
    "BakeResult",
    "LumitexelFlags",
    "bake_maps",
    "flag_lumitexels",
    "lumitexel_conditioning",
]

FLAG_FEW_SAMPLES = 1
FLAG_FEW_CAMERAS = 2
FLAG_ILL_CONDITIONED = 4
FLAG_NO_ESTIMATE = 8

COVERAGE_MEASURED = 0
"""Texel holds (the mean of) trusted surfels' values."""
COVERAGE_FILLED = 1
"""Texel's surfels were all flagged: filled by push-pull."""
COVERAGE_EMPTY = 2
"""No surfel in the texel (outside the uv charts): filled by push-pull."""


@dataclass(eq=False)
class LumitexelFlags:
    """Which lumitexels are trusted.

    Attributes
    ----------
    good : (N,) bool
    reason : (N,) uint8
        OR of ``FLAG_FEW_SAMPLES``, ``FLAG_FEW_CAMERAS``, ``FLAG_ILL_CONDITIONED``, ``FLAG_NO_ESTIMATE``.
    rcond : (N,) float64
        :func:`lumitexel_conditioning`.
    thresholds : dict
    """

    good: np.ndarray
    reason: np.ndarray
    rcond: np.ndarray
    thresholds: dict

    def counts(self) -> dict[str, int]:
        """Surfels per reason (one surfel may have several) and in total."""
        return {"flagged": int(np.count_nonzero(~self.good)),
                "few_samples": int(np.count_nonzero(self.reason & FLAG_FEW_SAMPLES)),
                "few_cameras": int(np.count_nonzero(self.reason & FLAG_FEW_CAMERAS)),
                "ill_conditioned": int(np.count_nonzero(self.reason & FLAG_ILL_CONDITIONED)),
                "no_estimate": int(np.count_nonzero(self.reason & FLAG_NO_ESTIMATE))}


@dataclass(eq=False)
class BakeResult:
    """Baked texture maps.

    Attributes
    ----------
    maps : dict of str -> (size, size, C) float32
    coverage : (size, size) uint8
        ``COVERAGE_MEASURED`` / ``COVERAGE_FILLED`` / ``COVERAGE_EMPTY`` per texel.
    weight : (size, size) float64
        Number of trusted surfels splatted into each texel (bilinear: their weights).
    """

    maps: dict
    coverage: np.ndarray
    weight: np.ndarray


def lumitexel_conditioning(store: LumitexelStore) -> np.ndarray:
    """(N,) reciprocal condition number of each lumitexel's light-direction scatter matrix (module docstring)."""
    if not isinstance(store, LumitexelStore):
        raise InputError(f"lumitexel_conditioning needs a LumitexelStore, got {type(store).__name__}")
    out = np.zeros(store.n_surfels)
    for tile in store.tiles():
        wi = np.ascontiguousarray(tile.wi)
        scatter = np.zeros((tile.n_surfels, 3, 3))
        _scatter_kernel(np.asarray(tile.offsets, np.int64), wi, scatter)
        ev = np.linalg.eigvalsh(scatter)  # ascending
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(ev[:, 2] > 0, ev[:, 0] / ev[:, 2], 0.0)
        out[tile.start:tile.stop] = np.clip(r, 0.0, 1.0)
    return out


@numba.njit(cache=True)
def _scatter_kernel(offsets, wi, out):  # pragma: no cover - numba kernel
    for j in range(offsets.shape[0] - 1):
        for q in range(offsets[j], offsets[j + 1]):
            for r in range(3):
                for s in range(3):
                    out[j, r, s] += wi[q, r] * wi[q, s]


def surface_albedo(coeffs, basis, *, eta: float | None = ETA_SKIN, theta_deg=(0.0, 60.0, 80.0), n_polar: int = 6,
                   chunk: int = 8192) -> np.ndarray:
    """Largest directional albedo of each fitted surface term, ``max_theta ∫ Fr fs cos dω_o`` (PAPER.md §1).

    Energy conservation requires at most 1: a lumitexel whose fitted
    coefficients exceed it is extrapolating (huge weights on lobes that no
    sample saw near their peak) and is flagged by
    :func:`faceskin.fit.pipeline.fit_capture` like a badly conditioned one.

    Parameters
    ----------
    coeffs : (P, K) array_like
        Non-negative coefficients over ``basis`` (NaN rows give NaN).
    basis : BRDFBasis
    eta : float or None, keyword-only
        The ``Fr(eta, cos_i)`` factor of the model (None: none).
    theta_deg : sequence of float, keyword-only
        Incidence angles tested.
    n_polar : int, keyword-only
        Polar nodes of the half-vector quadrature per angle (``2 n_polar``
        azimuths; :func:`faceskin.model.brdf.directional_albedo`'s), which
        resolves narrow lobes.
    chunk : keyword-only
        Evaluation points per batch.

    Returns
    -------
    (P,) float64 ndarray
    """
    c = np.asarray(coeffs, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != basis.n_basis:
        raise InputError(f"coeffs must have shape (P, {basis.n_basis}), got {c.shape}")

    th = np.radians(np.asarray(theta_deg, dtype=np.float64))
    nodes = [halfvector_quadrature(float(t), int(n_polar), 2 * int(n_polar)) for t in th]
    D, A = nodes[0][0].shape[0], th.size
    wo_all = np.concatenate([wo for wo, _ in nodes])
    quad_w = np.concatenate([w for _, w in nodes])  # includes cos(theta_o) dω_o
    wi_all = np.repeat(np.stack([np.sin(th), np.zeros_like(th), np.cos(th)], axis=1), D, axis=0)
    fr = fresnel_reflectance(wi_all[:, 2], eta) if eta is not None else np.ones(A * D)
    out = np.full(c.shape[0], np.nan)
    ok = np.isfinite(c).all(axis=1)
    idx = np.flatnonzero(ok)
    step = max(1, int(chunk) // (A * D) + 1)
    for p0 in range(0, idx.size, step):
        sel = idx[p0:p0 + step]
        cc = np.repeat(np.maximum(c[sel], 0), A * D, axis=0)
        fs = basis.evaluate(cc, np.tile(wi_all, (sel.size, 1)), np.tile(wo_all, (sel.size, 1)), interpolation="nearest")
        alb = (fs * np.tile(fr * quad_w, sel.size)).reshape(sel.size, A, D).sum(axis=2)
        out[sel] = alb.max(axis=1)
    return out


def flag_lumitexels(
    store: LumitexelStore,
    *,
    estimates: Mapping | None = None,
    min_samples: int = 8,
    min_cameras: int = 1,
    min_rcond: float = 0.02,
) -> LumitexelFlags:
    """Flag the badly conditioned lumitexels (filled by interpolation in :func:`bake_maps`).

    Parameters
    ----------
    store : LumitexelStore
    estimates : mapping name -> (N,) or (N, C) array, optional, keyword-only
        Per-surfel estimates; a surfel with a non-finite value in any is flagged.
    min_samples : int, keyword-only
        Fewer samples: flagged (8; a lumitexel must over-determine the
        3-parameter photometric fit and the stable minimum).
    min_cameras : int, keyword-only
        Fewer cameras with a sample: flagged (1).
    min_rcond : float, keyword-only
        :func:`lumitexel_conditioning` below this: flagged (0.02: light
        directions filling no more than a cone of ~11 deg half-angle).

    Returns
    -------
    LumitexelFlags
    """
    if not isinstance(store, LumitexelStore):
        raise InputError(f"flag_lumitexels needs a LumitexelStore, got {type(store).__name__}")
    for name, v in (("min_samples", min_samples), ("min_cameras", min_cameras)):
        if isinstance(v, bool) or int(v) != v or int(v) < 0:
            raise InputError(f"{name} must be an integer >= 0, got {v!r}")
    min_rcond = float(min_rcond)
    if not 0.0 <= min_rcond <= 1.0:
        raise InputError(f"min_rcond must lie in [0, 1], got {min_rcond}")
    n = store.n_surfels
    reason = np.zeros(n, np.uint8)
    reason[store.counts.n_samples < int(min_samples)] |= FLAG_FEW_SAMPLES
    reason[store.counts.n_cameras < int(min_cameras)] |= FLAG_FEW_CAMERAS
    rcond = lumitexel_conditioning(store)
    reason[rcond < min_rcond] |= FLAG_ILL_CONDITIONED
    for name, v in (estimates or {}).items():
        a = np.asarray(v, dtype=np.float64)
        if a.shape[0] != n:
            raise InputError(f"estimate {name!r} has {a.shape[0]} rows, the store {n} surfels")
        bad = ~np.isfinite(a.reshape(n, -1)).all(axis=1)
        reason[bad] |= FLAG_NO_ESTIMATE
    return LumitexelFlags(good=reason == 0, reason=reason, rcond=rcond,
                          thresholds={"min_samples": int(min_samples), "min_cameras": int(min_cameras),
                                      "min_rcond": min_rcond})


def bake_maps(
    surfels,
    values: Mapping,
    *,
    size: int | None = None,
    good: np.ndarray | None = None,
    kernel: str = "nearest",
    unit_vectors: tuple = ("normal",),
) -> BakeResult:
    """Splat per-surfel values into uv maps and fill the rest by push-pull (PAPER.md §2).

    Parameters
    ----------
    surfels : LumitexelStore or SurfelSet
        Whose uvs place the values.
    values : mapping name -> (N,) or (N, C) array_like
        Per-surfel quantities (albedo, normals, coefficients, ...). Non-finite
        entries are treated like flagged surfels for that map.
    size : int, optional, keyword-only
        Map resolution; default the surfels' own (texture surfels), else 1024.
    good : (N,) bool, optional, keyword-only
        Trusted surfels (e.g. ``flag_lumitexels(...).good``); default all.
    kernel : {"nearest", "bilinear"}, keyword-only
        Splatting kernel (:func:`faceskin.geometry.pushpull.splat`); texture
        surfels at their own resolution need ``"nearest"`` (exact).
    unit_vectors : tuple of str, keyword-only
        Maps renormalised to unit length after filling (default ``("normal",)``).

    Returns
    -------
    BakeResult
    """
    sset = surfels.surfel_set if isinstance(surfels, LumitexelStore) else surfels
    if not isinstance(sset, SurfelSet):
        raise InputError(f"bake_maps needs a LumitexelStore or SurfelSet, got {type(surfels).__name__}")
    if size is None:
        size = sset.size or 1024
    if isinstance(size, bool) or int(size) != size or int(size) < 1:
        raise InputError(f"size must be a positive integer, got {size!r}")
    size = int(size)
    n = len(sset)
    uv = sset.surfels.uv
    if not np.isfinite(uv).all():
        raise InputError("surfels without uvs cannot be baked (parameterise the mesh first)")
    g = np.ones(n, bool) if good is None else np.asarray(good)
    if g.shape != (n,) or g.dtype != bool:
        raise InputError(f"good must be a ({n},) bool array, got {g.shape} {g.dtype}")
    if not isinstance(values, Mapping) or not values:
        raise InputError("values must be a non-empty mapping name -> per-surfel array")
    _, any_w = splat(uv, np.ones(n), size, kernel=kernel)
    _, good_w = splat(uv[g], np.ones(int(g.sum())), size, kernel=kernel)
    coverage = np.full((size, size), COVERAGE_EMPTY, np.uint8)
    coverage[any_w > 0] = COVERAGE_FILLED
    coverage[good_w > 0] = COVERAGE_MEASURED
    maps = {}
    for name, v in values.items():
        a = np.asarray(v, dtype=np.float64)
        if a.shape[0] != n:
            raise InputError(f"values[{name!r}] has {a.shape[0]} rows, the surfels {n}")
        a2 = a.reshape(n, -1)
        use = g & np.isfinite(a2).all(axis=1)
        if not use.any():
            raise InputError(f"values[{name!r}]: no trusted surfel with a finite value to bake")
        img, w = splat(uv[use], a2[use], size, kernel=kernel)
        filled = push_pull(img, w)
        if name in unit_vectors:
            length = np.linalg.norm(filled, axis=2, keepdims=True)
            filled = filled / np.where(length > 0, length, 1.0)
        maps[name] = filled.astype(np.float32)
    return BakeResult(maps=maps, coverage=coverage, weight=good_w)


def pool_map(values: np.ndarray, covered: np.ndarray, sigma_texels: float, confidence=None) -> np.ndarray:
    """Pool each covered texel of a map with its covered neighbours (normalised Gaussian, issue 17).

    ``out = G_sigma * (c v) / G_sigma * c`` on the texels with ``c = covered``; the others keep
    their values. A texel's surface coefficients from its own lumitexel alone are poorly
    determined where few cameras see it (the NNLS trades one basis lobe for another from texel to
    texel: "quilting"); pooling the neighbours' estimates is the spatial prior of the fit
    (measured in ``docs/experiments.md``, "Fitted maps without quilting").

    With ``confidence`` (H, W) in [0, 1] (how well each texel's own estimate is determined; 0
    where it is no measurement) the pool is a normalised convolution (Knutsson & Westin 1993)
    weighted by it, and each texel keeps its own value in proportion to its confidence:
    ``out = c v + (1 - c) G * (c v) / G * c``. A well-determined texel is unchanged (its detail
    kept); a poorly determined one takes its confident neighbours' estimate.

    Parameters
    ----------
    values : (H, W) or (H, W, C) ndarray
    covered : (H, W) bool ndarray
        Texels on the surface (not the gutter): only these are pooled, and only from each other.
    sigma_texels : float
        The Gaussian's standard deviation in texels (0: ``values`` unchanged).
    """
    from scipy import ndimage

    v = np.asarray(values, np.float64)
    c = np.asarray(covered, bool)
    if c.shape != v.shape[:2]:
        raise InputError(f"covered {c.shape} must match the map's {v.shape[:2]}")
    if not sigma_texels >= 0:
        raise InputError(f"sigma_texels must be >= 0, got {sigma_texels}")
    if sigma_texels == 0 or not c.any():
        return v.copy()
    squeeze = v.ndim == 2
    v3 = v[..., None] if squeeze else v
    if confidence is None:
        w = c.astype(np.float64)
        keep = np.zeros(c.shape)
    else:
        keep = np.asarray(confidence, np.float64)
        if keep.shape != c.shape or not (np.isfinite(keep).all() and (keep >= 0).all() and (keep <= 1).all()):
            raise InputError(f"confidence must be a {c.shape} map of values in [0, 1]")
        keep = np.where(c, keep, 0.0)
        w = keep
    den = ndimage.gaussian_filter(w, sigma_texels, mode="constant")
    out = v3.copy()
    ok = c & (den > 1e-12)
    for k in range(v3.shape[2]):
        num = ndimage.gaussian_filter(np.where(c, w * v3[..., k], 0.0), sigma_texels, mode="constant")
        out[..., k][ok] = keep[ok] * v3[..., k][ok] + (1.0 - keep[ok]) * num[ok] / den[ok]
    return out[..., 0] if squeeze else out
