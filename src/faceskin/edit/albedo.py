"""Albedo edits: a target histogram vector, and Heeger-Bergen matching of the albedo map to it (§11).

Target
------
The editor's target (:func:`target_from_quantiles`): the source's quantile
functions plus the trait combination of quantile differences
(:func:`faceskin.analysis.trait_vectors.delta_quantiles`), back to
histograms. The paper's literal rule, kept as :func:`target_histograms`: the source's normalised histograms ``H`` (256 bins x bands x 3 channels,
:func:`faceskin.analysis.histograms.face_histograms`, each band and channel
summing to 1) plus the trait combination ``dH``
(:func:`faceskin.analysis.trait_vectors.delta_histogram`), clamped at 0 and
renormalised per band and channel (:func:`target_histograms`):

    H' = norm(max(H + dH, 0)).

Matching (Heeger & Bergen 1995, §3)
-----------------------------------
In the database's decorrelated colour space ``y = P (rgb - mu)``
(:class:`~faceskin.analysis.histograms.ColorSpace`), after filling the
non-skin texels by push-pull as the analysis does, a little Gaussian noise
(``noise`` times each channel's standard deviation over the region) is added
to the source so that flat stretches of the histogram can be spread (the
paper, §11). Then, ``iterations`` times, per channel:

1. the steerable pyramid of the channel (``pyrtools.SteerablePyramidFreq``,
   order 3, the analysis' height; computed through its cached frequency
   responses, :mod:`faceskin.edit.pyramid`, the same bands ~15x faster);
2. each sub-band's values over the region (:func:`~faceskin.analysis.histograms.band_mask`)
   mapped onto the target by CDF inversion (:func:`match_values`);
3. the channel reconstructed from the pyramid;
4. the image's values over the region matched onto the image target;
   skin texels outside the region reset to the source, and the texels off
   the skin filled again by push-pull from the skin (as the analysis fills
   them), so that the edited skin leaves no step at the charts' borders to
   ring through the band-pass filters of the next iteration.

Back in RGB (``rgb = P^T y + mu``, ``P`` orthonormal), the region's Rd is
clipped to ``[RD_MIN, RD_MAX]`` (physical: ``0 <= Rd < 1``); texels outside
the region are the source's, bit for bit.

CDF inversion (:func:`match_values`): each value's quantile ``q`` in its own
distribution (a fine histogram of ``n_fine`` = 4096 bins over its range,
linear within a bin: O(N), no sort), then ``v' = C^{-1}(q)`` with ``C`` the
target's cumulative histogram, piecewise linear between the stored edges;
``C^{-1}`` is evaluated at the fine bins' edges and interpolated linearly
within a fine bin (one gather per value instead of a binary search; the
two differ only where a target edge falls inside a fine bin, by less than
1/16 of a target bin).

Distance (:func:`histogram_distance`): per band and channel, the earth
mover's distance between two normalised 256-bin histograms on the shared
edges, in bins, ``sum_i |C_a(i) - C_b(i)|`` -- it measures how far mass has
to move, and an exact quantile match of ``N`` samples reaches it up to the
``1/N`` steps of the samples' CDF (a total-variation distance would stay
large for a band of a few hundred texels over 256 bins whatever the match).

References
----------
.. [1] D. J. Heeger, J. R. Bergen, "Pyramid-based texture analysis/synthesis",
   SIGGRAPH 1995.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faceskin.analysis.histograms import (N_BINS, ColorSpace, band_mask, channel_bands, fill_outside_skin,
                                          normalize_histograms)
from faceskin.errors import InputError
from faceskin.edit.pyramid import cached_pyramid, supports
from faceskin.geometry.pushpull import fill_holes

__all__ = ["ALBEDO_NOISE", "HB_ITERATIONS", "RD_MAX", "RD_MIN", "AlbedoMatch", "finest_band_structure",
           "histogram_distance",
           "match_albedo", "match_values", "region_histograms", "target_from_quantiles", "target_histograms"]

HB_ITERATIONS = 5
"""Heeger-Bergen iterations (the paper's "about 5")."""
ALBEDO_NOISE = 0.02
"""Noise added to the source before matching, a fraction of each channel's standard deviation over the region."""
RD_MIN, RD_MAX = 1e-4, 0.999
"""Physical bounds of an edited Rd (the skin mask needs Rd > 0; the dipole needs Rd < 1)."""
N_FINE = 4096


def target_histograms(H_source, dH) -> np.ndarray:
    """``norm(max(norm(H_source) + dH, 0))`` ``(256, n_bands, 3)`` (module docstring)."""
    H = normalize_histograms(H_source)
    dH = np.asarray(dH, dtype=np.float64)
    if dH.shape != H.shape:
        raise InputError(f"the histogram change {dH.shape} does not match the histograms {H.shape}")
    return normalize_histograms(np.maximum(H + dH, 0.0))


def target_from_quantiles(H_source, dQ) -> np.ndarray:
    """The target histograms ``(256, n_bands, 3)`` whose quantile functions are the source's plus ``dQ`` (bins).

    ``Q' = clip(cummax(Q + dQ), 0, 256)`` (a quantile function never decreases),
    then ``C'(x) = Q'^{-1}(x)`` at the bin edges and ``H' = diff C'``
    (:func:`faceskin.analysis.trait_vectors.histogram_quantiles`).
    """
    from faceskin.analysis.trait_vectors import histogram_quantiles

    Q = histogram_quantiles(H_source) + np.asarray(dQ, dtype=np.float64)
    n = Q.shape[0]
    Q = np.clip(np.maximum.accumulate(Q, axis=0), 0.0, float(n))
    p = (np.arange(n) + 0.5) / n
    out = np.empty(Q.shape)
    x = np.arange(n + 1.0)
    for b in range(Q.shape[1]):
        for c in range(Q.shape[2]):
            C = np.interp(x, Q[:, b, c] + 1e-9 * np.arange(n), p, left=0.0, right=1.0)
            C[0], C[-1] = 0.0, 1.0
            out[:, b, c] = np.diff(C)
    return normalize_histograms(np.maximum(out, 0.0))


def match_values(v, target, edges, *, n_fine: int = N_FINE) -> np.ndarray:
    """Values ``v (N,)`` mapped by CDF inversion onto the histogram ``target (256,)`` over ``edges (257,)``."""
    v = np.asarray(v, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    e = np.asarray(edges, dtype=np.float64)
    if v.size == 0 or t.sum() <= 0:
        return v.copy()
    lo, hi = float(v.min()), float(v.max())
    C = np.concatenate([[0.0], np.cumsum(t)])
    C = C / C[-1] + 1e-12 * np.arange(C.size)  # strictly increasing: np.interp's xp over empty bins
    C = C / C[-1]
    if not hi > lo:
        return np.full(v.shape, np.interp(0.5, C, e))
    x = (v - lo) * (n_fine / (hi - lo))
    idx = np.minimum(x.astype(np.int64), n_fine - 1)
    cdf = np.concatenate([[0], np.cumsum(np.bincount(idx, minlength=n_fine))]) / v.size
    # the extremes: half a sample inside, not on the empty bins' edges
    mapped = np.interp(np.clip(cdf, 0.5 / v.size, 1.0 - 0.5 / v.size), C, e)  # at the n_fine + 1 fine edges
    frac = np.clip(x - idx, 0.0, 1.0)
    return mapped[idx] + frac * (mapped[idx + 1] - mapped[idx])


def histogram_distance(a, b) -> np.ndarray:
    """Earth mover's distance in bins between histograms ``(256, n_bands, 3)``, per (band, channel) (module docstring)."""
    ca = np.cumsum(normalize_histograms(a), axis=0)
    cb = np.cumsum(normalize_histograms(b), axis=0)
    return np.abs(ca - cb).sum(axis=0)


@dataclass(frozen=True)
class AlbedoMatch:
    """A matched albedo map and the per-band distances to the target (:func:`histogram_distance`).

    Attributes
    ----------
    albedo : (H, W, 3) float32, Rd
    distance_before : (n_bands, 3), source (without noise) to target
    distance_after : (n_bands, 3), result to target
    histograms : (256, n_bands, 3) int64, the result's histograms over the region
    """

    albedo: np.ndarray
    distance_before: np.ndarray
    distance_after: np.ndarray
    histograms: np.ndarray


def match_albedo(albedo, skin, target, edges, color_space: ColorSpace, *, region=None,
                 iterations: int = HB_ITERATIONS, noise: float = ALBEDO_NOISE,
                 seed: int | np.random.Generator = 0, source_histograms=None) -> AlbedoMatch:
    """Heeger-Bergen match of ``albedo``'s region to the target histograms (module docstring).

    Parameters
    ----------
    albedo : (H, W, 3) array_like, Rd
    skin : (H, W) bool, the skin texels (the analysis' mask)
    target : (256, n_bands, 3), the target histograms (normalised or counts)
    edges : (n_bands, 3, 257), the analysis' bin edges
    color_space : ColorSpace, the database's
    region : (H, W) bool, optional; the texels matched (within ``skin``; default all skin)
    iterations : int
    noise : float, >= 0
    seed : int or Generator
    source_histograms : (256, n_bands, 3), optional
        The source's histograms over the region (:func:`region_histograms`), when the caller has them.
    """
    import pyrtools as pt

    a = np.asarray(albedo, dtype=np.float64)
    skin = np.asarray(skin, dtype=bool)
    edges = np.asarray(edges, dtype=np.float64)
    target = normalize_histograms(target)
    n_bands = edges.shape[0]
    if edges.ndim != 3 or edges.shape[1:] != (3, N_BINS + 1) or (n_bands - 3) % 4:
        raise InputError(f"edges must be (4 h + 3, 3, {N_BINS + 1}), got {edges.shape}")
    if target.shape != (N_BINS, n_bands, 3):
        raise InputError(f"target histograms {target.shape} do not match the edges' {n_bands} bands")
    if int(iterations) < 1 or not (noise >= 0):
        raise InputError(f"iterations must be >= 1 and noise >= 0, got {iterations}, {noise}")
    height = (n_bands - 3) // 4
    reg = skin if region is None else (np.asarray(region, dtype=bool) & skin)
    if not reg.any():
        raise InputError("the region to match has no skin texels")
    rng = np.random.default_rng(seed)
    y0 = color_space.transform(fill_outside_skin(a, skin))
    y = y0.copy()
    if noise > 0:
        sd = y0[reg].std(axis=0)
        y[reg] += rng.standard_normal((int(reg.sum()), 3)) * (float(noise) * sd)
    fast = supports(a.shape[0], height) and a.shape[0] == a.shape[1]
    pyr_fast = cached_pyramid(a.shape[0], height) if fast else None
    for _ in range(int(iterations)):
        for ch in range(3):
            if fast:
                bands = pyr_fast.bands(y[..., ch])
            else:
                pyr = pt.pyramids.SteerablePyramidFreq(y[..., ch], height=height, order=3)
                bands = [np.asarray(pyr.pyr_coeffs[k], dtype=np.float64) for k in _pyrtools_keys(height)]
            for b, band in enumerate(bands, start=1):
                m = band_mask(reg, band.shape)
                band[m] = match_values(band[m], target[:, b, ch], edges[b, ch])
            if fast:
                img = pyr_fast.reconstruct(bands)
            else:
                for k, band in zip(_pyrtools_keys(height), bands):
                    pyr.pyr_coeffs[k] = band
                img = np.asarray(pyr.recon_pyr(), dtype=np.float64)
            img[reg] = match_values(img[reg], target[:, 0, ch], edges[0, ch])
            y[..., ch] = img
        outside = skin & ~reg
        y[outside] = y0[outside]
        if not skin.all():  # the gutter follows the edited skin, as in the analysis: no step at the charts' borders
            y = fill_holes(y, skin)
    rgb = y @ color_space.matrix + color_space.mean
    out = a.copy()
    out[reg] = np.clip(rgb[reg], RD_MIN, RD_MAX)
    out = out.astype(np.float32)
    before = (region_histograms(a, skin, reg, color_space, edges) if source_histograms is None
              else np.asarray(source_histograms))
    after = region_histograms(out, skin, reg, color_space, edges)
    return AlbedoMatch(albedo=out, distance_before=histogram_distance(before, target),
                       distance_after=histogram_distance(after, target), histograms=after)


def _bin_counts(v: np.ndarray, e: np.ndarray) -> np.ndarray:
    """numpy.histogram's counts of ``v`` over the equal-step edges ``e`` (the analysis' rule), by arithmetic."""
    lo, hi = e[0], e[-1]
    b = np.clip(np.floor((v - lo) * (N_BINS / (hi - lo))), 0, N_BINS - 1).astype(np.int64)
    b -= (b > 0) & (v < e[b])
    b += (b < N_BINS - 1) & (v >= e[np.minimum(b + 1, N_BINS)])
    return np.bincount(b, minlength=N_BINS)


def region_histograms(albedo, skin, region, color_space: ColorSpace, edges) -> np.ndarray:
    """The region's histograms ``(256, n_bands, 3)``, equal to :func:`~faceskin.analysis.histograms.face_histograms`'.

    The same decorrelation, fill and band masks, the bands through the
    cached pyramid (:mod:`faceskin.edit.pyramid`) where the size allows;
    values outside the edges count in the end bins, as there.
    """
    a = np.asarray(albedo, dtype=np.float64)
    skin = np.asarray(skin, dtype=bool)
    reg = np.asarray(region, dtype=bool) & skin
    edges = np.asarray(edges, dtype=np.float64)
    n_bands = edges.shape[0]
    height = (n_bands - 3) // 4
    y = color_space.transform(fill_outside_skin(a, skin))
    fast = supports(a.shape[0], height) and a.shape[0] == a.shape[1]
    out = np.zeros((N_BINS, n_bands, 3), dtype=np.int64)
    for ch in range(3):
        bands = ([y[..., ch]] + cached_pyramid(a.shape[0], height).bands(y[..., ch]) if fast
                 else channel_bands(y[..., ch], height))
        for b, band in enumerate(bands):
            out[:, b, ch] = _bin_counts(band[band_mask(reg, band.shape)], edges[b, ch])
    return out


def _pyrtools_keys(height: int) -> list:
    return ["residual_highpass"] + [(lev, o) for lev in range(height) for o in range(4)] + ["residual_lowpass"]


def finest_band_structure(a, b, skin, color_space: ColorSpace, height: int, *,
                          standardize: bool = False) -> np.ndarray:
    """SSIM (scikit-image) of the finest bands (high-pass and level 0) of two albedo maps, ``(5, 3)`` per (band, channel).

    The mean of the local SSIM map over the skin texels, ``data_range`` the
    source band's range over the skin. With ``standardize`` each band is first
    scaled to unit standard deviation over the skin: SSIM's contrast term
    then no longer counts the change of a band's amplitude the edit asks for
    (a darker skin has weaker detail in absolute terms), only the structure.
    """
    from skimage.metrics import structural_similarity

    skin = np.asarray(skin, dtype=bool)
    ya = color_space.transform(fill_outside_skin(a, skin))
    yb = color_space.transform(fill_outside_skin(b, skin))
    out = np.zeros((5, 3))
    for ch in range(3):
        ba = channel_bands(ya[..., ch], height)[1:6]
        bb = channel_bands(yb[..., ch], height)[1:6]
        for k, (u, v) in enumerate(zip(ba, bb)):
            if standardize:
                u, v = u / (u[skin].std() or 1.0), v / (v[skin].std() or 1.0)
            _, smap = structural_similarity(u, v, data_range=float(np.ptp(u[skin])) or 1.0, full=True)
            out[k, ch] = float(smap[skin].mean())
    return out

