"""Benchmark: ms per frame of the web viewer at 1280x720 in headless Chromium (software WebGL, SwiftShader).

Three timings in one page and one run (``viewer/src/bench.ts``), each the mean
over ``--frames`` frames after one warm-up frame, ``gl.readPixels`` of one
pixel closing each frame (so the GPU work is inside the time):

* ``faceskin (full)``: the faceskin material with the texture-space diffusion
  redone every frame (shadow maps, irradiance, the 10 Gaussians' separable
  blurs and accumulations) and the view pass (the basis BRDFs over the 4 point
  lights, shadowed) -- a frame where the lights or the translucency changed;
* ``faceskin (view only)``: the view pass alone -- a frame of the orbit camera
  (the diffusion is cached until the lights or the translucency change); the
  environment lights the subsurface term only (the page's default);
* ``faceskin (view only, + environment in the surface term)``: its 16
  directions also through the basis BRDFs (the page's "slow" checkbox);
* ``faceskin (view only, a trait's BRDF blend)`` with ``--db DB``: the view
  pass with the first trait's slider at 0.5 (the shader's ``edit_coefficients``:
  the change, the clamp and the energy projection over 25 angles per fragment);
* ``MeshPhysicalMaterial``: three.js's own physical material on the same mesh
  with the albedo map, the same 4 point lights and a hemisphere light.

The model: ``--model BUNDLE``, or a synthetic subject made here
(``make_subject(Traits(), seed=0, size=--size, shape="procedural",
resolution_mm=--resolution-mm)``).

Usage::

    python benchmarks/viewer_frame.py                       # 256^2 maps, 2 mm mesh
    python benchmarks/viewer_frame.py --model out/fit --frames 3
    python benchmarks/viewer_frame.py --model DB/faces/a-normal --db DB    # + the trait blend's row
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=None, help="a model bundle (default: a synthetic subject)")
    ap.add_argument("--size", type=int, default=256, help="map size of the synthetic subject")
    ap.add_argument("--resolution-mm", type=float, default=2.0, help="mesh resolution of the synthetic subject")
    ap.add_argument("--db", default=None, help="an analysed face database whose traits match --model (faceskin view --db)")
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--width", type=int, default=1280)
    ap.add_argument("--height", type=int, default=720)
    args = ap.parse_args()

    from playwright.sync_api import sync_playwright

    from faceskin.viewer.assets import build_assets
    from faceskin.viewer.server import ViewerServer

    if args.model:
        from faceskin.io.model_bundle import read_model

        model = read_model(args.model)
        what = args.model
    else:
        from faceskin.synth.subject import make_subject
        from faceskin.synth.traits import Traits

        model = make_subject(Traits(), seed=0, size=args.size, shape="procedural", resolution_mm=args.resolution_mm)
        what = f"synthetic subject, {args.size}^2 maps, {args.resolution_mm} mm mesh"
    traits = None
    if args.db:
        from faceskin.viewer.traits import open_traits

        traits = open_traits(args.db, model)
    assets = build_assets(model, traits=traits)
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    with ViewerServer(assets, port=0, traits=traits) as srv, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium,
                                    args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
        page = browser.new_page(viewport={"width": args.width, "height": args.height})
        errors = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.goto(f"{srv.url}bench.html?w={args.width}&h={args.height}")
        page.wait_for_function("window.bench && window.bench.ready", timeout=300_000)
        t0 = time.time()
        res = page.evaluate(f"window.bench.run({int(args.frames)})")
        wall = time.time() - t0
        version = browser.version
        browser.close()
    if errors:
        raise SystemExit(f"page errors: {errors}")
    print(f"model: {what}: {model.mesh.faces.shape[0]} triangles, {model.size}^2 maps, "
          f"{assets.scene['basis']['groups'] * 4} basis slots ({len(assets.scene['basis']['names'])} used)")
    print(f"chromium {version}, WebGL renderer: {res['renderer']}; {platform.machine()}; "
          f"{args.width}x{args.height}, {args.frames} frames each, {wall:.1f} s in all")
    print("| material | ms / frame |\n| --- | ---: |")
    print(f"| faceskin (full: diffusion + view) | {res['faceskin_full_ms']:.0f} |")
    print(f"| faceskin (view only, diffusion cached) | {res['faceskin_view_only_ms']:.0f} |")
    print(f"| faceskin (view only, + the environment's 16 directions in the surface term) | "
          f"{res['faceskin_view_env_surface_ms']:.0f} |")
    if res.get("faceskin_view_traits_ms") is not None:
        print(f"| faceskin (view only, a trait's BRDF blend on) | {res['faceskin_view_traits_ms']:.0f} |")
    print(f"| three.js MeshPhysicalMaterial | {res['mesh_physical_ms']:.0f} |")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
