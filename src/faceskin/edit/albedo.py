"""Albedo edits: a target per band, and Heeger-Bergen matching of the albedo map to it (§11).

Target
------
The trait combination gives each band and channel of the region a location
and a log-scale change (:func:`faceskin.analysis.trait_vectors.delta_moments`:
``dm`` in the database's bins, ``dlog s``). A band moved by them is

    b' = m + step dm + exp(dlog s) (b - m)

(``m`` the band's mean over the region, ``step`` the database's bin width of
the band): it keeps its standardised shape, so the map from the source's
values to the target's is affine and the finest bands keep their structure
(the groups' differences of standardised shape, or the quantile differences
of :func:`~faceskin.analysis.trait_vectors.delta_quantiles`, would need a
curved monotone map of the image, which folds new contours into the finest
bands: ``docs/experiments.md``, Editing). :func:`albedo_target` makes the
target of one of two kinds:

* ``"realised"`` (the default): the quantile functions of one image, the
  source whose pyramid bands are each moved so (the move applied to the
  whole band, its off-skin fill included, with the region's mean), then
  reconstructed, the skin outside the region reset to the source and the Rd
  clipped to its physical range (:func:`_realised_image`). Every band's
  target and the image's are then those of one map, which the matching can
  reach; the image's own change is what the bands' sum makes of it.
* ``"moments"``: each band's quantile function moved on its own,
  ``Q'(p) = m + step dm + exp(dlog s) (Q_src(p) - m)``, the image's too. No
  single image has all these histograms at once (a location change of a
  band-pass band, the image's scale against the sum of its bands' energies),
  and the matching stops at 0.1-0.5 of the coarser bands' distance
  (``docs/experiments.md``).

Quantile functions (``p = (k + 1/2) / 4096``) are taken from the values, not
from 256-bin histograms: the finest bands of a dark face have a standard
deviation below one image bin (type VI at 128^2: 0.6-0.9 of a bin). The
256-bin target ``H'`` (what the distance and the report count) is ``Q'``'s
histogram on the database's edges, widened (still 256 equal steps) to
``Q'``'s range where it reaches past them: a trait moves a face beyond the
database's range when the face is already near its end (type I towards
V-VI), and a target clipped into the end bin is a spike that no image
reaches.

The paper's literal rule, kept as :func:`target_histograms`: the source's
normalised histograms ``H`` (256 bins x bands x 3 channels,
:func:`faceskin.analysis.histograms.face_histograms`, each band and channel
summing to 1) plus the trait combination ``dH``
(:func:`faceskin.analysis.trait_vectors.delta_histogram`), clamped at 0 and
renormalised per band and channel:

    H' = norm(max(H + dH, 0)).

Matching (Heeger & Bergen 1995, §3)
-----------------------------------
In the database's decorrelated colour space ``y = P (rgb - mu)``
(:class:`~faceskin.analysis.histograms.ColorSpace`), the non-skin texels
filled by push-pull as the analysis does, the first step brings the bands
near their targets: for a ``"realised"`` target its own image (the source
with the bands moved, :func:`_realised_image`); otherwise Heeger & Bergen's
match of each channel's values over the region onto the image's target
(without either, a band of little spread that its target widens, a dark
face's low-pass, is stretched from its noise and the image match then folds
the map). Before it (after it, for a realised target) a little Gaussian
noise (``noise`` times each channel's standard deviation over the region)
is added so that flat stretches of the histogram can be spread (the paper,
§11). Then, ``iterations`` times, per channel:

1. the steerable pyramid of the channel (``pyrtools.SteerablePyramidFreq``,
   order 3, the analysis' height; computed through its cached frequency
   responses, :mod:`faceskin.edit.pyramid`, the same bands ~15x faster);
2. each sub-band's values over the region (:func:`~faceskin.analysis.histograms.band_mask`)
   mapped onto the target by CDF inversion (:func:`match_quantiles`), except,
   for a ``"realised"`` target, the bands of fewer than ``MIN_MATCH_TEXELS``
   texels over the region (the coarsest levels), which keep the first step's
   values: CDF inversion of a few dozen values and the reconstruction feed
   back on each other and drive such a band away from a target it started
   at (0.13-0.45 of its distance after 5 iterations, 0.01-0.03 unmatched);
3. the channel reconstructed from the pyramid;
4. the image's values over the region matched onto the image target;
   skin texels outside the region reset to the source, the region's Rd
   clipped to its physical range, and, for a ``"moments"`` target, the
   texels off the skin filled again by push-pull from the skin (as the
   analysis fills them), so that the edited skin leaves no step at the
   charts' borders to ring through the band-pass filters of the next
   iteration (a realised target's image has its gutter filled already, and
   the iterations move the skin little: filling again changed no figure of
   ``benchmarks/edit_quality.py`` by more than 0.004, at 1.8 s a fill of a
   2048^2 map).

Back in RGB (``rgb = P^T y + mu``, ``P`` orthonormal: :meth:`ColorSpace.inverse`), the region's Rd is
clipped to ``[RD_MIN, RD_MAX]`` (physical: ``0 <= Rd < 1``); texels outside
the region are the source's, bit for bit.

CDF inversion (:func:`match_quantiles`): each value's quantile ``q`` in its
own distribution (a fine histogram of ``n_fine`` = 4096 bins over its range,
linear within a bin: O(N), no sort), then ``v' = Q'(q)``, the target's
quantile function interpolated linearly between its 4096 points; it is
evaluated at the fine bins' edges and interpolated linearly within a fine
bin (one gather per value instead of a search): a compiled loop (numba),
one pass for the range, one for the fine histogram, one for the map.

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

import functools
from dataclasses import dataclass

import numba
import numpy as np

from faceskin.analysis.histograms import (N_BINS, ColorSpace, band_mask, channel_bands, fill_outside_skin,
                                          normalize_histograms)
from faceskin.errors import InputError
from faceskin.edit.pyramid import cached_pyramid, supports
from faceskin.geometry.pushpull import fill_holes

__all__ = ["ALBEDO_NOISE", "HB_ITERATIONS", "N_QUANTILES", "RD_MAX", "RD_MIN", "TARGET_KINDS", "AlbedoMatch", "AlbedoTarget",
           "albedo_target", "finest_band_structure", "histogram_distance", "match_albedo", "match_quantiles",
           "quantile_function", "region_histograms", "target_histograms"]

HB_ITERATIONS = 5
"""Heeger-Bergen iterations (the paper's "about 5")."""
ALBEDO_NOISE = 0.02
"""Noise added to the source before matching, a fraction of each channel's standard deviation over the region."""
RD_MIN, RD_MAX = 1e-4, 0.999
"""Physical bounds of an edited Rd (the skin mask needs Rd > 0; the dipole needs Rd < 1)."""
N_FINE = 4096
N_QUANTILES = 4096
"""Points of a target's quantile function, ``p = (k + 1/2) / N_QUANTILES``."""
MIN_MATCH_TEXELS = 200
"""A ``"realised"`` target's bands of fewer texels over the region are not matched in the iterations (module docstring)."""


def target_histograms(H_source, dH) -> np.ndarray:
    """``norm(max(norm(H_source) + dH, 0))`` ``(256, n_bands, 3)`` (module docstring)."""
    H = normalize_histograms(H_source)
    dH = np.asarray(dH, dtype=np.float64)
    if dH.shape != H.shape:
        raise InputError(f"the histogram change {dH.shape} does not match the histograms {H.shape}")
    return normalize_histograms(np.maximum(H + dH, 0.0))


def quantile_function(v, *, n: int = N_QUANTILES, n_fine: int = N_FINE) -> np.ndarray:
    """``Q(p_k)``, ``p_k = (k + 1/2) / n``, of the values ``v (N,)``: a fine histogram's CDF inverted, linear within a fine bin."""
    v = np.asarray(v, dtype=np.float64)
    if v.size == 0:
        raise InputError("a quantile function needs at least one value")
    lo, hi = float(v.min()), float(v.max())
    p = (np.arange(n) + 0.5) / n
    if not hi > lo:
        return np.full(n, lo)
    idx = np.minimum(((v - lo) * (n_fine / (hi - lo))).astype(np.int64), n_fine - 1)
    cdf = np.concatenate([[0], np.cumsum(np.bincount(idx, minlength=n_fine))]) / v.size
    cdf = (cdf + 1e-12 * np.arange(cdf.size)) / (1.0 + 1e-12 * n_fine)  # strictly increasing over empty fine bins
    return np.interp(p, cdf, np.linspace(lo, hi, n_fine + 1))


def match_quantiles(v, quantiles, *, n_fine: int = N_FINE) -> np.ndarray:
    """Values ``v (N,)`` mapped by CDF inversion onto the quantile function ``quantiles (M,)`` (module docstring)."""
    v = np.ascontiguousarray(v, dtype=np.float64)
    q = np.ascontiguousarray(quantiles, dtype=np.float64)
    if q.size == 0:
        raise InputError("an empty quantile function")
    out = np.empty_like(v)
    if v.size:
        _match_kernel(v.ravel(), q, int(n_fine), out.ravel())
    return out


@numba.njit(cache=True)
def _interp_uniform(x, q):  # pragma: no cover - numba kernel
    """``np.interp(x, (k + 1/2) / M, q)`` on the uniform grid of ``q``'s M points (flat outside)."""
    m = q.size
    t = x * m - 0.5
    if t <= 0.0:
        return q[0]
    if t >= m - 1:
        return q[m - 1]
    k = int(t)
    return q[k] + (t - k) * (q[k + 1] - q[k])


@numba.njit(cache=True)
def _match_kernel(v, q, n_fine, out):  # pragma: no cover - numba kernel
    n = v.size
    lo, hi = v[0], v[0]
    for i in range(n):
        lo = min(lo, v[i])
        hi = max(hi, v[i])
    if not hi > lo:
        c = _interp_uniform(0.5, q)
        for i in range(n):
            out[i] = c
        return
    scale = n_fine / (hi - lo)
    cum = np.zeros(n_fine + 1, dtype=np.int64)
    for i in range(n):
        cum[min(int((v[i] - lo) * scale), n_fine - 1) + 1] += 1
    mapped = np.empty(n_fine + 1)
    acc = 0
    for j in range(n_fine + 1):  # at the fine edges; the extremes half a sample inside, not on empty bins' edges
        acc += cum[j]
        mapped[j] = _interp_uniform(min(max(acc / n, 0.5 / n), 1.0 - 0.5 / n), q)
    for i in range(n):
        x = (v[i] - lo) * scale
        k = min(int(x), n_fine - 1)
        f = min(max(x - k, 0.0), 1.0)
        out[i] = mapped[k] + f * (mapped[k + 1] - mapped[k])


@dataclass(frozen=True)
class AlbedoTarget:
    """What :func:`match_albedo` matches to (module docstring).

    Attributes
    ----------
    quantiles : (N_QUANTILES, n_bands, 3), ``Q'`` in value units
    histograms : (256, n_bands, 3), ``Q'``'s normalised histograms on ``edges``
    edges : (n_bands, 3, 257), the database's edges, widened to ``Q'``'s range
    source_histograms : (256, n_bands, 3) int64, the source's counts over the region on ``edges``
    image : (H, W, 3) float64, a ``"realised"`` target's map in the decorrelated space
        (:func:`_realised_image`), the matching's first step; None otherwise
    """

    quantiles: np.ndarray
    histograms: np.ndarray
    edges: np.ndarray
    source_histograms: np.ndarray
    image: np.ndarray | None = None


def _channel_pyramid(y_ch, height: int):
    """``(bands, reconstruct)`` of one channel: its pyramid bands (high-pass, oriented, low-pass) and the inverse."""
    if supports(y_ch.shape[0], height) and y_ch.shape[0] == y_ch.shape[1]:
        pyr = cached_pyramid(y_ch.shape[0], height)
        return pyr.bands(y_ch), pyr.reconstruct
    import pyrtools as pt

    pyr = pt.pyramids.SteerablePyramidFreq(y_ch, height=height, order=3)
    keys = _pyrtools_keys(height)

    def reconstruct(bands):
        for k, band in zip(keys, bands):
            pyr.pyr_coeffs[k] = band
        return np.asarray(pyr.recon_pyr(), dtype=np.float64)

    return [np.asarray(pyr.pyr_coeffs[k], dtype=np.float64) for k in keys], reconstruct


def _region_bands(y, reg, height: int):
    """Per channel, the bands ``[image, pyramid bands...]`` of the decorrelated map ``y``, each with the region's mask."""
    for ch in range(3):
        bands = [y[..., ch]] + _channel_pyramid(y[..., ch], height)[0]
        yield ch, [(band, band_mask(reg, band.shape)) for band in bands]


def _affine(v, step, dm, ds, mean=None):
    """``m + step dm + exp(ds) (v - m)``: a band moved by a location and a log-scale; ``m`` the mean of ``v`` by default."""
    mean = v.mean() if mean is None else mean
    return mean + step * dm + np.exp(ds) * (v - mean)


def _realised_image(y, skin, reg, edges, dm, ds, color_space: ColorSpace):
    """The decorrelated map whose bands over ``reg`` are the source's, each moved by its own ``dm``, ``ds``.

    Per channel: the pyramid of ``y``, every band's texels over the region
    moved by :func:`_affine` (``dm``, ``ds`` of that band, the mean taken over
    the region, applied to the whole band: the texels off the skin are the
    push-pull fill, which must follow or the step at the skin's border rings
    into every band; the image's own change is what the bands' sum makes of
    it), reconstructed; the skin outside the region reset to the source, the
    region's Rd clipped to ``[RD_MIN, RD_MAX]`` as the matched map is, and the
    texels off the skin filled by push-pull, as the matching does (module
    docstring, "Target").
    """
    height = (edges.shape[0] - 3) // 4
    z = np.empty_like(y)
    for ch in range(3):
        bands, reconstruct = _channel_pyramid(y[..., ch], height)
        for b, band in enumerate(bands, start=1):
            m = band_mask(reg, band.shape)
            if m.any():
                e = edges[b, ch]
                band[:] = _affine(band, (e[-1] - e[0]) / N_BINS, dm[b, ch], ds[b, ch], mean=band[m].mean())
        z[..., ch] = reconstruct(bands)
    outside = skin & ~reg
    z[outside] = y[outside]
    z[reg] = _physical(z[reg], color_space)
    return fill_holes(z, skin) if not skin.all() else z


def _physical(y, color_space: ColorSpace) -> np.ndarray:
    """Decorrelated values ``(N, 3)`` whose Rd is clipped to ``[RD_MIN, RD_MAX]``; the others unchanged."""
    rgb = color_space.inverse(y)
    out = np.array(y, dtype=np.float64)
    bad = ((rgb < RD_MIN) | (rgb > RD_MAX)).any(axis=-1)
    out[bad] = color_space.transform(np.clip(rgb[bad], RD_MIN, RD_MAX))
    return out


TARGET_KINDS = ("realised", "moments")
"""How :func:`albedo_target` moves the source: through one image (default), or each band on its own."""


def albedo_target(albedo, skin, region, color_space: ColorSpace, edges, d_location, d_log_scale, *,
                  kind: str = "realised") -> AlbedoTarget:
    """The target of the source ``albedo``'s ``region``, its bands moved by ``d_location`` (bins) and ``d_log_scale``.

    ``d_location``, ``d_log_scale``: ``(n_bands, 3)``
    (:func:`faceskin.analysis.trait_vectors.delta_moments`; module docstring).
    ``kind="realised"``: the quantile functions of one image, the source with
    every band moved (:func:`_realised_image`); ``"moments"``: each band's
    quantile function moved on its own (not the bands of any one image).
    """
    if kind not in TARGET_KINDS:
        raise InputError(f"unknown target kind {kind!r}; kinds: {', '.join(TARGET_KINDS)}")
    a = np.asarray(albedo, dtype=np.float64)
    skin = np.asarray(skin, dtype=bool)
    reg = np.asarray(region, dtype=bool) & skin
    edges = np.asarray(edges, dtype=np.float64)
    dm = np.asarray(d_location, dtype=np.float64)
    ds = np.asarray(d_log_scale, dtype=np.float64)
    n_bands = edges.shape[0]
    if edges.ndim != 3 or edges.shape[1:] != (3, N_BINS + 1) or (n_bands - 3) % 4:
        raise InputError(f"edges must be (4 h + 3, 3, {N_BINS + 1}), got {edges.shape}")
    if dm.shape != (n_bands, 3) or ds.shape != (n_bands, 3):
        raise InputError(f"the location / scale changes {dm.shape}, {ds.shape} do not match the edges' {n_bands} bands")
    if not reg.any():
        raise InputError("the region to match has no skin texels")
    y = color_space.transform(fill_outside_skin(a, skin))
    z = _realised_image(y, skin, reg, edges, dm, ds, color_space) if kind == "realised" else None
    p = (np.arange(N_QUANTILES) + 0.5) / N_QUANTILES
    Q = np.empty((N_QUANTILES, n_bands, 3))
    H = np.empty((N_BINS, n_bands, 3))
    E = np.empty(edges.shape)
    src = np.zeros((N_BINS, n_bands, 3), dtype=np.int64)
    moved = _region_bands(z, reg, (n_bands - 3) // 4) if z is not None else None
    for ch, bands in _region_bands(y, reg, (n_bands - 3) // 4):
        zb = next(moved)[1] if moved is not None else None
        for b, (band, m) in enumerate(bands):
            e = edges[b, ch]
            step = (e[-1] - e[0]) / N_BINS
            if zb is None:
                q = _affine(quantile_function(band[m]), step, dm[b, ch], ds[b, ch])
            else:
                q = quantile_function(zb[b][0][m])
            E[b, ch] = np.linspace(min(e[0], q[0]), max(e[-1], q[-1]), N_BINS + 1)
            C = np.interp(E[b, ch], q + 1e-9 * step * np.arange(q.size), p, left=0.0, right=1.0)
            C[0], C[-1] = 0.0, 1.0
            Q[:, b, ch], H[:, b, ch] = q, np.maximum(np.diff(C), 0.0)
            src[:, b, ch] = _bin_counts(band[m], E[b, ch])
    return AlbedoTarget(quantiles=Q, histograms=normalize_histograms(H), edges=E, source_histograms=src,
                        image=z)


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


def match_albedo(albedo, skin, target: AlbedoTarget, color_space: ColorSpace, *, region=None,
                 iterations: int = HB_ITERATIONS, noise: float = ALBEDO_NOISE,
                 seed: int | np.random.Generator = 0) -> AlbedoMatch:
    """Heeger-Bergen match of ``albedo``'s region to ``target`` (:func:`albedo_target`; module docstring).

    Parameters
    ----------
    albedo : (H, W, 3) array_like, Rd
    skin : (H, W) bool, the skin texels (the analysis' mask)
    target : AlbedoTarget, made for this albedo and region
    color_space : ColorSpace, the database's
    region : (H, W) bool, optional; the texels matched (within ``skin``; default all skin)
    iterations : int
    noise : float, >= 0
    seed : int or Generator
    """
    a = np.asarray(albedo, dtype=np.float64)
    skin = np.asarray(skin, dtype=bool)
    edges = np.asarray(target.edges, dtype=np.float64)
    n_bands = edges.shape[0]
    if target.quantiles.shape != (N_QUANTILES, n_bands, 3) or edges.shape[1:] != (3, N_BINS + 1):
        raise InputError(f"target quantiles {target.quantiles.shape} and edges {edges.shape} do not agree")
    if int(iterations) < 1 or not (noise >= 0):
        raise InputError(f"iterations must be >= 1 and noise >= 0, got {iterations}, {noise}")
    height = (n_bands - 3) // 4
    reg = skin if region is None else (np.asarray(region, dtype=bool) & skin)
    if not reg.any():
        raise InputError("the region to match has no skin texels")
    rng = np.random.default_rng(seed)
    Qt = target.quantiles
    y0 = color_space.transform(fill_outside_skin(a, skin))
    realised = target.image is not None
    if realised and target.image.shape != y0.shape:
        raise InputError(f"the target's image {target.image.shape} does not match the albedo's {y0.shape}")
    y = np.array(target.image if realised else y0, dtype=np.float64)  # the first step (module docstring)
    if noise > 0:
        sd = y[reg].std(axis=0)  # the spread of the first step's image (a realised target's, or the source)
        y[reg] += rng.standard_normal((int(reg.sum()), 3)) * (float(noise) * sd)
    if not realised:  # Heeger-Bergen's first step: the image's histogram, before any band's
        for ch in range(3):
            y[reg, ch] = match_quantiles(y[reg, ch], Qt[:, 0, ch])
        if not skin.all():
            y = fill_holes(y, skin)
    for it in range(int(iterations)):
        last = it == int(iterations) - 1
        for ch in range(3):
            bands, reconstruct = _channel_pyramid(y[..., ch], height)
            for b, band in enumerate(bands, start=1):
                m = band_mask(reg, band.shape)
                if not realised or m.sum() >= MIN_MATCH_TEXELS:
                    band[m] = match_quantiles(band[m], Qt[:, b, ch])
            img = reconstruct(bands)
            img[reg] = match_quantiles(img[reg], Qt[:, 0, ch])
            y[..., ch] = img
        outside = skin & ~reg
        y[outside] = y0[outside]
        y[reg] = _physical(y[reg], color_space)
        if not (realised or skin.all() or last):  # the gutter follows the edited skin (see the module docstring)
            y = fill_holes(y, skin)
    rgb = color_space.inverse(y)
    out = a.copy()
    out[reg] = np.clip(rgb[reg], RD_MIN, RD_MAX)
    out = out.astype(np.float32)
    after = region_histograms(out, skin, reg, color_space, edges)
    return AlbedoMatch(albedo=out, distance_before=histogram_distance(target.source_histograms, target.histograms),
                       distance_after=histogram_distance(after, target.histograms), histograms=after)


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
    out = np.zeros((N_BINS, n_bands, 3), dtype=np.int64)
    for ch, bands in _region_bands(y, reg, height):
        for b, (band, m) in enumerate(bands):
            out[:, b, ch] = _bin_counts(band[m], edges[b, ch])
    return out


def _pyrtools_keys(height: int) -> list:
    return ["residual_highpass"] + [(lev, o) for lev in range(height) for o in range(4)] + ["residual_lowpass"]


def finest_band_structure(a, b, skin, color_space: ColorSpace, height: int, *,
                          standardize: bool = False, term: str = "ssim") -> np.ndarray:
    """SSIM of the finest bands (high-pass and level 0) of two albedo maps, ``(5, 3)`` per (band, channel).

    ``term="ssim"``: scikit-image's ``structural_similarity`` (7 x 7 uniform
    windows, ``K1 = 0.01``, ``K2 = 0.03``), the mean of its local map over the
    skin texels, ``data_range`` the source band's range over the skin;
    ``term="structure"``: its structure term alone over the same windows,
    ``s = (sigma_ab + C3) / (sigma_a sigma_b + C3)``, ``C3 = (K2 L)^2 / 2``
    (Wang et al. 2004, eq. 9), which no local change of contrast lowers.
    With ``standardize`` each band is first scaled to unit standard deviation
    over the skin: SSIM's contrast term then no longer counts the change of a
    band's amplitude the edit asks for (a darker skin has weaker detail in
    absolute terms), only the structure.
    """
    from scipy.ndimage import uniform_filter
    from skimage.metrics import structural_similarity

    if term not in ("ssim", "structure"):
        raise InputError(f"term must be 'ssim' or 'structure', got {term!r}")
    skin = np.asarray(skin, dtype=bool)
    ya = color_space.transform(fill_outside_skin(a, skin))
    yb = color_space.transform(fill_outside_skin(b, skin))
    out = np.zeros((5, 3))
    win, k2 = 7, 0.03
    for ch in range(3):
        ba = channel_bands(ya[..., ch], height)[1:6]
        bb = channel_bands(yb[..., ch], height)[1:6]
        for k, (u, v) in enumerate(zip(ba, bb)):
            if standardize:
                u, v = u / (u[skin].std() or 1.0), v / (v[skin].std() or 1.0)
            L = float(np.ptp(u[skin])) or 1.0
            if term == "ssim":
                _, smap = structural_similarity(u, v, data_range=L, full=True)
            else:  # skimage's windows and sample covariances
                f = functools.partial(uniform_filter, size=win)
                ddof = win * win / (win * win - 1.0)
                mu, mv = f(u), f(v)
                su = np.sqrt(np.maximum(ddof * (f(u * u) - mu * mu), 0.0))
                sv = np.sqrt(np.maximum(ddof * (f(v * v) - mv * mv), 0.0))
                c3 = (k2 * L) ** 2 / 2.0
                smap = (ddof * (f(u * v) - mu * mv) + c3) / (su * sv + c3)
            out[k, ch] = float(smap[skin].mean())
    return out
