"""``make validate``: render each exported scene that renders here and compare it with faceskin's own render.

For one synthetic subject (``make_subject(Traits(), seed=0, size=MAPS, shape="ict:0")``), one camera
(``faceskin.render.cameras.default_camera``, SIZE^2) and one point light (``300,250,700`` mm, irradiance ~1 at
the head centre), this script

1. renders the model with faceskin (``Renderer``, the same options ``faceskin render`` uses: hierarchical
   dipole for the subsurface term, trilinear table lookups; irradiance surfels at IRRADIANCE^2, and once more at
   half that to report how converged the dipole is) and keeps its components: ``surface``
   (``Fr fs E``), ``subsurface`` (the dipole), ``brdf`` (the BRDF approximation ``Ft Ft Rd / pi E``);
2. exports the model with ``faceskin.export.formats.export_model`` (glTF, Blender, Mitsuba, pbrt) and
   validates the .glb with the Khronos validator (``tools/gltf-validate``, when node_modules is there);
3. renders the Mitsuba 3 scene (``scalar_rgb``): the exported ``scene.xml`` as written, and its
   surface-only / subsurface-only variants;
4. renders the Blender scene with Cycles (Random Walk (Skin)) through ``bpy`` when ``--blender-python``
   names a Python that imports it (``make validate`` makes ``.venv-bpy``): full, surface, subsurface;
5. prints the relative RMSE ``sqrt(mean (x - ref)^2) / sqrt(mean ref^2)`` over the skin pixels (fully
   covered in faceskin's render, all three channels) and over their interior (2 px away from the
   silhouettes, where the view is grazing) per target and component, the GGX fit's error, the Cycles
   noise (two seeds), and writes them to ``OUT/validate.json``.

pbrt-v4 has no binary here: its scene is exported and tokenised only (tests/export).

Usage::

    python benchmarks/validate_exports.py --out out/validate [--size 128] [--maps 64] [--spp 16] [--irradiance-size 1024]
        [--blender-samples 1024] [--blender-python .venv-bpy/bin/python]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def rel_rmse(x, ref, mask) -> float:
    d = (np.asarray(x, float) - np.asarray(ref, float))[mask]
    r = np.asarray(ref, float)[mask]
    return float(np.sqrt(np.mean(d ** 2)) / max(np.sqrt(np.mean(r ** 2)), 1e-30))


def ratio_of_means(x, ref, mask) -> float:
    return float(np.asarray(x, float)[mask].mean() / max(np.asarray(ref, float)[mask].mean(), 1e-30))


def render_blender(python: str, scene_py: Path, out_exr: Path, component: str, samples: int,
                   seed: int = 0) -> np.ndarray | None:
    code = ("import sys, runpy; script = sys.argv[1]; sys.argv = ['blender_scene.py', '--', '--render', sys.argv[2], "
            "'--samples', sys.argv[3], '--component', sys.argv[4], '--seed', sys.argv[5]]; "
            "runpy.run_path(script, run_name='__main__')")
    scene_py, out_exr = Path(scene_py).resolve(), Path(out_exr).resolve()  # the render runs in the scene's folder
    run = subprocess.run([python, "-c", code, str(scene_py), str(out_exr), str(samples), component, str(seed)],
                         cwd=scene_py.parent,
                         capture_output=True, text=True, timeout=1800)
    if run.returncode != 0 or not out_exr.is_file():
        print(f"blender render failed ({component}): {run.stderr[-800:]}", file=sys.stderr)
        return None
    from faceskin.io.exr import read_exr

    ch = read_exr(out_exr)
    names = {k.split(".")[-1]: k for k in ch}
    return np.stack([ch[names[c]] for c in "RGB"], axis=2).astype(np.float32)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "out" / "validate")
    p.add_argument("--size", type=int, default=128, help="image size")
    p.add_argument("--maps", type=int, default=64, help="subject map size")
    p.add_argument("--spp", type=int, default=16, help="samples per pixel (faceskin, Mitsuba)")
    p.add_argument("--blender-samples", type=int, default=1024)
    p.add_argument("--irradiance-size", type=int, default=1024,
                   help="faceskin's irradiance surfel texture (the maps' 64^2 makes the dipole blocky; the script "
                        "reports how much the subsurface term still changes from half this size)")
    p.add_argument("--blender-python", default=None, help="a Python that imports bpy")
    args = p.parse_args(argv)
    if args.blender_python and os.sep in args.blender_python:  # the renders run in the scene's folder
        args.blender_python = str(Path(args.blender_python).absolute())

    from faceskin.export.formats import FORMATS, export_model
    from faceskin.export.maps import derive_maps
    from faceskin.export.mitsuba_scene import write_mitsuba_scene
    from faceskin.io.exr import write_rgb
    from faceskin.io.png import write_png
    from faceskin.render.cameras import default_camera, light_from_text
    from faceskin.render.mitsuba import load_mitsuba
    from faceskin.render.renderer import Renderer, RenderOptions
    from faceskin.synth.subject import Traits, make_subject

    out = args.out
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    t0 = time.time()
    model = make_subject(Traits(), seed=0, size=args.maps, shape="ict:0")
    cam = default_camera(model, args.size)
    lights = [light_from_text("300,250,700")]
    maps = derive_maps(model)
    fit = maps.specular.summary(maps.covered)
    print(f"subject ready ({time.time() - t0:.0f} s); GGX fit over {fit['texels']} texels: relative RMSE median "
          f"{fit['rel_rmse_median']:.3f} (p90 {fit['rel_rmse_p90']:.3f}) linear, {fit['rel_rmse_cbrt_median']:.3f} "
          f"(p90 {fit['rel_rmse_cbrt_p90']:.3f}) cube-root; alpha median {fit['alpha_median']:.3f}, s median "
          f"{fit['scale_median']:.3f}")

    t0 = time.time()
    ref = Renderer(model, RenderOptions(subsurface="hierarchical", spp=args.spp,
                                        irradiance_size=args.irradiance_size)).render(cam, lights)
    print(f"faceskin render {time.time() - t0:.0f} s")
    coarse = Renderer(model, RenderOptions(subsurface="hierarchical", spp=args.spp,
                                           irradiance_size=max(args.irradiance_size // 2, 1))).render(cam, lights)
    mask = ref.coverage >= 0.999
    from scipy.ndimage import binary_erosion

    interior = binary_erosion(mask, iterations=2)  # 2 px away from silhouettes (grazing views) and holes
    components = {"full": ref.radiance, "surface": ref.surface, "subsurface": ref.subsurface, "brdf": ref.brdf}
    for k, v in components.items():
        write_rgb(out / f"faceskin_{k}.exr", v)
    np.savez_compressed(out / "skin_pixels.npz", mask=mask, interior=interior)

    exports = {f: export_model(model, out / f"export_{f}", f, camera=cam, lights=lights, maps=maps, spp=args.spp)
               for f in FORMATS}
    results = {"specular_fit": fit, "skin_pixels": int(mask.sum()), "interior_pixels": int(interior.sum()), "image_size": args.size, "maps": args.maps,
               "spp": args.spp, "blender_samples": args.blender_samples, "irradiance_size": args.irradiance_size,
               "rows": []}

    node = shutil.which("node")
    validator = ROOT / "tools" / "gltf-validate"
    if node and (validator / "node_modules" / "gltf-validator").is_dir():
        run = subprocess.run([node, str(validator / "validate.mjs"), str(exports["gltf"])], capture_output=True,
                             text=True, timeout=600)
        issues = json.loads(run.stdout)["issues"]
        results["gltf_validator"] = {k: issues[k] for k in ("numErrors", "numWarnings", "numInfos", "numHints")}
        print(f"Khronos glTF validator: {issues['numErrors']} errors, {issues['numWarnings']} warnings, "
              f"{issues['numInfos']} infos ({'; '.join(m['code'] for m in issues['messages'])})")

    def add(target, component, img, against):
        row = {"target": target, "component": component, "against": against,
               "rel_rmse": rel_rmse(img, components[against], mask),
               "rel_rmse_interior": rel_rmse(img, components[against], interior),
               "mean_ratio": ratio_of_means(img, components[against], mask)}
        results["rows"].append(row)
        write_rgb(out / f"{target}_{component}.exr", img)

    mi = load_mitsuba("scalar_rgb")
    t0 = time.time()
    scenes = {"full": exports["mitsuba"]}
    for c in ("surface", "subsurface"):
        scenes[c] = write_mitsuba_scene(exports["mitsuba"].parent, model, maps, cam, lights, spp=args.spp, components=c)
    mimg = {c: np.array(mi.render(mi.load_file(str(s))), dtype=np.float32)[..., :3] for c, s in scenes.items()}
    print(f"Mitsuba 3 renders {time.time() - t0:.0f} s")
    add("mitsuba", "full", mimg["full"], "full")
    add("mitsuba", "surface", mimg["surface"], "surface")
    add("mitsuba", "subsurface", mimg["subsurface"], "subsurface")
    add("mitsuba", "subsurface", mimg["subsurface"], "brdf")
    results["faceskin_brdf_vs_dipole"] = rel_rmse(ref.brdf, ref.subsurface, mask)
    results["faceskin_dipole_half_irradiance"] = rel_rmse(coarse.subsurface, ref.subsurface, mask)

    if args.blender_python:
        t0 = time.time()
        bimg = {c: render_blender(args.blender_python, exports["blender"], out / f"cycles_{c}_raw.exr", c,
                                  args.blender_samples) for c in ("full", "surface", "subsurface")}
        print(f"Blender Cycles renders {time.time() - t0:.0f} s")
        if all(v is not None for v in bimg.values()):
            add("blender-cycles", "full", bimg["full"], "full")
            add("blender-cycles", "surface", bimg["surface"], "surface")
            add("blender-cycles", "subsurface", bimg["subsurface"], "subsurface")
            add("blender-cycles", "subsurface", bimg["subsurface"], "brdf")
            results["cycles_vs_mitsuba_surface"] = rel_rmse(bimg["surface"], mimg["surface"], mask)
            again = render_blender(args.blender_python, exports["blender"], out / "cycles_subsurface_seed1_raw.exr",
                                   "subsurface", args.blender_samples, seed=1)
            if again is not None:  # Monte Carlo noise of one Cycles image: RMSE of two seeds / sqrt(2)
                results["cycles_noise_rel_rmse"] = rel_rmse(again, bimg["subsurface"], mask) / np.sqrt(2.0)
        else:
            results["blender"] = "render failed"
    else:
        results["blender"] = "not rendered: no --blender-python with bpy"

    exposure = 1.0 / max(float(np.percentile(ref.radiance[mask], 99)), 1e-12)
    for name in ["faceskin_full"] + [f"{r['target']}_{r['component']}" for r in results["rows"]]:
        from faceskin.io.exr import read_rgb

        write_png(out / f"{name}.png", read_rgb(out / f"{name}.exr"), exposure=exposure)
    (out / "validate.json").write_text(json.dumps(results, indent=1) + "\n")
    print(f"\nrelative RMSE on {results['skin_pixels']} skin pixels ({args.size}^2, spp {args.spp}):")
    print(f"| target | component | against faceskin | rel. RMSE | interior ({results['interior_pixels']} px) | mean ratio |")
    print("| --- | --- | --- | ---: | ---: | ---: |")
    for r in results["rows"]:
        print(f"| {r['target']} | {r['component']} | {r['against']} | {r['rel_rmse']:.3f} | {r['rel_rmse_interior']:.3f} "
              f"| {r['mean_ratio']:.3f} |")
    print(f"faceskin's BRDF approximation vs its dipole: {results['faceskin_brdf_vs_dipole']:.3f}")
    print(f"faceskin's dipole at {max(args.irradiance_size // 2, 1)}^2 irradiance surfels vs "
          f"{args.irradiance_size}^2: {results['faceskin_dipole_half_irradiance']:.3f}")
    if "cycles_vs_mitsuba_surface" in results:
        print(f"Cycles vs Mitsuba, the exported surface lobe: {results['cycles_vs_mitsuba_surface']:.3f}")
    if "cycles_noise_rel_rmse" in results:
        print(f"Cycles noise (one image, {args.blender_samples} samples): {results['cycles_noise_rel_rmse']:.3f}")
    print(f"\nwrote {out / 'validate.json'}")
    if results.get("blender") == "render failed":  # asked for and not made: the table lacks Cycles
        print("validate: error: the Blender Cycles renders failed (see above)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
