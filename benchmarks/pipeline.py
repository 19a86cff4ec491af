"""Benchmark: the whole fit, and the default commands end to end (time and peak memory).

Three parts:

(a) ``--demo``: the demo's capture (16 cameras x 150 lights at 256^2, the
    synthetic subject of ``faceskin demo``; made first in ``--work`` if it is
    not there) fitted as the demo fits it (10 lights and one camera held out,
    Figure 7's k = 1, 2, 4, 24 and the NMF curve), once in the paper's order
    (``FitOptions.full_basis="sample"``, the default: the 59-BRDF basis on the
    5,000-point NMF sample, the k NMF BRDFs everywhere) and once with the
    full basis on every lumitexel (``"everywhere"``, the fit before the paper's
    order was the default), in the same run: wall time, peak RSS of each, the
    stage times and the recovery table of both side by side.
(b) ``--cli``: ``faceskin synth subject``, ``faceskin capture`` and
    ``faceskin fit`` as a new user runs them (their defaults unless
    ``--image-size`` / ``--size`` say otherwise), each under
    ``/usr/bin/time -v``: elapsed time and maximum resident set size.
(c) ``--options``: the demo capture fitted with the paper's model and with
    faceskin's options (surface term ``fs``, the angular weighting and photon
    beam diffusion: the angular diffuse term inside the fit), k = 4 without
    Figure 7's bases or the curve, in the same run: wall time, peak RSS and
    held-out relighting of each.

Usage::

    python benchmarks/pipeline.py --demo                       # (a)
    python benchmarks/pipeline.py --options                    # (c)
    python benchmarks/pipeline.py --cli                        # (b) at the CLI defaults (512^2 capture, 1024^2 maps)
    python benchmarks/pipeline.py --cli --image-size 1024 --size 2048   # (b) at the paper's scale
"""

from __future__ import annotations

import argparse
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def _peak_gib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2 ** 20


def _demo_capture(work: Path) -> Path:
    from faceskin.experiments.demo import DemoConfig
    from faceskin.io.model_bundle import write_model
    from faceskin.io.basis_cache import cached_default_basis
    from faceskin.rig.dome import make_dome
    from faceskin.synth.dome import virtual_capture
    from faceskin.synth.subject import make_subject, sensor_sites
    from faceskin.synth.traits import Traits

    cap = work / "capture"
    if (cap / "rig.json").is_file():
        return cap
    cfg = DemoConfig()
    t0 = time.perf_counter()
    subject = make_subject(Traits(age=31, gender="male", skin_type="caucasian", condition="normal"), seed=cfg.seed,
                           size=cfg.map_size, basis=cached_default_basis(), shape=cfg.shape, resolution_mm=cfg.face_resolution_mm,
                           subsurface=cfg.world, surface=cfg.world_surface)
    write_model(work / "subject", subject)
    virtual_capture(subject, make_dome(cfg.n_lights, cfg.n_cameras, cfg.image_size), cap,
                    sites=sensor_sites(subject), seed=cfg.seed, half=True)
    print(f"    made the demo capture in {time.perf_counter() - t0:.0f} s")
    return cap


def _demo_fit_inputs(work: Path):
    """``(capture, ground truth, held-out split, training capture, default basis)`` of the demo's capture."""
    from faceskin.experiments.recovery import holdout_split
    from faceskin.fit.pipeline import subset_capture
    from faceskin.io.basis_cache import cached_default_basis
    from faceskin.io.capture_bundle import read_capture
    from faceskin.io.model_bundle import read_model

    cap = read_capture(_demo_capture(work))
    truth = read_model(cap.ground_truth_path)
    hold = holdout_split(cap.rig)
    train = subset_capture(cap, cameras=hold.train_cameras, lights=hold.train_lights)
    return cap, truth, hold, train, cached_default_basis()


