"""Benchmark: the demo's population section (``PopulationDemo``) under its settings and others; prints a table.

Runs :func:`faceskin.experiments.demo_population.population_section` as
``make demo`` does, once per setting, each in a fresh process one after the
other: the wall and CPU seconds (all threads; wall seconds mean little on a
shared machine), the peak RSS, and what the section reports beside the
ground truth (Table 2's largest relative difference of a mean sigma_tr,
truth against fitted; the NMF level-off k; the leave-one-out accuracy), so
that a cheaper setting is seen to keep the figures.

Usage::

    python benchmarks/demo_population.py                         # PopulationDemo() as it is
    python benchmarks/demo_population.py --set subject_size=256 --set nmf_points=2000 --with-default
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _child(out: Path, settings: dict) -> dict:
    import resource
    from dataclasses import replace

    from faceskin.experiments.demo_population import PopulationDemo, population_section
    from faceskin.io.basis_cache import cached_default_basis

    cached_default_basis()
    cfg = replace(PopulationDemo(), **settings)
    t, c = time.perf_counter(), time.process_time()
    population_section(out, cfg, seed=0, progress=False)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    doc = json.loads((out / "analysis" / "analysis.json").read_text())
    t2 = doc.get("compare", {}).get("table2", {})
    diffs = [abs(d) for v in t2.values() for d in v.get("mean_rel_diff", []) if d is not None]
    curves = doc.get("brdf", {}).get("nmf_curves", {})
    cls = doc.get("albedo", {}).get("classification") or {}
    return {"setting": ", ".join(f"{k}={v}" for k, v in settings.items()) or "PopulationDemo()",
            "wall_s": wall, "cpu_s": cpu, "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6,
            "table2_max_rel_diff": max(diffs) if diffs else float("nan"),
            "level_off_k": {k: c["level_off_k"] for k, c in curves.items()},
            "accuracy": cls.get("accuracy")}


def _value(text: str):
    try:
        return int(text)
    except ValueError:
        return float(text) if text.replace(".", "", 1).isdigit() else text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a PopulationDemo field to change (repeatable)")
    ap.add_argument("--with-default", action="store_true", help="also run PopulationDemo() as it is, first")
    ap.add_argument("--child", nargs=2, metavar=("OUT", "JSON"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        print(json.dumps(_child(Path(args.child[0]), json.loads(args.child[1]))))
        return
    settings = dict(s.split("=", 1) for s in args.set)
    runs = ([{}] if args.with_default or not settings else []) + ([{k: _value(v) for k, v in settings.items()}]
                                                                   if settings else [])
    rows = []
    for s in runs:
        with tempfile.TemporaryDirectory() as tmp:
            out = subprocess.run([sys.executable, __file__, "--child", tmp, json.dumps(s)], check=True,
                                 capture_output=True, text=True, env=os.environ).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    print(f"{'setting':44s} {'wall s':>8s} {'CPU s':>8s} {'peak GB':>8s} {'Table 2 max':>12s}  level-off k, accuracy")
    for r in rows:
        print(f"{r['setting']:44s} {r['wall_s']:8.1f} {r['cpu_s']:8.1f} {r['peak_rss_gb']:8.2f} "
              f"{100 * r['table2_max_rel_diff']:11.2f}%  {r['level_off_k']}, {r['accuracy']}")


if __name__ == "__main__":
    main()
