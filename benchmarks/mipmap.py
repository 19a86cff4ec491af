"""Mip-mapped map lookups (issue 17, "filtered maps"): aliasing of fine map detail, the magnified case, speed.

Prints two tables.

* *minified*: a face whose maps (``--size``, default 2048^2) carry detail at a few texels (pores: a
  band-passed noise modulating the albedo, the coefficient maps and the translucency; fine wrinkles: a
  band-passed tilt of the normal map) rendered at ``--pixels`` (default 256^2, several texels per pixel)
  with direct lighting and the surface term (``subsurface="brdf"``), spp 1, with and without mip-mapping,
  against an 8 x 8 supersampled render without mip-mapping (the box-filtered picture). Figures: relative
  RMSE ``|img - ref|_2 / |ref|_2`` over skin pixels (fully covered in the reference, one pixel in from the
  silhouette), of the radiance and of its surface and diffuse components, and the render's seconds. The
  ``"hierarchical"`` mode's translucency lookups (same chains, same footprints) are not rendered here
  (an 8 x 8 hierarchical reference takes too long); ``tests/render/test_mipmap.py`` checks them.
* *magnified*: the same face's 256^2 maps (without the added detail) rendered at 1024^2, spp 1:
  :func:`~faceskin.experiments.recovery.render_texel_grid`'s ratio (about 1: no texel grid) with and
  without mip-mapping, the fraction of camera samples that read a level above 0 and the largest pixel
  difference between the two renders.

Usage::

    NUMBA_NUM_THREADS=2 PYTHONPATH=src python benchmarks/mipmap.py
    NUMBA_NUM_THREADS=2 PYTHONPATH=src python benchmarks/mipmap.py --size 1024 --pixels 128
    NUMBA_NUM_THREADS=2 PYTHONPATH=src python benchmarks/mipmap.py --build      # the chains' build times
    NUMBA_NUM_THREADS=2 PYTHONPATH=src python benchmarks/mipmap.py --sweep=-1,-0.5,0,0.5 --size 1024 --pixels 128

(``setup s`` in the first table is ``Renderer(...)`` -- the coefficient compression, the ray caster and the
chains -- under the machine's load; ``--build`` times the chains alone.)
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

LIGHT = "250,200,650"


def _band_noise(rng, size: int, channels: int, lo: float = 0.7, hi: float = 2.5) -> np.ndarray:
    """(size, size, channels) zero-mean unit-variance noise band-passed to ``lo``..``hi`` texels (Gaussian sigmas)."""
    from scipy import ndimage

    out = np.empty((size, size, channels), np.float32)
    for c in range(channels):
        w = rng.standard_normal((size, size))
        b = ndimage.gaussian_filter(w, lo) - ndimage.gaussian_filter(w, hi)
        out[..., c] = b / b.std()
    return out


def _upsampled(tex: np.ndarray, size: int) -> np.ndarray:
    from faceskin.model.texture import sample_bilinear, texel_centers

    t = np.asarray(tex)
    flat = sample_bilinear(t, texel_centers(size), dtype=np.float32)
    return flat.reshape((size, size) + t.shape[2:])


def fine_detail_model(base, size: int, *, seed: int = 0):
    """``base``'s maps upsampled to ``size`` with detail at 1-3 texels on every map (pores, fine wrinkles)."""
    rng = np.random.default_rng(seed)
    pores = _band_noise(rng, size, 1)[..., 0]
    albedo = np.clip(_upsampled(base.albedo, size) * (1.0 + 0.35 * pores)[..., None], 0.01, 0.95)
    normal = _upsampled(base.normal, size)
    length = np.linalg.norm(normal, axis=2, keepdims=True)
    normal = normal / np.where(length > 0, length, 1.0) + 0.35 * _band_noise(rng, size, 3)
    normal = (normal / np.linalg.norm(normal, axis=2, keepdims=True)).astype(np.float32)
    coeffs = (_upsampled(base.coeffs, size) * (1.0 + 0.4 * pores)[..., None]).clip(0.0, None).astype(np.float32)
    tr = np.asarray(base.translucency)
    translucency = (_upsampled(tr, size) * (1.0 + 0.3 * pores).reshape((size, size) + (1,) * (tr.ndim - 2)))
    return dataclasses.replace(base, albedo=albedo.astype(np.float32), normal=normal, coeffs=coeffs,
                               translucency=translucency.astype(np.float32))