def part_a(work: Path, modes) -> None:
    """The demo capture's fit in each mode, one after the other in this process."""
    from faceskin.experiments.demo import DemoConfig
    from faceskin.experiments.recovery import recovery, recovery_rows
    from faceskin.fit.pipeline import FitOptions, fit_capture

    cfg = DemoConfig()
    cap, truth, hold, train, basis = _demo_fit_inputs(work)
    rows, times = {}, {}
    for mode in modes:
        opts = FitOptions(size=truth.albedo.shape[0], n_nmf=cfg.n_nmf, extra_ks=cfg.figure7_ks, seed=cfg.seed,
                          nmf_ks=cfg.nmf_ks, full_basis=mode, extra_data_iters=cfg.figure7_data_iters)
        print(f"(a) fit of the demo capture, full_basis={mode!r}", flush=True)
        t0 = time.perf_counter()
        res = fit_capture(train, basis, opts, progress=True)
        times[mode] = (time.perf_counter() - t0, _peak_gib(), res.timings)
        rec = recovery(res, cap, truth, hold)
        rows[mode] = {r[0]: r[1] for r in recovery_rows(rec)}
        rows[mode]["_rec"] = rec
    print()
    print("| fit of the demo capture (16 x 150 at 256^2, k = 4, Figure 7's ks) | " +
          " | ".join(f"full_basis={m!r}" for m in modes) + " |")
    print("|---|" + "---:|" * len(modes))
    print("| wall time | " + " | ".join(f"{times[m][0]:.1f} s" for m in modes) + " |")
    print("| peak RSS of the process so far | " + " | ".join(f"{times[m][1]:.2f} GiB" for m in modes) + " |")
    if len(modes) == 2:
        print(f"| ratio | | {times[modes[1]][0] / times[modes[0]][0]:.2f}x slower |")
    keys = [k for k in rows[modes[0]] if not k.startswith("_")]
    for m in modes[1:]:
        keys += [k for k in rows[m] if k not in keys and not k.startswith("_")]
    for k in keys:
        print(f"| {k} | " + " | ".join(rows[m].get(k, "") for m in modes) + " |")
    print()
    for m in modes:
        print(f"    stages, {m}: " + ", ".join(f"{k} {v:.1f} s" for k, v in times[m][2].items()))
    if len(modes) == 2:
        a, b = rows[modes[0]]["_rec"], rows[modes[1]]["_rec"]
        d = [100 * (a[f"relight_{w}"] - b[f"relight_{w}"]) for w in ("lights", "camera")]
        print(f"    held-out relighting, {modes[0]} minus {modes[1]}: lights {d[0]:+.2f} pp, camera {d[1]:+.2f} pp")
    print()


def part_c(work: Path) -> None:
    """The paper's model and faceskin's options fitted to the demo capture, one after the other."""
    from dataclasses import replace

    from faceskin.experiments.demo import DemoConfig
    from faceskin.experiments.recovery import recovery
    from faceskin.fit.pipeline import FitOptions, fit_capture

    cfg = DemoConfig()
    cap, truth, hold, train, basis = _demo_fit_inputs(work)
    base = FitOptions(size=truth.albedo.shape[0], n_nmf=cfg.n_nmf, seed=cfg.seed, nmf_ks=())
    runs = {"the paper's model (dipole, paper, Fr fs)": base,
            "faceskin's options (pbd, angular, fs)": replace(base, subsurface="pbd", weighting="angular",
                                                              surface_fresnel=False)}
    out = {}
    for label, opts in runs.items():
        print(f"(c) fit of the demo capture: {label}", flush=True)
        t0 = time.perf_counter()
        res = fit_capture(train, basis, opts, progress=True)
        wall = time.perf_counter() - t0
        rec = recovery(res, cap, truth, hold)
        out[label] = (wall, _peak_gib(), rec)
    labels = list(out)
    print()
    print("| fit of the demo capture (16 x 150 at 256^2, k = 4) | " + " | ".join(labels) + " |")
    print("|---|" + "---:|" * len(labels))
    print("| wall time | " + " | ".join(f"{out[k][0]:.1f} s" for k in labels) + " |")
    print(f"| ratio | 1.00 | {out[labels[1]][0] / out[labels[0]][0]:.2f} |")
    print("| peak RSS of the process so far | " + " | ".join(f"{out[k][1]:.2f} GiB" for k in labels) + " |")
    for w in ("lights", "camera"):
        print(f"| held-out relighting, {w} | " + " | ".join(f"{100 * out[k][2][f'relight_{w}']:.2f} %"
                                                         for k in labels) + " |")
    print("| albedo median (R / G / B) | " + " | ".join(
        " / ".join(f"{100 * x:.2f} %" for x in out[k][2]["albedo_median_rel"]) for k in labels) + " |")
    print()


