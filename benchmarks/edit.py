"""Benchmark: one full albedo edit of a 2048^2 map -- Heeger-Bergen matching, 5 iterations (faceskin.edit.albedo).

A synthetic skin-like map (the same generator as ``benchmarks/histograms.py``:
smooth colour variation with fine noise, skin an ellipse over ~60 % of the
texture), a colour space fitted to it, the histogram edges over it and a
darker, lower-contrast copy of it, and a target: every band of the source
moved by the difference of the two maps' locations and log-scales (the way a
trait vector moves them, :func:`faceskin.analysis.trait_vectors.quantile_moments`).
Timed, for each target kind (``--target``): the target
(:func:`faceskin.edit.albedo.albedo_target`: 3 pyramids, 93 quantile
functions; the ``"realised"`` kind 3 more pyramids and reconstructions) and :func:`faceskin.edit.albedo.match_albedo` (noise,
the image match, 5 x (3 pyramids of height 7, 30 band matches each, 3
reconstructions, the image match, the push-pull fill), back to RGB, and the
after histograms). Also timed: one pyramid build + reconstruction of one
channel (pyrtools), the floor.

Usage::

    python benchmarks/edit.py [--size 2048] [--iterations 5]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--target", default="realised,moments", help="albedo target kinds, timed one after the other")
    args = ap.parse_args()

    import sys

    sys.path.insert(0, os.path.dirname(__file__))
    import pyrtools as pt

    from histograms import _map  # the shared synthetic map

    from faceskin.analysis import histograms as hist
    from faceskin.analysis.trait_vectors import quantile_moments
    from faceskin.edit.albedo import albedo_target, match_albedo

    albedo, skin, _ = _map(args.size)
    darker = albedo.copy()
    darker[skin] = 0.55 * albedo[skin] + 0.02 * (albedo[skin] - albedo[skin].mean(axis=0))
    height = hist.pyramid_height(args.size)
    color = hist.fit_color_space(albedo[skin][::50])
    edges = hist.edges_from_ranges(np.stack([hist.band_ranges(a, skin, color, height) for a in (albedo, darker)]))
    Hs = hist.face_histograms(albedo, skin, {}, color, edges)["skin"]
    Hd = hist.face_histograms(darker, skin, {}, color, edges)["skin"]
    (ms, ss), (md, sd) = quantile_moments(Hs), quantile_moments(Hd)

    t = time.perf_counter()
    p = pt.pyramids.SteerablePyramidFreq(np.asarray(albedo[..., 0], dtype=np.float64), height=height, order=3)
    p.recon_pyr()
    floor = time.perf_counter() - t
    print(f"size {args.size}^2, height {height}, {args.iterations} iterations, {os.cpu_count()} cpus")
    print(f"one channel's pyramid + reconstruction: {floor:.2f} s (x {3 * args.iterations} in an edit)")
    for kind in args.target.split(","):
        load = os.getloadavg()[0]
        t = time.perf_counter()
        c0 = time.process_time()
        target = albedo_target(albedo, skin, skin, color, edges, md - ms, sd - ss, kind=kind)
        m = match_albedo(albedo, skin, target, color, iterations=args.iterations, seed=0)
        cpu = time.process_time() - c0
        total = time.perf_counter() - t
        ratio = m.distance_after / np.maximum(m.distance_before, 1e-12)
        print(f"{kind} target, full albedo edit (albedo_target + match_albedo): {total:.1f} s wall, {cpu:.1f} s CPU "
              f"(all threads); load average before {load:.1f}; histogram distance after / before, per band (max "
              f"over channels): median {np.median(ratio.max(axis=1)):.3f}, max {ratio.max():.3f}")


if __name__ == "__main__":
    main()