def _base_model(map_size: int):
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    return make_subject(Traits(), seed=0, size=map_size, shape="procedural")


def rel_rmse(img: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
    a, b = np.asarray(img, np.float64)[mask], np.asarray(ref, np.float64)[mask]
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2)))


def minified(size: int, pixels: int, ref_spp: int,
             runs_wanted=("no mip", "mip", "mip, spp 4", "no mip, spp 4")) -> list[dict]:
    from scipy import ndimage

    from faceskin.render.cameras import default_camera, light_from_text
    from faceskin.render.renderer import Renderer, RenderOptions

    model = fine_detail_model(_base_model(256), size)
    cam = default_camera(model, pixels)
    light = [light_from_text(LIGHT)]
    Renderer(model, RenderOptions(subsurface="brdf")).render(default_camera(model, 32), light)  # compile
    settings = {"no mip": (1, False), "mip": (1, True), "mip, spp 4": (4, True), "no mip, spp 4": (4, False)}
    runs = {}
    for name, (spp, mip) in [("reference (no mip)", (ref_spp, False))] + [(r, settings[r]) for r in runs_wanted]:
        t0 = time.perf_counter()
        ren = Renderer(model, RenderOptions(subsurface="brdf", spp=spp, mipmap=mip))
        built = time.perf_counter() - t0
        res = ren.render(cam, light)
        runs[name] = (res, built, time.perf_counter() - t0)
    ref = runs["reference (no mip)"][0]
    skin = ndimage.binary_erosion(ref.coverage >= 1.0, iterations=1)
    rows = []
    for name, (res, built, seconds) in runs.items():
        rows.append({"run": name, "maps": size, "pixels": pixels, "skin_px": int(skin.sum()),
                     "radiance": rel_rmse(res.radiance, ref.radiance, skin),
                     "surface": rel_rmse(res.surface, ref.surface, skin),
                     "diffuse": rel_rmse(res.brdf, ref.brdf, skin), "setup_s": built, "seconds": seconds})
    return rows


def magnified(pixels: int = 1024, map_size: int = 256) -> list[dict]:
    from faceskin.experiments.recovery import render_texel_grid
    from faceskin.render.cameras import default_camera, light_from_text
    from faceskin.render.mipmap import LOD_BIAS
    from faceskin.render.renderer import Renderer, RenderOptions

    model = _base_model(map_size)
    cam = default_camera(model, pixels)
    light = [light_from_text(LIGHT)]
    rows, images = [], {}
    for mip in (False, True):
        opts = RenderOptions(subsurface="brdf", mipmap=mip)
        grid = render_texel_grid(model, cam, light, options=opts)
        ren = Renderer(model, opts)
        view = ren.view(cam)
        lam = np.log2(np.maximum(view.footprint, 1e-30) * map_size) + LOD_BIAS
        images[mip] = ren.render(cam, light).radiance
        rows.append({"mipmap": mip, "ratio": grid["ratio"], "amplitude": grid["amplitude"],
                     "above_level0": float(np.mean(lam > 0.0)), "median_lambda": float(np.median(lam))})
    diff = np.abs(images[True] - images[False])
    rows[1]["max_px_diff_rel"] = float(diff.max() / images[False].max())
    rows[1]["px_changed"] = float(np.mean(diff.sum(-1) > 0))
    return rows


def build_times(size: int) -> list[dict]:
    """Seconds to build the mip chains of the fine-detail face's maps (what ``Renderer(...)`` adds), best of 3."""
    from faceskin.render.mipmap import build_mipmap
    from faceskin.render.renderer import compress_coefficients

    model = fine_detail_model(_base_model(256), size)
    weights, _ = compress_coefficients(model.coeffs, model.basis)
    build_mipmap(np.zeros((4, 4, 1), np.float32))  # compile
    rows = []
    for name, tex in (("normal", model.normal), ("albedo", model.albedo), ("coefficients", weights),
                      ("translucency", model.translucency)):
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            mip = build_mipmap(tex)
            best = min(best, time.perf_counter() - t0)
        rows.append({"map": name, "shape": tuple(np.shape(tex)), "levels": int(mip.levels.shape[0]),
                     "atlas_mb": mip.atlas.nbytes / 2 ** 20, "seconds": best})
    return rows


