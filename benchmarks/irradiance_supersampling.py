"""Render time of the irradiance texels' sub-texel samples (issue 17): the demo's texture-path setting.

The ICT head of ``benchmarks/convergence.py`` at ``--size`` (default 1024^2), ``RenderOptions(subsurface=
"texture", irradiance_size=--irradiance-size, spp=4, adaptive_spp=16)``, once per ``irradiance_supersampling``
in ``--factors`` (each texel the area mean of f x f sub-texel samples; 1: the centre's value), ``--repeats``
times each. Prints a table of wall seconds.

Usage::

    python benchmarks/irradiance_supersampling.py [--size 1024] [--irradiance-size 2048] [--factors 1,2]
"""

from __future__ import annotations

import argparse
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--irradiance-size", type=int, default=2048)
    ap.add_argument("--factors", default="1,2")
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()

    from faceskin.render.cameras import default_camera, light_from_text
    from faceskin.render.renderer import Renderer, RenderOptions
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    model = make_subject(Traits(), seed=0, size=256, shape="ict:0", subsurface="dipole", surface="oil")
    light = light_from_text("250,200,650")
    cam = default_camera(model, args.size)
    print("| irradiance_supersampling | wall s |")
    print("| --- | ---: |")
    for _ in range(args.repeats):
        for f in (int(x) for x in args.factors.split(",")):
            opts = RenderOptions(subsurface="texture", irradiance_size=args.irradiance_size, spp=4, adaptive_spp=16,
                                 irradiance_supersampling=f)
            t0 = time.perf_counter()
            Renderer(model, opts).render(cam, [light])
            print(f"| {f} | {time.perf_counter() - t0:.1f} |", flush=True)


if __name__ == "__main__":
    main()
