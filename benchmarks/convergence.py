"""Converged renders (issue 17): every render path against a brute-force reference of the same scene.

The scene: the ICT head of ``make_subject(Traits(), seed=0, size=256, shape="ict:0", subsurface="dipole",
surface="oil")`` (dipole, so that every path renders it), the default camera, the demo's key light
``250,200,650``. The render: the picture settings, ``spp=4``, ``adaptive_spp=16`` (edge pixels again at
4x4), ``irradiance_size=1024`` (``--irradiance-size``; each texel the area mean of the default 2x2
sub-texel samples), the texture path's Gaussians narrower than 1.5 texels gathered at the camera samples
(``gather_sigma_texels``, ``--gather``), the hierarchical path's near field over the sub-texels with the
sample's own core (``near_sub_texels``, ``near_core``); the reference:
:func:`faceskin.experiments.convergence.reference_options` (4x4 samples in every pixel, the hierarchy's
eps / 4, the irradiance texture / surfels twice as fine, at most 4096^2). With ``--one-pass`` the
render is also made without the adaptive pass (``spp=4``), for comparison.

Prints, per path and size, the relative RMSE on skin pixels and the worst 16x16 block (where), and
the seconds of the render and of the reference.

Usage::

    python benchmarks/convergence.py                                  # 512 and 1024, every path
    python benchmarks/convergence.py --sizes 512 --modes texture,brdf --one-pass
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace


def main():
    from faceskin.render.sample_gather import GATHER_SIGMA_TEXELS

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="512,1024")
    ap.add_argument("--modes", default="none,brdf,texture,hierarchical")
    ap.add_argument("--irradiance-size", type=int, default=1024)
    ap.add_argument("--one-pass", action="store_true", help="also the render without the adaptive pass")
    ap.add_argument("--gather", type=float, default=GATHER_SIGMA_TEXELS,
                    help="texture path: gather_sigma_texels (0: the Gaussians narrower than half a texel as deltas)")
    args = ap.parse_args()

    from faceskin.experiments.convergence import image_errors, reference_options
    from faceskin.render.cameras import default_camera, light_from_text
    from faceskin.render.renderer import Renderer, RenderOptions
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    model = make_subject(Traits(), seed=0, size=256, shape="ict:0", subsurface="dipole", surface="oil")
    light = light_from_text("250,200,650")
    print("| path | size | render | global | worst 16x16 block (row, col) | render s | reference s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for size in (int(s) for s in args.sizes.split(",")):
        cam = default_camera(model, size)
        for mode in args.modes.split(","):
            opts = RenderOptions(subsurface=mode, spp=4, adaptive_spp=16, irradiance_size=args.irradiance_size,
                                 gather_sigma_texels=args.gather if mode == "texture" else 0.0,
                                 near_sub_texels=mode == "hierarchical", near_core=mode == "hierarchical")
            t0 = time.perf_counter()
            ref = Renderer(model, reference_options(opts, model.size)).render(cam, [light])
            t_ref = time.perf_counter() - t0
            variants = [("spp 4 + adaptive 16", opts)] + ([("spp 4", replace(opts, adaptive_spp=None))]
                                                          if args.one_pass else [])
            for label, o in variants:
                t0 = time.perf_counter()
                res = Renderer(model, o).render(cam, [light])
                t_res = time.perf_counter() - t0
                e = image_errors(res.radiance, ref.radiance, ref.coverage)
                print(f"| {mode} | {size}^2 | {label} | {100 * e.global_rmse:.2f} % | {100 * e.worst_block:.2f} % "
                      f"{e.worst_at} | {t_res:.1f} | {t_ref:.1f} |", flush=True)


if __name__ == "__main__":
    main()
