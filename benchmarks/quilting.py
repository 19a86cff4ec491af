"""Quilting of fitted maps (issue 17): how much of it the imager's noise explains, and where the rest is.

The demo's recovery table prints the texel-to-texel variation of the fitted maps against the ground truth's
(:func:`faceskin.experiments.recovery.map_quilting`: RMS of neighbour differences over the RMS of the
values). The issue's bound is "the ground truth's plus what the imager's noise explains". This script
measures that noise part directly: the demo's subject (an ICT head, 256^2 maps, the honest world) is
photographed twice by the demo's dome (16 cameras x 150 lights at 256^2), the two captures differing only
in the imager's noise seed, and both are fitted on the demo's training split (``--model``: the paper's
model, or faceskin's options). With
``fit = truth + bias + noise`` the noise part of a map's neighbour differences is that of
``(fit_a - fit_b) / sqrt 2`` (over the same RMS of the values).

It also splits the neighbour differences of ``log(fit / truth)`` (green channel) by whether the two texels
were seen by the same number of cameras: a jump where the camera set changes is the fit's own, not noise.

Usage::

    python benchmarks/quilting.py [--work DIR] [--model paper|pbd|transport] [--subject ict|head]
                                  [--lights 150 --cameras 16 --image-size 256 --size 256]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/faceskin-quilting")
    ap.add_argument("--lights", type=int, default=150)
    ap.add_argument("--cameras", type=int, default=16)
    ap.add_argument("--image-size", type=int, default=256)
    ap.add_argument("--size", type=int, default=256)
    ap.add_argument("--subject", default="ict", choices=("ict", "head"),
                    help="the demo's synthetic subject, or its head-scan subject (Lee Perry-Smith; use "
                         "--image-size 128 --size 128 for the demo's head capture)")
    ap.add_argument("--model", default="paper", choices=("paper", "pbd", "transport"),
                    help="the fit's model: the paper's (dipole, its weighting, Fr fs), or faceskin's "
                         "(photon beam diffusion / the transport table, angular weighting, fs)")
    args = ap.parse_args()

    from faceskin.experiments.recovery import holdout_split, map_quilting
    from faceskin.fit.pipeline import FitOptions, fit_capture, subset_capture
    from faceskin.io.basis_cache import cached_default_basis
    from faceskin.io.capture_bundle import read_capture
    from faceskin.io.model_bundle import read_model, write_model
    from faceskin.rig.dome import make_dome
    from faceskin.synth.dome import virtual_capture
    from faceskin.synth.subject import make_subject, sensor_sites
    from faceskin.synth.traits import Traits

    work = Path(args.work)
    subj_dir = work / "subject"
    if not (subj_dir / "model.json").is_file() and args.subject == "ict":  # the demo's subject
        write_model(subj_dir, make_subject(Traits(age=31, gender="male", skin_type="caucasian", condition="normal"),
                                           seed=0, size=args.size, shape="ict", subsurface="transport",
                                           surface="oil"))
    elif not (subj_dir / "model.json").is_file():  # the demo's head-scan subject (its "head scan" stage)
        from faceskin.experiments.demo import HEAD_DIR, HEAD_SCALE_MM
        from faceskin.io.mesh import read_mesh
        from faceskin.synth.subject import read_color_map

        write_model(subj_dir, make_subject(Traits(age=45, gender="male", skin_type="asian", condition="normal"),
                                           seed=1, size=args.size,
                                           mesh=read_mesh(HEAD_DIR / "LeePerrySmith_converted.obj",
                                                          scale=HEAD_SCALE_MM),
                                           color_map=read_color_map(HEAD_DIR / "Map-COL.jpg"),
                                           subsurface="transport", surface="oil"))
    subject = read_model(subj_dir)
    rig = make_dome(args.lights, args.cameras, args.image_size)
    basis = cached_default_basis()
    fits = []
    for seed in (0, 1):
        cap_dir = work / f"capture{seed}"
        if not (cap_dir / "rig.json").is_file():
            virtual_capture(subject, rig, cap_dir, sites=sensor_sites(subject), seed=seed + (args.subject == "head"),
                            half=True)
        cap = read_capture(cap_dir)
        hold = holdout_split(cap.rig)
        train = subset_capture(cap, cameras=hold.train_cameras, lights=hold.train_lights)
        t = time.perf_counter()
        opts = FitOptions(size=args.size, n_nmf=4, seed=0, nmf_ks=())
        if args.model != "paper":
            opts = replace(opts, subsurface=args.model, weighting="angular", surface_fresnel=False)
        fits.append(fit_capture(train, basis, opts, progress=False))
        print(f"fit of capture {seed}: {time.perf_counter() - t:.0f} s", flush=True)
    a, b = fits
    good = a.good & b.good
    tx = a.texels[good]
    size = args.size

    print(f"\n| map | fit (noise seed 0) | fit (seed 1) | ground truth | imager noise | truth + noise |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name, fa, fb, gt in (("albedo Rd", a.model.albedo, b.model.albedo, subject.albedo),
                             ("coefficient maps (sum)", a.model.coeffs.sum(axis=2), b.model.coeffs.sum(axis=2),
                              subject.coeffs.sum(axis=2))):
        fa, fb = np.asarray(fa, np.float64), np.asarray(fb, np.float64)
        d = (fa - fb) / np.sqrt(2.0)
        rms_fit = np.sqrt(np.mean(fa[tx[:, 0], tx[:, 1]] ** 2))
        rms_d = np.sqrt(np.mean(d[tx[:, 0], tx[:, 1]] ** 2))
        noise = map_quilting(d, tx, size) * rms_d / rms_fit  # neighbour differences of the noise / RMS of the fit
        qa, qb, qt = map_quilting(fa, tx, size), map_quilting(fb, tx, size), map_quilting(gt, tx, size)
        print(f"| {name} | {100 * qa:.2f} % | {100 * qb:.2f} % | {100 * qt:.2f} % | {100 * noise:.2f} % | "
              f"{100 * (qt + noise):.2f} % |")

    skin = np.zeros((size, size), bool)
    skin[tx[:, 0], tx[:, 1]] = True
    ratio = np.log(np.maximum(np.asarray(a.model.albedo, np.float64)[..., 1], 1e-6)
                   / np.maximum(np.asarray(subject.albedo, np.float64)[..., 1], 1e-6))
    n_cam = np.zeros((size, size))
    n_cam[a.texels[:, 0], a.texels[:, 1]] = a.n_cameras
    rows = []
    for dl, s, c in ((np.diff(ratio, axis=1), skin[:, 1:] & skin[:, :-1], n_cam[:, 1:] != n_cam[:, :-1]),
                     (np.diff(ratio, axis=0), skin[1:] & skin[:-1], n_cam[1:] != n_cam[:-1])):
        rows.append((np.abs(dl[s & c]), np.abs(dl[s & ~c])))
    across = np.concatenate([r[0] for r in rows])
    within = np.concatenate([r[1] for r in rows])
    print(f"\nmean |d log(fit / truth)| (green) between neighbours seen by different numbers of cameras: "
          f"{across.mean():.4f} ({across.size} pairs); by the same number: {within.mean():.4f} ({within.size} pairs)")


if __name__ == "__main__":
    main()