_TIME_FIELDS = {"Elapsed (wall clock) time": "wall", "Maximum resident set size": "rss_kb"}


def _timed(cmd: list[str], log: Path) -> dict:
    """Run ``cmd`` under /usr/bin/time -v; its elapsed seconds, peak RSS (GiB) and exit status."""
    with open(log, "w") as f:
        proc = subprocess.run(["/usr/bin/time", "-v", *cmd], stdout=f, stderr=subprocess.STDOUT)
    text = log.read_text(errors="replace")
    out = {"rc": proc.returncode}
    for line in text.splitlines():
        line = line.strip()
        if line.startswith("Elapsed (wall clock) time"):
            parts = [float(x) for x in re.split(r"[:]", line.rsplit(" ", 1)[1])]
            out["wall"] = sum(v * 60 ** i for i, v in enumerate(reversed(parts)))
        elif line.startswith("Maximum resident set size"):
            out["rss_gib"] = int(line.rsplit(" ", 1)[1]) / 2 ** 20
    return out


def part_b(work: Path, image_size: int | None, size: int | None, seed: int) -> None:
    exe = str(Path(sys.executable).with_name("faceskin"))
    subj, cap, fit = work / "cli_subject", work / "cli_capture", work / "cli_fit"
    # --overwrite: the working folder is kept, and a second run replaces this script's own bundles
    steps = [("synth subject", [exe, "synth", "subject", str(subj), "--seed", str(seed), "--overwrite"]),
             ("capture", [exe, "capture", str(subj), str(cap), "--overwrite"] +
              ([] if image_size is None else ["--image-size", str(image_size)])),
             ("fit", [exe, "fit", str(cap), str(fit), "--overwrite"] + ([] if size is None else ["--size", str(size)]))]
    print(f"(b) the default commands, each under /usr/bin/time -v (logs in {work})")
    print()
    print("| command | wall | peak RSS | exit |")
    print("|---|---:|---:|---:|")
    for name, cmd in steps:
        r = _timed(cmd, work / f"{name.replace(' ', '_')}.log")
        shown = " ".join(Path(c).name if i == 0 else c for i, c in enumerate(cmd))
        print(f"| `{shown}` | {r.get('wall', float('nan')):.0f} s | {r.get('rss_gib', float('nan')):.2f} GiB | "
              f"{r['rc']} |", flush=True)
        if r["rc"] != 0:
            print(f"    {name} failed: see {work}/{name.replace(' ', '_')}.log")
            break
    print()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--demo", action="store_true", help="part (a): the demo capture's fit, both modes")
    ap.add_argument("--modes", default="sample,everywhere", help="part (a): FitOptions.full_basis values")
    ap.add_argument("--cli", action="store_true", help="part (b): synth, capture, fit through the CLI")
    ap.add_argument("--options", action="store_true", help="part (c): the paper's model vs faceskin's options")
    ap.add_argument("--image-size", type=int, default=None, help="part (b): capture image size (CLI default 512)")
    ap.add_argument("--size", type=int, default=None, help="part (b): fit map size (CLI default 1024)")
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--work", type=Path, default=Path("bench-pipeline"), help="working folder (kept)")
    args = ap.parse_args(argv)
    if not (args.demo or args.cli or args.options):
        ap.error("say --demo, --cli and/or --options")
    args.work.mkdir(parents=True, exist_ok=True)
    if args.demo:
        part_a(args.work, [m.strip() for m in args.modes.split(",") if m.strip()])
    if args.cli:
        part_b(args.work, args.image_size, args.size, args.seed)
    if args.options:
        part_c(args.work)
    np.seterr(all="ignore")


if __name__ == "__main__":
    main()
