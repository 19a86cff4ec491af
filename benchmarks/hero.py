"""The demo's opening pictures (issue 17, "the hero pictures"): where their time goes, and the incidence gain.

Two tables, one run:

1. The angular weighting's incidence gain over the light samples of a render: the renderer's loop called
   ``faceskin.model.angular.incidence_gain(alpha, cos_i)`` once per light sample (the albedo's table
   search redone every time); it now finds the albedo's interpolation once (``angular.IncidenceGain``)
   and evaluates each light's cosines in its numba kernel. Both on the same points and cosines, same run.
   ``incidence_gain`` itself now runs the same kernel (one copy of the interpolation), so the first row
   measures the per-light albedo search, no longer the numpy interpolation the renderer had.
2. ``faceskin.experiments.hero.hero_pictures`` with the demo's ``HeroConfig`` (``--quick``: the demo's
   quick mode): seconds per stage (subject, studio render, environment render, the frontal key-light
   render, the three.js frame).

Usage::

    NUMBA_NUM_THREADS=2 PYTHONPATH=src .venv/bin/python benchmarks/hero.py [--quick] [--points 1000000]
        [--lights 24] [--out DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--points", type=int, default=1_000_000)
    ap.add_argument("--lights", type=int, default=24)
    ap.add_argument("--out", default="/tmp/faceskin-hero")
    args = ap.parse_args()

    from faceskin.model import angular

    rng = np.random.default_rng(0)
    alpha = rng.uniform(0.6, 0.999, (args.points, 3))
    cosines = rng.uniform(-0.1, 1.0, (args.lights, args.points))
    angular.IncidenceGain(alpha[:10])(cosines[0, :10])  # compile
    t = time.perf_counter()
    ref = sum(angular.incidence_gain(alpha, c[:, None]) for c in cosines)
    t_old = time.perf_counter() - t
    t = time.perf_counter()
    gain = angular.IncidenceGain(alpha)
    new = sum(gain(c) for c in cosines)
    t_new = time.perf_counter() - t
    print(f"| incidence gain, {args.points} points x {args.lights} light samples | s |\n| --- | ---: |")
    print(f"| `incidence_gain` per light (the albedo's search each time) | {t_old:.2f} |")
    print(f"| `IncidenceGain` (albedo once, numba per light) | {t_new:.2f} |")
    print(f"| ratio | {t_old / t_new:.1f}x |  (max |difference| {np.abs(new - ref).max():.1e})\n")

    from faceskin.experiments.demo import HEAD_DIR, HEAD_SCALE_MM
    from faceskin.experiments.hero import HeroConfig, hero_pictures
    from faceskin.render.cameras import light_from_text

    cfg = HeroConfig.quick() if args.quick else HeroConfig()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    res = hero_pictures(out, HEAD_DIR, head_scale_mm=HEAD_SCALE_MM, config=cfg,
                        key_light=light_from_text("250,200,650"))
    total = time.perf_counter() - t
    print(f"| hero stage ({cfg.map_size}^2 maps, {cfg.render_size}^2, spp {cfg.spp} + {cfg.adaptive_spp}) | s |")
    print("| --- | ---: |")
    for k, v in res["seconds"].items():
        print(f"| {k} | {v:.1f} |")
    print(f"| total | {total:.1f} |")


if __name__ == "__main__":
    main()
