"""Albedo-map histograms of a steerable pyramid (Weyrich et al. 2006 §10.2, after Heeger & Bergen 1995).

Per database, the albedo maps are first moved into one decorrelated colour
space: the principal axes of the RGB of the skin texels of all its maps
(Heeger & Bergen 1995 §3.5),

    y = P (rgb - mu),   P (3, 3) the PCA components (rows), mu the mean RGB,

(:class:`ColorSpace`, :func:`fit_color_space`, scikit-learn's PCA). Each
decorrelated channel is analysed on its own with the steerable pyramid of
Simoncelli & Freeman 1995 (``pyrtools.pyramids.SteerablePyramidFreq``, order
3: four orientations). The paper uses 7 levels: 7 x 4 oriented bands, the
high-pass and the low-pass residual (30 sub-bands) plus the map itself, 31
"bands" in all, in the order of :func:`band_names`::

    image, highpass, l0o0 .. l0o3, l1o0 .. l(h-1)o3, lowpass

The frequency-domain pyramid of height ``h`` needs a map of at least
``2^(h+2)`` texels a side; a smaller map gets the largest height that fits
(:func:`pyramid_height`; 128^2 -> 5 levels, 23 bands), recorded with the
results.

Only skin texels are histogrammed, but the pyramid runs on the whole map:
texels outside the skin (outside the uv charts, albedo <= 0) are first
filled by push-pull from the skin (:func:`fill_outside_skin`,
:func:`faceskin.geometry.pushpull.fill_holes`), so that the chart borders do
not ring through the band-pass filters. A band of level ``l`` has
``2^-l`` the map's resolution; its texel ``(i, j)`` counts as skin (or as a
region) where the full-resolution mask is true at the texel nearest the
band texel's centre, ``(floor((i + 1/2) H / h), floor((j + 1/2) W / w))``
(:func:`band_mask`).

Histograms have 256 bins whose edges are shared per (band, channel) across the
whole database: a first pass finds each band's range over every face's skin
texels (:func:`band_ranges`), the edges are 257 equal steps over it
(:func:`edges_from_ranges`), and a second pass counts (:func:`face_histograms`).
Bin ``i`` holds ``edges[i] <= v < edges[i + 1]``, the last bin closed --
:func:`numpy.histogram`'s rule, which the tests compare against exactly.
Values outside the edges (a face that was not in the first pass) go to the
first / last bin. The result per face and region is ``H`` of shape
``(256, n_bands, 3)``: the paper's 256 x 31 x 3 = 23,808-element vector.

One pass: each band of a channel is computed once; one compiled loop over
its texels (numba) finds each skin texel's bin arithmetically from the
equal-step edges, corrected against the stored edges (exactly
:func:`numpy.searchsorted`'s result: the rounding of ``(v - lo) 256 / (hi - lo)``
is off by at most one bin), and counts it under its region code (the texel's region
membership as bits), so every region is counted in the same pass with no
temporaries; a region's histogram is the sum over the codes that contain it.

References
----------
.. [1] D. J. Heeger, J. R. Bergen, "Pyramid-based texture analysis/synthesis",
   SIGGRAPH 1995 (§3.5: the colour space).
.. [2] E. P. Simoncelli, W. T. Freeman, "The steerable pyramid: a flexible
   architecture for multi-scale derivative computation", ICIP 1995.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.pushpull import fill_holes

__all__ = ["N_BINS", "MAX_REGIONS", "ORDER", "PAPER_HEIGHT", "ColorSpace", "band_mask", "band_names", "band_ranges",
           "channel_bands", "edges_from_ranges", "face_histograms", "fill_outside_skin", "fit_color_space",
           "normalize_histograms", "pyramid_height", "rgb_histograms"]

N_BINS = 256
"""Bins per histogram (the paper's)."""
PAPER_HEIGHT = 7
"""Pyramid levels of the paper (needs maps of at least 512^2)."""
ORDER = 3
"""Steerable pyramid order: ``ORDER + 1`` = 4 orientations."""


@dataclass(frozen=True)
class ColorSpace:
    """A decorrelated colour space: ``y = matrix @ (rgb - mean)``.

    Attributes
    ----------
    matrix : (3, 3) float64, rows the principal axes (largest variance first)
    mean : (3,) float64, the mean RGB
    """

    matrix: np.ndarray
    mean: np.ndarray

    def transform(self, rgb) -> np.ndarray:
        """``(..., 3)`` RGB -> ``(..., 3)`` decorrelated, float64.

        By ``einsum``, not ``@``: a ``(N, 3) @ (3, 3)`` product goes through
        BLAS with an inner dimension of 3, 3-5x slower on a 2048^2 map.
        """
        rgb = np.asarray(rgb, dtype=np.float64)
        return np.einsum("...j,ij->...i", rgb - self.mean, self.matrix)

    def inverse(self, y) -> np.ndarray:
        """``(..., 3)`` decorrelated -> ``(..., 3)`` RGB, ``rgb = matrix^T y + mean`` (the matrix is orthonormal)."""
        return np.einsum("...i,ij->...j", np.asarray(y, dtype=np.float64), self.matrix) + self.mean

    def to_json(self) -> dict:
        return {"matrix": self.matrix.tolist(), "mean": self.mean.tolist(),
                "definition": "y = matrix @ (rgb - mean); rows of matrix = PCA axes of the skin texels' RGB"}


def fit_color_space(rgb_samples, *, seed: int = 0) -> ColorSpace:
    """PCA (scikit-learn) of skin-texel RGB samples ``(N, 3)`` -> :class:`ColorSpace`.

    The sign of each axis is fixed so that its largest-magnitude entry is
    positive (PCA's sign is arbitrary); same samples, same space.
    """
    from sklearn.decomposition import PCA

    x = np.asarray(rgb_samples, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or x.shape[0] < 3:
        raise InputError(f"colour samples must be (N >= 3, 3) RGB, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise InputError("colour samples have NaN / infinite values")
    pca = PCA(n_components=3, svd_solver="full", random_state=seed).fit(x)
    m = pca.components_.astype(np.float64)
    sign = np.sign(m[np.arange(3), np.argmax(np.abs(m), axis=1)])
    sign[sign == 0] = 1.0
    return ColorSpace(matrix=m * sign[:, None], mean=pca.mean_.astype(np.float64))


def pyramid_height(size: int, requested: int = PAPER_HEIGHT) -> int:
    """The pyramid height used for ``size x size`` maps: ``min(requested, floor(log2 size) - 2)``.

    ``SteerablePyramidFreq`` allows at most ``floor(log2(min side)) - 2``
    levels; 512^2 and larger maps get the paper's 7.
    """
    size, requested = int(size), int(requested)
    if requested < 1:
        raise InputError(f"pyramid height must be >= 1, got {requested}")
    fit = int(math.floor(math.log2(max(size, 1)))) - 2
    if fit < 1:
        raise InputError(f"albedo maps of {size}^2 are too small for a steerable pyramid (need >= 8^2)")
    return min(requested, fit)


def band_names(height: int) -> list[str]:
    """Names of the ``4 height + 3`` bands, in the order of the H arrays (module docstring)."""
    return (["image", "highpass"] + [f"l{lev}o{o}" for lev in range(height) for o in range(ORDER + 1)]
            + ["lowpass"])


def fill_outside_skin(albedo, skin) -> np.ndarray:
    """The albedo map ``(H, W, 3)`` with its non-skin texels filled by push-pull from the skin, float64."""
    a = np.asarray(albedo, dtype=np.float64)
    skin = np.asarray(skin, dtype=bool)
    if a.ndim != 3 or a.shape[2] != 3 or skin.shape != a.shape[:2]:
        raise InputError(f"albedo {a.shape} must be (H, W, 3) with an (H, W) skin mask, got mask {skin.shape}")
    if not skin.any():
        raise InputError("the albedo map has no skin texels (albedo > 0 inside the uv charts)")
    if skin.all():
        return a.copy()
    return fill_holes(a, skin)


def channel_bands(image, height: int) -> list[np.ndarray]:
    """The bands of one channel ``(H, W)``, in :func:`band_names` order: the image, then the pyramid's."""
    import pyrtools as pt

    img = np.asarray(image, dtype=np.float64)
    pyr = pt.pyramids.SteerablePyramidFreq(img, height=int(height), order=ORDER)
    c = pyr.pyr_coeffs
    return ([img, np.asarray(c["residual_highpass"])]
            + [np.asarray(c[(lev, o)]) for lev in range(int(height)) for o in range(ORDER + 1)]
            + [np.asarray(c["residual_lowpass"])])


def band_mask(mask, shape) -> np.ndarray:
    """A full-resolution mask ``(H, W)`` sampled at the centres of a band's ``shape`` texels (module docstring)."""
    return _sample_centres(np.asarray(mask, dtype=bool), shape)


def _decorrelated(albedo, skin, color_space: ColorSpace) -> np.ndarray:
    return color_space.transform(fill_outside_skin(albedo, skin))


def band_ranges(albedo, skin, color_space: ColorSpace, height: int) -> np.ndarray:
    """``(n_bands, 3, 2)`` min / max of each band and channel over the skin texels (the first pass)."""
    y = _decorrelated(albedo, skin, color_space)
    skin = np.asarray(skin, dtype=bool)
    n_bands = 4 * int(height) + 3
    out = np.empty((n_bands, 3, 2))
    for ch in range(3):
        for b, band in enumerate(channel_bands(y[..., ch], height)):
            v = band[band_mask(skin, band.shape)]
            out[b, ch] = (v.min(), v.max()) if v.size else (np.nan, np.nan)
    return out


def edges_from_ranges(ranges) -> np.ndarray:
    """``(n_bands, 3, 257)`` bin edges from the per-face ranges ``(F, n_bands, 3, 2)`` (or one face's).

    A band's edges span the smallest minimum to the largest maximum over the
    faces; a constant band gets a range of ``1e-9`` around its value.
    """
    r = np.asarray(ranges, dtype=np.float64)
    if r.ndim == 3:
        r = r[None]
    lo = np.nanmin(r[..., 0], axis=0)
    hi = np.nanmax(r[..., 1], axis=0)
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise InputError("a band has no skin texels in any face: no histogram edges")
    flat = hi <= lo
    lo, hi = np.where(flat, lo - 5e-10, lo), np.where(flat, hi + 5e-10, hi)
    return np.linspace(lo, hi, N_BINS + 1, axis=-1)  # the ends exactly lo and hi: no extreme value falls outside


@numba.njit(cache=True, nogil=True)
def _count_kernel(band, code, e, out):  # pragma: no cover - numba kernel
    """``out[code, bin] += 1`` for every texel with ``code >= 0``.

    The bin ``floor((v - lo) 256 / (hi - lo))``, clipped to the bins, moved by
    one where rounding put it beside the one the edges ``e`` define
    (``e[i] <= v < e[i + 1]``, the last bin closed).
    """
    lo, hi = e[0], e[-1]
    scale = N_BINS / (hi - lo)
    for i in range(band.shape[0]):
        for j in range(band.shape[1]):
            c = code[i, j]
            if c < 0:
                continue
            v = band[i, j]
            if not v == v:  # NaN (cannot come from a finite map; never index with it)
                continue
            t = np.floor((v - lo) * scale)
            b = 0 if t < 0 else (N_BINS - 1 if t > N_BINS - 1 else int(t))
            if b > 0 and v < e[b]:
                b -= 1
            elif b < N_BINS - 1 and v >= e[b + 1]:
                b += 1
            out[c, b] += 1


def _sample_centres(a: np.ndarray, shape) -> np.ndarray:
    """``a (H, W)`` at the full-resolution texels nearest the centres of a ``shape`` grid (:func:`band_mask`)."""
    h, w = int(shape[0]), int(shape[1])
    if (h, w) == a.shape:
        return a
    rows = np.minimum(((np.arange(h) + 0.5) * a.shape[0] / h).astype(np.int64), a.shape[0] - 1)
    cols = np.minimum(((np.arange(w) + 0.5) * a.shape[1] / w).astype(np.int64), a.shape[1] - 1)
    return a[np.ix_(rows, cols)]


MAX_REGIONS = 8
"""Regions a :func:`face_histograms` call counts at once (their membership is one 8-bit code a texel)."""


def face_histograms(albedo, skin, regions: dict, color_space: ColorSpace, edges) -> dict[str, np.ndarray]:
    """Histograms of one face's decorrelated albedo bands over its skin and each region (the second pass).

    Parameters
    ----------
    albedo : (H, W, 3) array_like, Rd
    skin : (H, W) bool array_like
    regions : dict of str -> (H, W) bool
        Region masks (each is intersected with ``skin``; they may overlap;
        at most :data:`MAX_REGIONS`); ``"skin"`` (the whole skin) is always added.
    color_space : ColorSpace
    edges : (n_bands, 3, 257) array_like (:func:`edges_from_ranges`)

    Returns
    -------
    dict of str -> (256, n_bands, 3) int64

    Notes
    -----
    A texel's region membership is one code ``sum_r 2^r [texel in region r]``;
    per band and channel one compiled pass counts every (code, bin), and a
    region's histogram is the sum over the codes that contain it.
    """
    edges = np.asarray(edges, dtype=np.float64)
    n_bands = edges.shape[0]
    if edges.ndim != 3 or edges.shape[1:] != (3, N_BINS + 1) or (n_bands - 3) % 4:
        raise InputError(f"edges must be (4 h + 3, 3, {N_BINS + 1}), got {edges.shape}")
    if len(regions) > MAX_REGIONS:
        raise InputError(f"at most {MAX_REGIONS} regions at once, got {len(regions)}")
    height = (n_bands - 3) // 4
    skin = np.asarray(skin, dtype=bool)
    code = np.zeros(skin.shape, dtype=np.uint8)
    for r, (name, m) in enumerate(regions.items()):
        m = np.asarray(m, dtype=bool)
        if m.shape != skin.shape:
            raise InputError(f"region {name!r} mask {m.shape} does not match the map {skin.shape}")
        code |= ((m & skin).astype(np.uint8) << r)
    n_codes = 1 << len(regions)
    y = _decorrelated(albedo, skin, color_space)
    combos = np.zeros((n_codes, N_BINS, n_bands, 3), dtype=np.int64)
    # the region code of each band texel, -1 off the skin (one map per band size)
    full_code = np.where(skin, code.astype(np.int16), np.int16(-1))
    by_shape = {}
    counts = np.zeros((n_codes, N_BINS), dtype=np.int64)
    for ch in range(3):
        for b, band in enumerate(channel_bands(y[..., ch], height)):
            if band.shape not in by_shape:
                by_shape[band.shape] = np.ascontiguousarray(_sample_centres(full_code, band.shape))
            counts[:] = 0
            _count_kernel(np.ascontiguousarray(band, dtype=np.float64), by_shape[band.shape],
                          np.ascontiguousarray(edges[b, ch]), counts)
            combos[:, :, b, ch] = counts
    out = {"skin": combos.sum(axis=0)}
    for r, name in enumerate(regions):
        out[name] = combos[[c for c in range(n_codes) if c >> r & 1]].sum(axis=0)
    return out


def normalize_histograms(H) -> np.ndarray:
    """Each (band, channel) histogram of ``H (..., 256, n_bands, 3)`` scaled to sum 1 (empty ones stay 0)."""
    H = np.asarray(H, dtype=np.float64)
    total = H.sum(axis=-3, keepdims=True)
    return np.divide(H, total, out=np.zeros_like(H), where=total > 0)


def rgb_histograms(albedo, skin, *, n_bins: int = N_BINS, upper: float = 1.0) -> np.ndarray:
    """``(n_bins, 3)`` normalised histograms of the skin texels' original RGB albedo over ``[0, upper]`` (Figure 16)."""
    a = np.asarray(albedo, dtype=np.float64)[np.asarray(skin, dtype=bool)]
    out = np.empty((n_bins, 3))
    for ch in range(3):
        h, _ = np.histogram(np.clip(a[:, ch], 0.0, upper), bins=n_bins, range=(0.0, upper))
        out[:, ch] = h / max(h.sum(), 1)
    return out
