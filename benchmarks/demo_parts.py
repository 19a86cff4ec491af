"""The demo's slow parts one at a time (issue 11's throughput rule for ``make demo``); prints a table.

``make demo`` itself needs ~13 GB and ~10 minutes of a 2-core machine; these
parts are what its stage times are made of, each timed alone:

* ``capture``: the demo's dome capture (``DemoConfig``'s ICT subject at 256^2 maps, 16 cameras x
  ``--lights`` at 256^2, half-float EXR, contact sensor), after a warm-up capture that compiles the kernels;
  the capture is written under ``--out`` (``capture-<label>``), so that two codes' captures can be compared
  with ``--compare DIR_A DIR_B`` (bit-identical images, largest difference);
* ``supersampling``: noise-free radiance of the population's dome (8 cameras x 4 lights at 128^2 of a
  256^2 subject) and of the demo's picture render at ``--render-size`` (the texture path on an irradiance
  grid twice as fine, spp 4, adaptive 16), each with ``irradiance_supersampling=2`` and ``None`` (the
  footprint rule, :meth:`faceskin.render.renderer.Renderer.supersampling`): the factor the rule picks, the
  relative RMSE between the two on lit pixels, and the CPU seconds of each (all threads; wall seconds mean
  little on a shared machine);
* ``population``: :func:`faceskin.experiments.demo_population.population_section` with the demo's
  ``PopulationDemo()`` (``--quick``: ``PopulationDemo.quick()``), timed by sub-step (the build of both
  databases, the analyses, the report, Figure 19).

With ``--baseline SRC`` a part runs first with the faceskin package under ``SRC`` (another commit's
``src/``, e.g. a ``git worktree``), then with this one, one after the other in the same run.

Usage::

    git worktree add /tmp/base 9d4d3e2       # the code before the demo's speed-up
    python benchmarks/demo_parts.py capture --lights 20 --out /tmp/parts --baseline /tmp/base/src
    python benchmarks/demo_parts.py --compare /tmp/parts/capture-baseline /tmp/parts/capture-current
    python benchmarks/demo_parts.py supersampling --render-size 512
    python benchmarks/demo_parts.py population --baseline /tmp/base/src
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


def _demo_subject(size: int = 256):
    from faceskin.experiments.demo import DemoConfig
    from faceskin.io.basis_cache import cached_default_basis
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    cfg = DemoConfig()
    return make_subject(Traits(age=31, gender="male", skin_type="caucasian", condition="normal"), seed=cfg.seed,
                        size=size, basis=cached_default_basis(), shape=cfg.shape, resolution_mm=cfg.face_resolution_mm,
                        subsurface=cfg.world, surface=cfg.world_surface)


def part_capture(out: Path, label: str, n_lights: int) -> dict:
    from faceskin.rig.dome import make_dome
    from faceskin.synth.dome import virtual_capture
    from faceskin.synth.subject import sensor_sites

    subject = _demo_subject()
    with tempfile.TemporaryDirectory() as tmp:  # compile the kernels
        virtual_capture(subject, make_dome(1, 2, 64), Path(tmp) / "warm", seed=0, half=True, progress=False)
    t0, c0 = time.perf_counter(), time.process_time()
    virtual_capture(subject, make_dome(n_lights, 16, 256), out / f"capture-{label}", sites=sensor_sites(subject),
                    seed=0, half=True, progress=False)
    sec, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"part": f"capture 16 x {n_lights} at 256^2", "seconds": round(sec, 1), "CPU seconds": round(cpu, 1),
            "extrapolated to 150 lights": round(sec * 150 / n_lights, 1)}


def compare(a: Path, b: Path) -> dict:
    import numpy as np

    from faceskin.io.capture_bundle import read_capture

    ca, cb = read_capture(a), read_capture(b)
    same, largest = 0, 0.0
    for key, img in ca.images.items():
        x, y = np.asarray(img, np.float64), np.asarray(cb.images[key], np.float64)
        same += int(np.array_equal(x, y))
        largest = max(largest, float(np.abs(x - y).max()))
    return {"images": len(ca.images), "bit-identical": same, "largest difference": largest}


def _rel_rmse(a, b) -> float:
    import numpy as np

    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    lit = (b > 1e-3 * b.max()).all(axis=-1)
    return float(np.sqrt(((a - b)[lit] ** 2).sum() / (b[lit] ** 2).sum()))


def part_supersampling(render_size: int) -> list[dict]:
    from faceskin.experiments.demo import _render_options
    from faceskin.render.cameras import default_camera, light_from_text
    from faceskin.render.renderer import Renderer, RenderOptions
    from dataclasses import replace

    from faceskin.rig.dome import make_dome

    subject = _demo_subject()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:  # compile the kernels
        from faceskin.synth.dome import virtual_capture
        virtual_capture(subject, make_dome(1, 2, 64), Path(tmp) / "warm", seed=0, half=True, progress=False)
    rig = make_dome(4, 8, 128)  # the population's dome, 4 of its 40 lights
    images, secs, picked = {}, {}, {}
    for f in (2, None):
        opts = RenderOptions(subsurface="texture", interpolation="trilinear", spp=1, irradiance_supersampling=f)
        t0 = time.process_time()
        ren = Renderer(subject, opts)
        views = [ren.view(c) for c in rig.cameras]
        images[f] = [img for light in rig.lights for img in ren.shade_radiance(views, [light])]
        secs[f], picked[f] = time.process_time() - t0, ren.irradiance_points()["supersampling"]
    import numpy as np

    rows.append({"part": "dome 8 x 4 at 128^2, subject 256^2", "rule picks": picked[None],
                 "rel RMSE vs 2x2": _rel_rmse(np.stack(images[None]), np.stack(images[2])),
                 "CPU s 2x2": round(secs[2], 1), "CPU s rule": round(secs[None], 1)})
    cam, key = default_camera(subject, render_size), light_from_text("250,200,650")
    base = _render_options(subject, render_size)
    out = {}
    for f in (2, None):
        t0 = time.process_time()
        ren = Renderer(subject, replace(base, irradiance_supersampling=f))
        out[f] = ren.render(cam, [key]).radiance
        secs[f], picked[f] = time.process_time() - t0, ren.irradiance_points()["supersampling"]
    rows.append({"part": f"render {render_size}^2 (irradiance {base.irradiance_size}^2, spp 4 + 16)",
                 "rule picks": picked[None], "rel RMSE vs 2x2": _rel_rmse(out[None], out[2]),
                 "CPU s 2x2": round(secs[2], 1), "CPU s rule": round(secs[None], 1)})
    return rows


def part_population(quick: bool = False) -> dict:
    from faceskin.experiments import demo_population as dp

    times: dict = {}

    def timed(name, fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                times[name] = times.get(name, 0.0) + time.perf_counter() - t0
        return wrapper

    for name in ("build_faces", "analyze_database", "write_analysis", "edit_progression_figure"):
        setattr(dp, name, timed(name, getattr(dp, name)))
    with tempfile.TemporaryDirectory() as tmp:
        t0, c0 = time.perf_counter(), time.process_time()
        cfg = dp.PopulationDemo.quick() if quick else dp.PopulationDemo()
        dp.population_section(Path(tmp), cfg, seed=0, progress=False)
        total, cpu = time.perf_counter() - t0, time.process_time() - c0
    row = {"part": f"population_section(PopulationDemo{'.quick' if quick else ''}())", "seconds": round(total, 1), "CPU seconds": round(cpu, 1)}
    row.update({k: round(v, 1) for k, v in times.items()})
    return row


def _run(args, src: str | None, label: str):
    """One part, in a subprocess with ``src`` first on the path (None: this checkout's)."""
    env = dict(os.environ)
    here = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = os.pathsep.join([src or here, env.get("PYTHONPATH", "")])
    cmd = [sys.executable, __file__, args.part, "--child", label, "--lights", str(args.lights),
           "--render-size", str(args.render_size), "--out", str(args.out)] + (["--quick"] if args.quick else [])
    res = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if res.returncode:
        sys.exit(res.stderr)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("part", nargs="?", choices=("capture", "supersampling", "population"))
    ap.add_argument("--lights", type=int, default=20)
    ap.add_argument("--render-size", type=int, default=512)
    ap.add_argument("--out", type=Path, default=Path(tempfile.gettempdir()) / "demo_parts")
    ap.add_argument("--baseline", help="src/ of another faceskin to time first")
    ap.add_argument("--compare", nargs=2, type=Path, metavar=("A", "B"))
    ap.add_argument("--quick", action="store_true", help="population: PopulationDemo.quick() (3 small faces)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.compare:
        print(json.dumps(compare(*args.compare)))
        return
    if args.child:
        fn = {"capture": lambda: part_capture(args.out, args.child, args.lights),
              "supersampling": lambda: part_supersampling(args.render_size),
              "population": lambda: part_population(args.quick)}
        print(json.dumps(fn[args.part]()))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for src, label in ([(args.baseline, "baseline")] if args.baseline else []) + [(None, "current")]:
        got = _run(args, src, label)
        for r in got if isinstance(got, list) else [got]:
            rows.append({"code": label, **r})
    keys = list(dict.fromkeys(k for r in rows for k in r))
    print("| " + " | ".join(keys) + " |")
    print("|" + " --- |" * len(keys))
    for r in rows:
        print("| " + " | ".join(f"{r[k]:.3g}" if isinstance(r.get(k), float) and k.startswith("rel") else
                                str(r.get(k, "")) for k in keys) + " |")


if __name__ == "__main__":
    main()
