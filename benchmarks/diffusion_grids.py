"""Benchmark: texture-space diffusion on coarse grids (the default) against every blur on the full texture.

The dome capture's subsurface term (``RenderOptions(subsurface="texture")``)
of the CLI's default subject (1024^2 maps) through the 16-camera dome at
512^2, noise-free radiance (no imager), under three lights: the default
(``diffusion_coarse_sigma = COARSE_SIGMA_TEXELS``: the two widest of the ten
Gaussians on grids 2x and 4x coarser) against ``None`` (every blur on the
texture, the code before). Prints the subsurface term's time a light for both, in
the same run, and the differences of the rendered radiance on lit pixels
(relative RMSE, the 99.9th percentile and the maximum of the relative
difference) beside the imager's own noise there (1.56 %, benchmarks/README.md).

Usage::

    python benchmarks/diffusion_grids.py
"""

from __future__ import annotations

import time

import numpy as np


def main() -> None:
    from faceskin.render.diffusion import COARSE_SIGMA_TEXELS
    from faceskin.render.renderer import Renderer, RenderOptions, emitter_samples
    from faceskin.rig.dome import make_dome
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    subject = make_subject(Traits(31, "male", "caucasian"), seed=4242, size=1024)
    rig = make_dome(150, 16, 512)
    lights = (3, 70, 120)
    images, per_light = {}, {}
    for name, coarse in (("coarse grids (default)", COARSE_SIGMA_TEXELS), ("full texture", None)):
        ren = Renderer(subject, RenderOptions(subsurface="texture", interpolation="trilinear", spp=1,
                                              diffusion_coarse_sigma=coarse))
        views = [ren.view(c) for c in rig.cameras]
        images[name] = [ren.shade_radiance(views, [rig.lights[li]]) for li in lights]  # prepares the diffusion once
        emitters = emitter_samples([rig.lights[lights[0]]], ren.options)
        t = []
        for _ in range(3):
            t0 = time.perf_counter()
            ren.subsurface_exitance(views, emitters)  # transmitted irradiance, diffusion, 16 lookups
            t.append(time.perf_counter() - t0)
        per_light[name] = min(t)
    a_all, b_all = images["coarse grids (default)"], images["full texture"]
    num = den = 0.0
    rel, rel_bright = [], []
    for a_l, b_l in zip(a_all, b_all):
        for a, b in zip(a_l, b_l):
            lit = b.sum(-1) > 1e-3 * b.sum(-1).max()
            d, ref = a[lit], b[lit]
            num += float(((d - ref) ** 2).sum())
            den += float((ref ** 2).sum())
            r = np.abs(d - ref) / np.maximum(ref, 1e-12)
            rel.append(r.ravel())
            rel_bright.append(r[ref > 0.01 * b.max()].ravel())
    rel, rel_bright = np.concatenate(rel), np.concatenate(rel_bright)
    print("| diffusion | subsurface term, seconds a light (1024^2 texture, 16 views) |")
    print("| --- | ---: |")
    for name, sec in per_light.items():
        print(f"| {name} | {sec:.3f} |")
    print(f"| ratio | {per_light['full texture'] / per_light['coarse grids (default)']:.2f}x |")
    print()
    print(f"radiance, 16 cameras x {len(lights)} lights at 512^2, lit pixels: relative RMSE {np.sqrt(num / den):.2e}; "
          f"relative difference 99.9th percentile {np.percentile(rel, 99.9):.2e}, max {rel.max():.2e} "
          f"(pixels above 1 % of the image's peak: max {rel_bright.max():.2e})")


if __name__ == "__main__":
    main()