def sweep(size: int, pixels: int, ref_spp: int, biases: list[float]) -> list[dict]:
    """:func:`minified`'s spp-1 mip row at each ``LOD_BIAS``: one child process each, with its own numba cache
    (the kernels inline the constant at compile time)."""
    import json
    import os
    import subprocess
    import sys
    import tempfile

    rows = []
    for bias in biases:
        with tempfile.TemporaryDirectory() as cache:
            env = dict(os.environ, NUMBA_CACHE_DIR=cache)
            out = subprocess.run([sys.executable, __file__, "--sweep-child", str(bias), "--size", str(size),
                                  "--pixels", str(pixels), "--ref-spp", str(ref_spp)], env=env, check=True,
                                 capture_output=True, text=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    return rows


def _sweep_child(bias: float, size: int, pixels: int, ref_spp: int) -> None:
    import json

    import faceskin.render.mipmap as mipmap

    mipmap.LOD_BIAS = bias  # before any kernel is compiled
    rows = {r["run"]: r for r in minified(size, pixels, ref_spp, runs_wanted=("no mip", "mip"))}
    print(json.dumps({"bias": bias, "no mip": rows["no mip"]["radiance"], "mip": rows["mip"]["radiance"],
                      "mip diffuse": rows["mip"]["diffuse"], "mip surface": rows["mip"]["surface"]}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=2048, help="map size of the minified case")
    ap.add_argument("--pixels", type=int, default=256, help="image size of the minified case")
    ap.add_argument("--ref-spp", type=int, default=64, help="samples per pixel of the reference")
    ap.add_argument("--skip-magnified", action="store_true")
    ap.add_argument("--build", action="store_true", help="only the chains' build times at --size")
    ap.add_argument("--sweep", type=str, default=None, help="comma-separated LOD_BIAS values: the mip row of each")
    ap.add_argument("--sweep-child", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.sweep_child is not None:
        _sweep_child(args.sweep_child, args.size, args.pixels, args.ref_spp)
        return
    if args.sweep:
        print(f"LOD_BIAS sweep: {args.size}^2 maps at {args.pixels}^2, spp 1, relative RMSE against {args.ref_spp} "
              "spp without mip")
        print(f"{'bias':>6} {'no mip':>8} {'mip':>8} {'diffuse':>8} {'surface':>8}")
        for r in sweep(args.size, args.pixels, args.ref_spp, [float(b) for b in args.sweep.split(",")]):
            print(f"{r['bias']:>6.2f} {r['no mip']:>8.4f} {r['mip']:>8.4f} {r['mip diffuse']:>8.4f} "
                  f"{r['mip surface']:>8.4f}")
        return
    if args.build:
        print(f"{'map':<14} {'shape':>18} {'levels':>7} {'atlas MB':>9} {'seconds':>8}")
        for r in build_times(args.size):
            print(f"{r['map']:<14} {str(r['shape']):>18} {r['levels']:>7} {r['atlas_mb']:>9.1f} {r['seconds']:>8.3f}")
        return
    rows = minified(args.size, args.pixels, args.ref_spp)
    print(f"minified: {args.size}^2 maps at {args.pixels}^2, relative RMSE against {args.ref_spp} spp without mip "
          f"({rows[0]['skin_px']} skin pixels)")
    print(f"{'run':<20} {'radiance':>9} {'surface':>9} {'diffuse':>9} {'setup s':>8} {'seconds':>8}")
    for r in rows:
        print(f"{r['run']:<20} {r['radiance']:>9.4f} {r['surface']:>9.4f} {r['diffuse']:>9.4f} "
              f"{r['setup_s']:>8.2f} {r['seconds']:>8.2f}")
    if args.skip_magnified:
        return
    rows = magnified()
    print("\nmagnified: 256^2 maps at 1024^2, spp 1 (texel grid ratio ~1: no grid)")
    print(f"{'mipmap':<8} {'ratio':>7} {'samples lambda>0':>17} {'median lambda':>14} {'max |diff| / max':>17} "
          f"{'px changed':>11}")
    for r in rows:
        print(f"{str(r['mipmap']):<8} {r['ratio']:>7.3f} {r['above_level0']:>17.4f} {r['median_lambda']:>14.2f} "
              f"{r.get('max_px_diff_rel', 0.0):>17.2e} {r.get('px_changed', 0.0):>11.4f}")


if __name__ == "__main__":
    main()
