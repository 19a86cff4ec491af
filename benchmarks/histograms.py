"""Benchmark: the albedo histograms H of one 2048^2 map -- faceskin's pass against a plain pyrtools loop over bands.

Both compute the same steerable pyramid (``pyrtools`` ``SteerablePyramidFreq``,
height 7, order 3) of each of the three decorrelated channels and the same
256-bin counts over the skin and two regions (beard / no beard), 31 bands x 3
channels x 3 masks: faceskin's :func:`faceskin.analysis.histograms.face_histograms`
(each band once, one ``searchsorted`` a band, one ``bincount`` a region and
channel) against a loop calling ``numpy.histogram`` per band and mask. Also
timed: the pyramid alone (the floor both share). The counts must agree exactly.

The map is synthetic (seeded): a smooth skin-like albedo with fine noise,
skin an ellipse covering ~60 % of the texture, a beard band in its lower third.

Usage::

    python benchmarks/histograms.py [--size 2048] [--repeat 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _map(size: int, seed: int = 0):
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    base = np.array([0.45, 0.30, 0.22])
    coarse = gaussian_filter(rng.normal(0, 1, (size, size, 3)), (size / 32, size / 32, 0)) * size / 32 * 0.02
    fine = rng.normal(0, 0.01, (size, size, 3))
    albedo = np.clip(base + coarse + fine, 1e-3, 0.95).astype(np.float32)
    y, x = (np.mgrid[0:size, 0:size] + 0.5) / size - 0.5
    skin = (x / 0.45) ** 2 + (y / 0.42) ** 2 < 1.0
    beard = skin & (y > 0.14)
    albedo[~skin] = 0.0
    return albedo, skin, beard


def main() -> None:
    import pyrtools as pt

    from faceskin.analysis.histograms import (band_mask, band_ranges, edges_from_ranges, face_histograms,
                                              fill_outside_skin, fit_color_space, pyramid_height)

    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    albedo, skin, beard = _map(args.size)
    height = pyramid_height(args.size)
    color = fit_color_space(albedo[skin][:: max(1, int(skin.sum()) // 200000)])
    edges = edges_from_ranges(band_ranges(albedo, skin, color, height))
    regions = {"beard": beard, "no_beard": skin & ~beard}

    def ours():
        return face_histograms(albedo, skin, regions, color, edges)

    def plain():
        y = color.transform(fill_outside_skin(albedo, skin))
        out = {name: np.zeros((256, edges.shape[0], 3), dtype=np.int64) for name in ("skin", *regions)}
        masks = {"skin": skin, **regions}
        for ch in range(3):
            pyr = pt.pyramids.SteerablePyramidFreq(y[..., ch], height=height, order=3)
            bands = [y[..., ch], pyr.pyr_coeffs["residual_highpass"]]
            bands += [pyr.pyr_coeffs[(lev, o)] for lev in range(height) for o in range(4)]
            bands += [pyr.pyr_coeffs["residual_lowpass"]]
            for b, band in enumerate(bands):
                for name, m in masks.items():
                    out[name][:, b, ch] = np.histogram(band[band_mask(m, band.shape)], bins=edges[b, ch])[0]
        return out

    def pyramid_only():
        y = color.transform(fill_outside_skin(albedo, skin))
        for ch in range(3):
            pt.pyramids.SteerablePyramidFreq(y[..., ch], height=height, order=3)

    fns = {"faceskin face_histograms": ours, "plain pyrtools loop + np.histogram": plain,
           "fill + colour + pyramid only (floor)": pyramid_only}
    times = {name: np.inf for name in fns}
    results = {}
    ours()  # compile the counting kernel (numba cache) outside the timings
    for _ in range(args.repeat):  # interleaved rounds, best of each: a shared machine's load hits all alike
        for name, fn in fns.items():
            t0 = time.perf_counter()
            results[name] = fn()
            times[name] = min(times[name], time.perf_counter() - t0)
    a, b = results["faceskin face_histograms"], results["plain pyrtools loop + np.histogram"]
    same = all(np.array_equal(a[k], b[k]) for k in a)
    floor = times["fill + colour + pyramid only (floor)"]
    print(f"albedo {args.size}^2, pyramid height {height} ({4 * height + 3} bands), {int(skin.sum())} skin texels, "
          f"3 masks x 3 channels; best of {args.repeat} interleaved rounds; counts identical: {same}")
    print(f"| {'implementation':40s} | {'wall s':>7s} | {'histogramming s (wall - floor)':>30s} |")
    print(f"| {'-' * 40} | {'-' * 7} | {'-' * 30} |")
    for name, t in times.items():
        print(f"| {name:40s} | {t:7.2f} | {t - floor:30.2f} |")
    ours_t, plain_t = times["faceskin face_histograms"], times["plain pyrtools loop + np.histogram"]
    print(f"ratio plain / faceskin: {plain_t / ours_t:.2f}x whole; "
          + (f"{(plain_t - floor) / (ours_t - floor):.2f}x on the histogramming alone" if ours_t > floor else
             "the histogramming alone below the timing noise"))
    if not same:
        raise SystemExit("counts differ")


if __name__ == "__main__":
    main()
