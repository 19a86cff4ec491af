"""Renderer and virtual-dome benchmarks; prints a table (times and peak RSS of each stage).

Stages, each in its own process so that peak memory is its own:

* ``render1024``: one 1024^2 face render with hierarchical subsurface (spp 1), after a warm-up
  render that compiles the numba kernels;
* ``direct``: the same camera and light, direct lighting only (Lambertian BRDF approximation
  with shadows, spp 4), in faceskin and in Mitsuba 3 (``llvm_ad_rgb`` with a ``diffuse`` BSDF,
  ``direct`` integrator, 4 spp; falls back to ``scalar_rgb``), as a ratio. Both are warmed up
  (kernels compiled / JIT cache filled), both timed from scene set-up (``Renderer(...)`` /
  ``load_dict``) to the image, alternately ``--repeat`` times; the best of each is reported;
* ``capture``: the full demo-scale capture, 16 cameras x 150 lights at 512^2 (``--lights`` to
  scale down; the time is then also extrapolated to 150 lights). With ``--baseline SRC`` the same
  capture is also made by the faceskin package under ``SRC`` (an older commit's ``src/``), first, in
  the same run, and the two captures' images are compared: bit-identical count, largest difference,
  relative RMSE on lit pixels beside the imager's own noise there (``compare_captures``).

Usage::

    python benchmarks/render.py                 # everything (the capture takes minutes)
    python benchmarks/render.py --lights 20     # a shorter capture, extrapolated
    python benchmarks/render.py --stage direct  # one stage
    python benchmarks/render.py --stage direct --repeat 5
    git worktree add /tmp/base 3eccbdc   # the code before the capture speed-up
    python benchmarks/render.py --stage capture --lights 20 --baseline /tmp/base/src
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SUBJECT_SIZE = 512


def _subject(tmp: Path):
    from faceskin.io.model_bundle import read_model, write_model
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    path = tmp / "subject"
    if not (path / "model.json").is_file():
        write_model(path, make_subject(Traits(), seed=0, size=SUBJECT_SIZE))
    return read_model(path)


def stage_render1024(tmp: Path) -> dict:
    from faceskin.render.cameras import default_camera
    from faceskin.render.cameras import light_from_text as parse_light
    from faceskin.render.renderer import Renderer, RenderOptions

    model = _subject(tmp)
    light = parse_light("250,200,650")
    Renderer(model, RenderOptions(subsurface="hierarchical")).render(default_camera(model, 64), [light])  # compile
    t0 = time.perf_counter()
    ren = Renderer(model, RenderOptions(subsurface="hierarchical"))
    res = ren.render(default_camera(model, 1024), [light])
    return {"seconds": time.perf_counter() - t0, "face_pixels": int((res.coverage > 0).sum())}


def stage_direct(tmp: Path, repeat: int = 3) -> dict:
    import os

    import numpy as np

    from faceskin.render.cameras import default_camera
    from faceskin.render.cameras import light_from_text as parse_light
    from faceskin.render import mitsuba as fm
    from faceskin.io.mesh import write_scene_ply
    from faceskin.render.renderer import Renderer, RenderOptions

    model = _subject(tmp)
    cam = default_camera(model, 1024)
    light = parse_light("250,200,650")
    opts = RenderOptions(subsurface="brdf", surface=False, spp=4)
    Renderer(model, opts).render(default_camera(model, 64), [light])  # compile / load the kernels
    variant = "llvm_ad_rgb"
    try:
        mi = fm.load_mitsuba(variant)
    except fm.MitsubaUnavailable:
        variant = "scalar_rgb"
        mi = fm.load_mitsuba(variant)
    ply = write_scene_ply(tmp / "face.ply", model.mesh, Renderer(model, opts).caster.vertex_normals)
    rd = model.albedo.reshape(-1, 3).mean(axis=0).tolist()
    scene = fm.scene_dict(ply, cam, [light], {"type": "diffuse", "reflectance": {"type": "rgb", "value": rd}}, spp=4)
    warm = fm.scene_dict(ply, default_camera(model, 64), [light], scene["face"]["bsdf"], spp=4)
    fm.render_mitsuba(warm)  # JIT warm-up
    # alternate the two renderers (both warm, both timed from scene set-up: Renderer() / load_dict) so that
    # load from other jobs hits both alike; report the best of `repeat` runs of each
    # Mitsuba's Embree traversal is not watertight by default; faceskin's is (RTC_SCENE_FLAG_ROBUST): time
    # Mitsuba both ways
    robust = {**scene, "embree_use_robust_intersections": True}
    fm.render_mitsuba(robust)
    t_ours, t_mi, t_rob = [], [], []
    for _ in range(repeat):
        t0 = time.perf_counter()
        ours = Renderer(model, opts).render(cam, [light])
        t_ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        ref = fm.render_mitsuba(scene)
        t_mi.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fm.render_mitsuba(robust)
        t_rob.append(time.perf_counter() - t0)
    del mi
    best, best_mi = min(t_ours), min(t_mi)
    return {"seconds": best, "mitsuba_seconds": best_mi, "mitsuba_variant": variant,
            "ratio_mitsuba_over_faceskin": best_mi / best,
            "median_ratio": float(np.median(np.array(t_mi) / np.array(t_ours))),
            "mitsuba_robust_seconds": min(t_rob), "ratio_mitsuba_robust_over_faceskin": min(t_rob) / best,
            "runs_mitsuba_robust": [round(t, 3) for t in t_rob],
            "runs_ours": [round(t, 3) for t in t_ours], "runs_mitsuba": [round(t, 3) for t in t_mi],
            "load_avg": [round(x, 2) for x in os.getloadavg()],
            "mean_ours": float(np.mean(ours.radiance)), "mean_mitsuba": float(np.mean(ref))}


def stage_capture(tmp: Path, n_lights: int, out_name: str = "capture") -> dict:
    from faceskin.rig.dome import make_dome
    from faceskin.synth.dome import virtual_capture
    from faceskin.synth.subject import sensor_sites

    model = _subject(tmp)
    rig = make_dome(150, 16, 512)
    rig.lights = rig.lights[:n_lights]
    t0 = time.perf_counter()
    rep = virtual_capture(model, rig, tmp / out_name, sites=sensor_sites(model), progress=False, half=True)
    secs = time.perf_counter() - t0
    return {"seconds": secs, "images": rep.n_images, "lights": n_lights,
            "extrapolated_150_lights_s": secs * 150 / n_lights}


def compare_captures(tmp: Path, new: str, old: str, n_lights: int, n_noise: int = 6) -> dict:
    """Image difference of two captures (same rig, subject, seed) against the imager's own noise.

    Over every image: bit-identical or not, the largest absolute difference.
    Over the images of ``n_noise // 2`` lights (all cameras): the relative
    RMSE ``||new - old|| / ||old||`` on lit pixels (noise-free radiance above
    1e-3 of the image's largest, every channel) and the imager's own noise
    there, ``||old - clean|| / ||clean||`` with the noise-free radiance
    rendered again by the current code.
    """
    import numpy as np

    from faceskin.io.capture_bundle import image_relpath
    from faceskin.io.exr import read_rgb
    from faceskin.render.renderer import Renderer, RenderOptions
    from faceskin.rig.dome import make_dome

    model = _subject(tmp)
    rig = make_dome(150, 16, 512)
    ren = Renderer(model, RenderOptions(subsurface="texture", interpolation="trilinear", spp=1))
    views = [ren.view(c) for c in rig.cameras]
    diff2 = ref2 = noise2 = clean2 = 0.0
    max_abs, n_equal, n_img = 0.0, 0, 0
    noise_lights = set(np.linspace(0, n_lights - 1, max(1, n_noise // 2)).round().astype(int).tolist())
    for li in range(n_lights):
        clean = ren.shade_radiance(views, [rig.lights[li]]) if li in noise_lights else None
        for ci in range(len(rig.cameras)):
            a = read_rgb(tmp / new / image_relpath(ci, li)).astype(np.float64)
            b = read_rgb(tmp / old / image_relpath(ci, li)).astype(np.float64)
            n_img += 1
            n_equal += int(np.array_equal(a, b))
            max_abs = max(max_abs, float(np.abs(a - b).max()))
            if clean is None:
                continue
            r = clean[ci].astype(np.float64)
            lit = (r > 1e-3 * r.max()).all(axis=-1)
            diff2 += float(((a - b)[lit] ** 2).sum())
            ref2 += float((b[lit] ** 2).sum())
            noise2 += float(((b - r)[lit] ** 2).sum())
            clean2 += float((r[lit] ** 2).sum())
    return {"images_compared": n_img, "bit_identical_images": n_equal, "max_abs_diff": max_abs,
            "rel_rmse_new_vs_old_lit": (diff2 / ref2) ** 0.5 if ref2 else 0.0,
            "rel_rmse_imager_noise_lit": (noise2 / clean2) ** 0.5 if clean2 else float("nan")}


def _child(stage: str, tmp: str, lights: int, repeat: int) -> None:
    tmp_p = Path(tmp)
    out = {"render1024": lambda: stage_render1024(tmp_p), "direct": lambda: stage_direct(tmp_p, repeat),
           "capture": lambda: stage_capture(tmp_p, lights, "capture"),
           "capture_base": lambda: stage_capture(tmp_p, lights, "capture_base"),
           "compare": lambda: compare_captures(tmp_p, "capture", "capture_base", lights)}[stage]()
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print("RESULT " + json.dumps(out))


def _run_child(st: str, tmp: str, args, pythonpath: str | None = None):
    import os

    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, __file__, "--child", st, tmp, str(args.lights), str(args.repeat)],
                          capture_output=True, text=True, env=env)
    line = [l for l in proc.stdout.splitlines() if l.startswith("RESULT ")]
    if proc.returncode != 0 or not line:
        print(f"{st}: failed\n{proc.stderr[-2000:]}")
        return None
    return json.loads(line[-1][7:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stage", choices=["render1024", "direct", "capture", "all"], default="all")
    ap.add_argument("--lights", type=int, default=150)
    ap.add_argument("--repeat", type=int, default=3, help="direct stage: timed runs of each renderer")
    ap.add_argument("--baseline", metavar="SRC", help="capture stage: also run the capture with the faceskin "
                    "package under SRC (e.g. a `git worktree` of an older commit's src/), in the same run, and "
                    "compare the images")
    ap.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args.child[0], args.child[1], int(args.child[2]), int(args.child[3]))
        return
    stages = ["render1024", "direct", "capture"] if args.stage == "all" else [args.stage]
    with tempfile.TemporaryDirectory() as tmp:
        _subject(Path(tmp))  # made once, outside the timings
        rows = []
        for st in stages:
            if st == "capture" and args.baseline:  # baseline first, then the current code, one after the other
                base = _run_child("capture_base", tmp, args, pythonpath=args.baseline)
                cur = _run_child("capture", tmp, args)
                if base is not None:
                    rows.append(("capture (baseline)", base))
                if cur is not None:
                    rows.append(("capture", cur))
                if base is not None and cur is not None:
                    cmp = _run_child("compare", tmp, args)
                    ratio = base["seconds"] / cur["seconds"]
                    print(f"\ncapture 16 cameras x {args.lights} lights at 512^2: baseline {base['seconds']:.1f} s, "
                          f"current {cur['seconds']:.1f} s, speed-up {ratio:.2f}x")
                    if cmp is not None:
                        print(f"images: {cmp['bit_identical_images']} of {cmp['images_compared']} bit-identical, "
                              f"max |new - old| {cmp['max_abs_diff']:.3g}, relative RMSE on lit pixels "
                              f"{cmp['rel_rmse_new_vs_old_lit']:.3g} (imager noise there: "
                              f"{cmp['rel_rmse_imager_noise_lit']:.3g})\n")
                continue
            r = _run_child(st, tmp, args)
            if r is not None:
                rows.append((st, r))
    print(f"{'stage':<20} {'seconds':>9} {'peak RSS MB':>12}  notes")
    for st, r in rows:
        notes = {k: (round(v, 3) if isinstance(v, float) else v) for k, v in r.items()
                 if k not in ("seconds", "peak_rss_mb")}
        print(f"{st:<20} {r['seconds']:>9.2f} {r['peak_rss_mb']:>12.0f}  {notes}")


if __name__ == "__main__":
    main()
