"""The demo: the whole chain on the embedded default, gathered in ``out/report.html``.

Stages (each shows progress and is timed in the report):

1. the default 59-BRDF basis, written as MERL files, and its contact sheet;
2. a synthetic subject (procedural face, ground-truth maps from traits);
3. the virtual dome capture (16 cameras x 150 lights at 256^2, HDR, contact sensor);
4. a dome contact sheet (every camera under one light, one camera under many);
5. renders of the ground truth: hierarchical subsurface, component images
   (surface / subsurface / BRDF approximation, the paper's Figure 12), and the
   real head scan of ``../shared/refdata/heads/leeperrysmith`` with a
   different subject's traits;
6. the fit of the capture with 10 lights and one camera held out
   (:func:`faceskin.experiments.recovery.holdout_split`): the recovery table against
   the ground truth (printed and in the report), Figure 11 (photographs beside
   renders of the fitted model), Figure 12 (its components), Figure 7 (1, 2, 4
   and 24 NMF bases), Figure 15 (NMF error against k), the fitted maps;
7. a capture of the real head scan (16 x 150 at 128^2), its fit and recovery
   table.

The 256^2 capture keeps ``make demo`` within 20 minutes on 2 cores (the
512^2 capture alone takes ~7 minutes, ``benchmarks/render.py``).
``quick=True`` makes smaller captures (8 cameras x 40 lights at 128^2).
"""

from __future__ import annotations

import html
import json
import os
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from faceskin.analysis.basis_plot import plot_basis_sheet
from faceskin.errors import MissingFileError, OutputExistsError
from faceskin.experiments.demo_population import PopulationDemo, population_section
from faceskin.experiments.hero import HeroConfig, hero_html, hero_pictures
from faceskin.experiments.recovery import (compared_rows, gap_by_component, holdout_split, recovery,
                                          relighting_error)
from faceskin.fit.basis import plot_error_curve
from faceskin.fit.pipeline import FitOptions, fit_capture, lumitexels_of, subset_capture
from faceskin.io.basis_cache import cached_default_basis
from faceskin.io.capture_bundle import read_capture
from faceskin.io.merl import write_basis_merl
from faceskin.io.mesh import read_mesh
from faceskin.io.model_bundle import read_model, write_model
from faceskin.io.png import srgb_encode, write_png
from faceskin.render.cameras import default_camera, light_from_text
from faceskin.render.renderer import Renderer, RenderOptions
from faceskin.rig.dome import make_dome
from faceskin.synth.dome import virtual_capture
from faceskin.synth.subject import make_subject, read_color_map, sensor_sites
from faceskin.synth.traits import Traits

# matplotlib alone is imported inside the figure functions: selecting its Agg backend is a process-wide
# switch, made only when the demo draws (not when a caller imports DemoConfig).

HEAD_DIR = Path(__file__).resolve().parents[3] / ".." / "shared" / "refdata" / "heads" / "leeperrysmith"
HEAD_SCALE_MM = 53.0  # the scan's units are about 53 mm (chin to crown ~4.3 units)


@dataclass
class DemoConfig:
    n_lights: int = 150
    n_cameras: int = 16
    image_size: int = 256     # the fit's time budget (benchmarks/render.py times the 512^2 capture)
    map_size: int = 256
    render_size: int = 1024
    seed: int = 0
    n_nmf: int = 4
    figure7_ks: tuple = (1, 2, 4, 24)
    figure7_data_iters: int = 10  # data-space refit alternations of Figure 7's other bases (the main model: 50)
    nmf_ks: tuple = (1, 2, 3, 4, 6, 8, 12, 16, 24)  # Figure 15
    head_lights: int = 150    # the head-scan capture (smaller images: it is the second subject)
    head_cameras: int = 16
    head_size: int = 128
    shape: str = "ict"  # the subject's face (make_subject(shape=...)): an ICT identity drawn from the seed
    face_resolution_mm: float = 1.0  # with shape="procedural": its marching-cubes grid (then 40k triangles)
    world: str = "transport"  # the subjects' subsurface physics (make_subject(subsurface=...)): not the fit's model
    world_surface: str = "oil"  # the subjects' surface (make_subject(surface=...)): not the fit's basis
    # faceskin's subsurface options reported beside the paper's, (subsurface, weighting) each: photon beam
    # diffusion (physics independent of the world's), and the transport table (the world's own subsurface)
    best: tuple = (("pbd", "angular"), ("transport", "angular"))
    # faceskin's surface term: fs alone (the lobes' own Fresnel), not the paper's Fr(n.wi) fs
    best_surface_fresnel: bool = False
    population: PopulationDemo = field(default_factory=PopulationDemo)  # a few faces via capture, analysed
    hero: HeroConfig = field(default_factory=HeroConfig)  # the opening pictures (experiments/hero.py)

    @classmethod
    def quick(cls) -> DemoConfig:
        return cls(n_lights=40, n_cameras=8, image_size=128, map_size=128, render_size=256, figure7_ks=(1, 2, 4),
                   nmf_ks=(1, 2, 3, 4, 6, 8), head_lights=40, head_cameras=8, head_size=96,
                   face_resolution_mm=1.5, population=PopulationDemo.quick(), hero=HeroConfig.quick())


@dataclass
class Report:
    out: Path
    sections: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)

    def add(self, title: str, html_body: str) -> None:
        self.sections.append((title, html_body))

    def write(self) -> Path:
        rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.1f} s</td></tr>" for k, v in self.timings.items())
        body = "".join(f"<h2>{html.escape(t)}</h2>\n{b}\n" for t, b in self.sections)
        page = f"""<!doctype html><html><head><meta charset="utf-8"><title>faceskin demo</title>
<style>body{{font-family:sans-serif;max-width:1400px;margin:auto}} img{{max-width:100%}}
table{{border-collapse:collapse}} td,th{{border:1px solid #ccc;padding:2px 8px}} figure{{display:inline-block;margin:4px}}</style>
</head><body><h1>faceskin demo</h1>
<p>Weyrich et al. 2006 skin model: synthetic subject &rarr; virtual dome &rarr; renders.</p>
{body}<h2>Timings</h2><table>{rows}</table></body></html>"""
        path = self.out / "report.html"
        path.write_text(page, encoding="utf-8")
        return path


def _img(path: Path, caption: str, out: Path, width: int | None = None) -> str:
    w = f' width="{width}"' if width else ""
    return (f'<figure><img src="{html.escape(str(path.relative_to(out)))}"{w}>'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _stage(report: Report, console: Console, name: str):
    class _Timer:
        def __enter__(self):
            console.rule(f"[bold]{name}")
            self.t0 = time.perf_counter()

        def __exit__(self, *exc):
            report.timings[name] = time.perf_counter() - self.t0
            return False

    return _Timer()


def dome_contact_sheet(capture_dir: Path, out_png: Path, *, light: int | None = None, camera: int = 0,
                       n_lights_shown: int = 16) -> Path:
    """A grid: every camera under one light (top rows), one camera under evenly spread lights (bottom rows)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cap = read_capture(capture_dir)
    n_cam, n_light = len(cap.rig.cameras), len(cap.rig.lights)
    if light is None:  # the light closest to the front (+z)
        light = int(np.argmax([l.position[2] / np.linalg.norm(l.position) for l in cap.rig.lights]))
    lights = np.linspace(0, n_light - 1, min(n_lights_shown, n_light)).round().astype(int)
    tiles = [(f"cam{c:02d} / light{light:03d}", cap.images[(c, light)]) for c in range(n_cam)]
    tiles += [(f"cam{camera:02d} / light{l:03d}", cap.images[(camera, l)]) for l in lights]
    cols = 8
    rows = -(-len(tiles) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * 2.0, rows * 2.15))
    scale = 1.0 / max(np.percentile(np.concatenate([t[1].ravel() for t in tiles]), 99.5), 1e-6)
    for ax in np.ravel(axes):
        ax.axis("off")
    for ax, (label, img) in zip(np.ravel(axes), tiles):
        ax.imshow(np.clip(srgb_encode(np.clip(img * scale * 0.8, 0, 1)), 0, 1))
        ax.set_title(label, fontsize=7)
    fig.suptitle(f"virtual dome: {n_cam} cameras x {n_light} lights (HDR, tone-mapped with one exposure)")
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)
    return out_png


def _tone(img: np.ndarray, scale: float) -> np.ndarray:
    return np.clip(srgb_encode(np.clip(np.asarray(img, np.float64) * scale, 0, 1)), 0, 1)


def _grid_png(rows: list, out_png: Path, title: str, *, cell: float = 2.6) -> Path:
    """A matplotlib grid of (label, RGB image in [0, 1]) rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n_r, n_c = len(rows), max(len(r) for r in rows)
    fig, axes = plt.subplots(n_r, n_c, figsize=(n_c * cell, n_r * (cell + 0.2)), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for i, row in enumerate(rows):
        for j, (label, img) in enumerate(row):
            axes[i, j].imshow(img, interpolation="nearest")
            axes[i, j].set_title(label, fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(out_png, dpi=90)
    plt.close(fig)
    return out_png


def timing_summary(timings: dict) -> str:
    """The fit's stage times (``FitResult.timings``, seconds) as one line of the demo's report.

    The nested ``"NMF basis: ..."`` entries (recorded before the stage that holds them) are shown inside
    it, so that the list adds up:

    >>> timing_summary({"lumitexels": 24.0, "NMF basis: data gather": 5.0, "NMF (k=4) + refit": 106.0})
    'lumitexels 24 s, NMF (k=4) + refit 106 s (of which data gather 5 s)'
    """
    parts, nested = [], []
    for name, sec in timings.items():
        if name.startswith("NMF basis:"):
            nested.append(f"{name[len('NMF basis: '):]} {sec:.0f} s")
            continue
        parts.append(f"{name} {sec:.0f} s" + (f" (of which {', '.join(nested)})" if nested else ""))
        nested = []
    return ", ".join(parts + nested)


def _and_list(items) -> str:
    """``"1, 2, 4 and 24"``."""
    items = [str(x) for x in items]
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _crop_box(masks) -> tuple:
    m = np.any(np.stack(masks), axis=0)
    r, c = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if r.size == 0:
        return slice(None), slice(None)
    pad = 4
    return slice(max(r[0] - pad, 0), r[-1] + pad + 1), slice(max(c[0] - pad, 0), c[-1] + pad + 1)


def figure11(capture, model, pairs, out_png: Path, *, title: str) -> Path:
    """Photographs beside renders of the fitted model under the same calibrated camera and light (Figure 11)."""
    ren = Renderer(model, RenderOptions(subsurface="texture"))
    rows, views = [], {}
    for cam, light in pairs:
        if cam not in views:
            views[cam] = ren.view(capture.rig.cameras[cam])
        res = ren.shade(views[cam], [capture.rig.lights[light]])
        photo = np.asarray(capture.images[(cam, light)], np.float64)
        ys, xs = _crop_box([res.coverage > 0])
        scale = 0.8 / max(np.percentile(photo[ys, xs], 99.0), 1e-9)
        diff = np.abs(res.radiance - photo)
        rows.append([(f"photograph cam{cam:02d} light{light:03d}", _tone(photo[ys, xs], scale)),
                     ("render of the fitted model", _tone(res.radiance[ys, xs], scale)),
                     ("|difference| x 4", _tone(diff[ys, xs], 4 * scale))])
    return _grid_png(rows, out_png, title)


def figure_components(model, camera, light, out_png: Path, *, title: str) -> Path:
    """Full model, surface only, subsurface only, BRDF approximation only (Figure 12)."""
    res = Renderer(model, RenderOptions(subsurface="hierarchical")).render(camera, [light])
    ys, xs = _crop_box([res.coverage > 0])
    scale = 0.8 / max(np.percentile(res.radiance[ys, xs], 99.0), 1e-9)
    row = [("full model", _tone(res.radiance[ys, xs], scale)), ("surface only (x 3)", _tone(res.surface[ys, xs], 3 * scale)),
           ("subsurface only", _tone(res.subsurface[ys, xs], scale)),
           ("BRDF approximation only", _tone(res.brdf[ys, xs], scale))]
    return _grid_png([row], out_png, title)


def figure7(models_by_k: dict, camera, light, out_png: Path, *, title: str, errors: dict | None = None) -> Path:
    """Renders with different numbers of NMF basis BRDFs (Figure 7), surface term beside the full render.

    ``errors``: k -> (held-out lights, held-out camera) relative RMSE, written under each render. The models
    share the main model's albedo and normal maps (refined against its surface term): only the surface term
    differs from k to k.
    """
    full, surf = [], []
    scale = None
    for k, model in models_by_k.items():
        res = Renderer(model, RenderOptions(subsurface="texture")).render(camera, [light])
        ys, xs = _crop_box([res.coverage > 0])
        if scale is None:
            scale = 0.8 / max(np.percentile(res.radiance[ys, xs], 99.0), 1e-9)
        label = f"{k} NMF basis BRDF{'s' if k > 1 else ''}"
        if errors and k in errors:
            label += f"\nrelit {100 * errors[k][0]:.1f} % / {100 * errors[k][1]:.1f} %"
        full.append((label, _tone(res.radiance[ys, xs], scale)))
        surf.append((f"surface term, k = {k} (x 3)", _tone(res.surface[ys, xs], 3 * scale)))
    return _grid_png([full, surf], out_png, title)


def figure_maps(model, truth, out_png: Path, *, title: str) -> Path:
    """The fitted maps beside the ground truth: albedo, normal, translucency, NMF coefficient weights."""
    tr_scale = 1.0 / max(float(np.percentile(truth.translucency, 99.5)), 1e-6)
    c = np.asarray(model.coeffs, np.float64)
    c3 = c[..., :3] if c.shape[-1] >= 3 else np.concatenate([c, np.zeros(c.shape[:2] + (3 - c.shape[-1],))], -1)
    c3 = c3 / max(float(np.percentile(c3, 99.5)), 1e-9)
    rows = []
    for name, m in (("fitted", model), ("ground truth", truth)):
        rows.append([(f"{name} albedo Rd", _tone(m.albedo, 1.0)),
                     (f"{name} normal map", np.clip(np.asarray(m.normal) * 0.5 + 0.5, 0, 1)),
                     (f"{name} translucency 1/sigma_tr", np.clip(np.asarray(m.translucency) * tr_scale, 0, 1))])
    rows[0].append(("fitted NMF weights (first 3 as RGB)", np.clip(c3, 0, 1)))
    return _grid_png(rows, out_png, title)


def _recovery_html(rows) -> str:
    body = "".join(f"<tr><td>{html.escape(a)}</td><td>{html.escape(b)}</td><td>{html.escape(c)}</td></tr>"
                   for a, b, c in rows)
    return f"<table><tr><th>quantity</th><th>measured</th><th>target</th></tr>{body}</table>"


GAP_STRIDE = 5  # every 5th held-out pair for the gap by component (7 variants x 2 models of renders)


def _gap_html(rows, models) -> str:
    head = "".join(f"<th>{html.escape(m)}</th>" for m in models)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr><th>variant</th>{head}</tr>{body}</table>"


def _print_recovery(console: Console, title: str, rows) -> None:
    t = Table(title=title)
    for col in ("quantity", "measured", "target"):
        t.add_column(col)
    for r in rows:
        t.add_row(*r)
    console.print(t)


def fit_and_evaluate(capture_dir: Path, basis, out_dir: Path, *, n_nmf: int, extra_ks=(), progress: bool = True,
                     seed: int = 0, curve: bool = True, nmf_ks=(1, 2, 3, 4, 6, 8, 12, 16, 24),
                     extra_data_iters: int | None = None, best: tuple = (), best_surface_fresnel: bool = False):
    """Fit a virtual capture with held-out lights and camera: the paper's model, and faceskin's options.

    Returns (FitResult of the paper's model, recovery dicts ``{label: dict}``,
    HoldOut, capture, truth, ``{label: SkinModel}``): the paper's model
    first, then a second fit with faceskin's options, its surface term
    ``Fr fs`` or ``fs`` (``best_surface_fresnel``) and the first
    ``(subsurface, weighting)`` pair of ``best``, and a model for each pair of
    ``best`` (the same surface fit; model bundles beside,
    ``OUT_DIR-SUBSURFACE-WEIGHTING``). Both fits read the same lumitexels
    (:func:`faceskin.fit.pipeline.lumitexels_of`, extracted once).
    """
    cap = read_capture(capture_dir)
    truth = read_model(cap.ground_truth_path)
    hold = holdout_split(cap.rig)
    train = subset_capture(cap, cameras=hold.train_cameras, lights=hold.train_lights)
    size = truth.albedo.shape[0]
    opts = FitOptions(size=size, n_nmf=n_nmf, extra_ks=tuple(extra_ks), seed=seed,
                      nmf_ks=tuple(nmf_ks) if curve else (), extra_data_iters=extra_data_iters)
    t0 = time.perf_counter()
    bres = None
    with lumitexels_of(train, opts, progress=progress) as store:
        t_store = time.perf_counter() - t0
        res = fit_capture(train, basis, opts, progress=progress, store=store)
        res.timings = {"lumitexels": t_store, **res.timings}
        if best:
            bopts = replace(opts, subsurface=best[0][0], weighting=best[0][1], surface_fresnel=best_surface_fresnel,
                            extra_subsurface=tuple(tuple(b) for b in best[1:]), nmf_ks=(), extra_ks=())
            bres = fit_capture(train, basis, bopts, progress=progress, store=store)
    write_model(out_dir, res.model)
    recs = {"the paper's model": recovery(res, cap, truth, hold)}
    models = {"the paper's model": res.model}
    if bres is not None:
        surface = "Fr fs" if best_surface_fresnel else "fs"
        for name, weighting in best:
            other = bres.models_by_subsurface[(name, weighting)]
            write_model(Path(f"{out_dir}-{name}-{weighting}"), other)
            label = f"faceskin ({name}, {weighting} weighting, surface {surface})"
            recs[label] = recovery(bres, cap, truth, hold, model=other,
                                   truth_relight=recs["the paper's model"])  # the same truth, not rendered again
            models[label] = other
    return res, recs, hold, cap, truth, models


def _render_options(model, size: int = 1024) -> RenderOptions:
    """Options of the ground truth's renders: the exact hierarchy for the dipole, else texture space at 1024^2.

    Texture-space diffusion at the maps' own resolution (the demo's: 256^2,
    ~1 mm texels) draws the shadow edges of a 1024^2 image in texel steps; on
    the ICT atlas 2048^2 texels are ~0.28 mm, about a 1024^2 pixel: the irradiance
    grid is twice the render's ``size`` (at most 2048^2). The texture path renders
    4 samples per pixel and 16 at edge pixels (silhouettes, shadow edges:
    ``benchmarks/convergence.py``); the irradiance texels' 2x2 sub-texel samples only where a texel spans
    more than a pixel (``irradiance_supersampling=None``: not on that 2048^2 grid).
    """
    if model.subsurface == "dipole":
        return RenderOptions(subsurface="hierarchical")
    return RenderOptions(subsurface="texture", irradiance_size=min(2 * size, 2048), spp=4, adaptive_spp=16,
                         irradiance_supersampling=None)


DEMO_MARKERS = ("report.html", "basis/basis.json", "subject/model.json")
"""Files an earlier demo run leaves in its folder (the first two steps' bundles, the report at the end)."""


def check_demo_output(out: Path) -> None:
    """Refuse an ``out`` the demo did not write before (issue 18: never a folder holding anything else).

    The demo writes a dozen named files and bundles into ``out``, replacing its
    own from an earlier run (``make demo`` again); among a user's files it
    would replace any of the same names. Allowed: an absent or empty folder,
    or one holding one of :data:`DEMO_MARKERS` (an earlier run, also one that
    was interrupted after its first step).

    Raises
    ------
    OutputExistsError
        Naming ``out`` and what it holds.
    """
    out = Path(out)
    if not os.path.lexists(out):
        return
    if out.is_symlink() or not out.is_dir():
        raise OutputExistsError(out, "exists and is not a folder; choose another --out")
    entries = sorted(os.listdir(out))
    if not entries or any((out / m).is_file() for m in DEMO_MARKERS):
        return
    shown = ", ".join(repr(e) for e in entries[:3]) + (", ..." if len(entries) > 3 else "")
    raise OutputExistsError(out, f"holds {len(entries)} entr{'y' if len(entries) == 1 else 'ies'} ({shown}) but "
                                 "no earlier demo output (report.html, basis/, subject/); refusing to write the "
                                 "demo's files among them: choose a new or empty --out")


def run_demo(out: Path, *, quick: bool = False, config: DemoConfig | None = None) -> Path:
    """Run the demo into ``out`` (:func:`check_demo_output` first); returns the report's path."""
    cfg = config or (DemoConfig.quick() if quick else DemoConfig())
    out = Path(out)
    check_demo_output(out)
    out.mkdir(parents=True, exist_ok=True)
    console = Console()
    report = Report(out)
    t_start = time.perf_counter()

    with _stage(report, console, "basis"):
        basis = cached_default_basis()
        write_basis_merl(basis, out / "basis")
        plot_basis_sheet(basis, out / "basis.png")
    report.add("The default BRDF basis",
               f"<p>{basis.n_basis} monochrome dielectric BRDFs in the MERL layout, written to <code>basis/</code> "
               "as MERL <code>.binary</code> files; each on a lit sphere under two light directions.</p>"
               + _img(out / "basis.png", "basis contact sheet", out))

    traits = Traits(age=31, gender="male", skin_type="caucasian", condition="normal")
    with _stage(report, console, "subject"):
        subject = make_subject(traits, seed=cfg.seed, size=cfg.map_size, basis=basis,
                               shape=cfg.shape, resolution_mm=cfg.face_resolution_mm, subsurface=cfg.world,
                               surface=cfg.world_surface)
        write_model(out / "subject", subject)
    report.add("Synthetic subject", f"<p>Traits: {html.escape(json.dumps(traits.__dict__))}, seed {cfg.seed}, "
               f"{subject.mesh.n_faces} triangles, {cfg.map_size}<sup>2</sup> maps (model bundle "
               "<code>subject/</code>).</p>")

    with _stage(report, console, "capture"):
        rig = make_dome(cfg.n_lights, cfg.n_cameras, cfg.image_size)
        rep = virtual_capture(subject, rig, out / "capture", sites=sensor_sites(subject), seed=cfg.seed, half=True)
        dome_contact_sheet(out / "capture", out / "dome_sheet.png")
    report.add("Virtual dome capture",
               f"<p>{rep.n_images} HDR images ({cfg.n_cameras} cameras x {cfg.n_lights} lights, "
               f"{cfg.image_size}<sup>2</sup>, two exposures merged), {rep.n_saturated_pixels} saturated pixels, "
               f"{rep.seconds:.0f} s; contact-sensor profiles at forehead, cheek and below the chin.</p>"
               + _img(out / "dome_sheet.png", "dome contact sheet", out))

    with _stage(report, console, "renders"):
        cam = default_camera(subject, cfg.render_size)
        key = light_from_text("250,200,650")
        ren = Renderer(subject, _render_options(subject, cfg.render_size))
        res = ren.render(cam, [key])
        figs = []
        for name in ("radiance", "surface", "subsurface", "brdf"):
            p = out / f"render_{name}.png"
            write_png(p, getattr(res, name), exposure=2.0 if name != "surface" else 6.0)
            figs.append(_img(p, {"radiance": "full model", "surface": "surface only (x3)",
                                 "subsurface": "subsurface only", "brdf": "BRDF approximation only"}[name], out, 330))
        obj = HEAD_DIR / "LeePerrySmith_converted.obj"
        if not obj.is_file():
            raise MissingFileError(obj, "the real head scan of ../shared/refdata is missing")
        head_mesh = read_mesh(obj, scale=HEAD_SCALE_MM)
    report.add("Renders of the ground truth (Figure 12 components)", "".join(figs))

    with _stage(report, console, "hero pictures"):
        hero = hero_pictures(out, HEAD_DIR, head_scale_mm=HEAD_SCALE_MM, basis=basis, config=cfg.hero,
                             world=cfg.world, world_surface=cfg.world_surface, key_light=key)
    report.sections.insert(0, ("A real head with 2048² skin maps", hero_html(hero, out, cfg.hero)))

    with _stage(report, console, "fit"):
        res, recs, hold, cap, truth, models = fit_and_evaluate(
            out / "capture", basis, out / "fit", n_nmf=cfg.n_nmf, extra_ks=cfg.figure7_ks, seed=cfg.seed,
            nmf_ks=cfg.nmf_ks, extra_data_iters=cfg.figure7_data_iters, best=cfg.best,
            best_surface_fresnel=cfg.best_surface_fresnel)
        rec = recs["the paper's model"]
        rows = compared_rows(recs)
        _print_recovery(console, "recovery: synthetic subject", rows)
        plot_error_curve(res.curve, out / "nmf_curve.png", chosen_k=cfg.n_nmf)
        show = [hold.light_pairs[0], hold.light_pairs[len(hold.light_pairs) // 2], hold.camera_pairs[1]]
        figure11(cap, res.model, show, out / "figure11.png",
                 title="Figure 11: photographs (held-out lights / camera) and renders of the fitted model "
                       "(the paper's)")
        best_label = list(models)[1] if len(models) > 1 else None
        if best_label:
            figure11(cap, models[best_label], show, out / "figure11_faceskin.png",
                     title=f"Figure 11 again: {best_label}")
        c0, l0 = hold.camera_pairs[2]
        figure_components(res.model, cap.rig.cameras[c0], cap.rig.lights[l0], out / "figure12.png",
                          title="Figure 12: components of the fitted model (held-out camera)")
        # the main model's figures are the recovery table's; the other k share its albedo and normal maps
        # (refined against the main model's surface term) and differ only in the surface term
        k_errors = {k: (rec["relight_lights"], rec["relight_camera"]) if m is res.model else
                    (relighting_error(m, cap, hold.light_pairs)["rmse_rel"],
                     relighting_error(m, cap, hold.camera_pairs)["rmse_rel"]) for k, m in res.models_by_k.items()}
        figure7(res.models_by_k, cap.rig.cameras[c0], cap.rig.lights[l0], out / "figure7.png",
                title=f"Figure 7: the fitted model with {_and_list(sorted(res.models_by_k))} NMF basis BRDFs "
                      "(relit: held-out lights / held-out camera)", errors=k_errors)
        figure_maps(res.model, truth, out / "maps.png", title="fitted maps and ground truth")
    with _stage(report, console, "gap by component"):
        gap_pairs = hold.light_pairs[::GAP_STRIDE] + hold.camera_pairs[::GAP_STRIDE]
        gaps = {label: gap_by_component(m, truth, cap, gap_pairs) for label, m in models.items()}
        gap_rows = [(variant, *(f"{100 * g[variant]:.2f} %" for g in gaps.values())) for variant in
                    next(iter(gaps.values()))]
        t = Table(title=f"relighting error by component ({len(gap_pairs)} held-out pairs, every "
                        f"{GAP_STRIDE}th): maps swapped between the fit and the ground truth")
        for col in ("variant", *gaps):
            t.add_column(col)
        for r in gap_rows:
            t.add_row(*r)
        console.print(t)
    warn = "".join(f"<li>{html.escape(w)}</li>" for w in res.warnings)
    timing = timing_summary(res.timings)
    report.add("Fit of the virtual capture (held-out lights and camera)",
               f"<p>Fitted from {len(hold.train_cameras)} cameras x {len(hold.train_lights)} lights; held out: "
               f"lights {list(hold.lights)} and camera {hold.camera}. Model bundle <code>fit/</code>, "
               f"{res.model.basis.n_basis} NMF basis BRDFs, in the paper's order: the full {basis.n_basis}-BRDF "
               f"basis fitted on {res.counts['nmf_sample']} random lumitexels (the NMF sample), its NMF, then the "
               f"{res.model.basis.n_basis} NMF BRDFs fitted everywhere. Stages: {html.escape(timing)}. "
               f"Of {res.texels.shape[0]} lumitexels, {res.counts['badly_conditioned']} were badly conditioned "
               f"(too few samples or an ill-conditioned system) and "
               f"{res.counts['unphysical_nmf']} NMF surface terms broke the energy bound: all filled by "
               "push-pull from their neighbours (in the normal map: the scan's own normal).</p>"
               + (f"<p>Warnings:</p><ul>{warn}</ul>" if warn else "")
               + "<h3>Recovery against the ground truth</h3>" + _recovery_html(rows)
               + f"<h3>Relighting error by component ({len(gap_pairs)} of the held-out pairs)</h3>"
               + _gap_html(gap_rows, list(gaps))
               + _img(out / "figure11.png", "Figure 11", out)
               + (_img(out / "figure11_faceskin.png", "Figure 11, faceskin's option", out) if best_label else "")
               + _img(out / "figure12.png", "Figure 12", out)
               + _img(out / "figure7.png", "Figure 7 (the models share the main model's albedo and normal maps: "
                      "only the surface term differs)", out)
               + _img(out / "nmf_curve.png", "Figure 15: NMF reconstruction error against k", out, 520)
               + _img(out / "maps.png", "fitted maps", out))

    with _stage(report, console, "head scan: capture + fit"):
        hrig = make_dome(cfg.head_lights, cfg.head_cameras, cfg.head_size)
        head_small = make_subject(Traits(age=45, gender="male", skin_type="asian", condition="normal"),
                                  seed=cfg.seed + 1, size=cfg.head_size, mesh=head_mesh, basis=basis,
                                  color_map=read_color_map(HEAD_DIR / "Map-COL.jpg"), subsurface=cfg.world,
                                  surface=cfg.world_surface)
        virtual_capture(head_small, hrig, out / "head_capture", sites=sensor_sites(head_small), seed=cfg.seed + 1,
                        half=True)
        hres, hrecs, hhold, hcap, htruth, _ = fit_and_evaluate(
            out / "head_capture", basis, out / "head_fit", n_nmf=cfg.n_nmf, seed=cfg.seed, curve=False,
            best=cfg.best, best_surface_fresnel=cfg.best_surface_fresnel)
        hrows = compared_rows(hrecs)
        _print_recovery(console, "recovery: real head scan", hrows)
        figure11(hcap, hres.model, [hhold.light_pairs[0], hhold.camera_pairs[1]], out / "head_figure11.png",
                 title="head scan: photographs and renders of the fitted model")
    report.add("Fit of a capture of the real head scan",
               f"<p>{cfg.head_cameras} cameras x {cfg.head_lights} lights at {cfg.head_size}<sup>2</sup>, "
               "the same held-out protocol.</p>" + _recovery_html(hrows)
               + _img(out / "head_figure11.png", "head scan, Figure 11", out))

    with _stage(report, console, "population: build + analysis"):
        pop_html = population_section(out, cfg.population, seed=cfg.seed)
    report.add("A small population and its analysis (§10)", pop_html)

    report.timings["total"] = time.perf_counter() - t_start
    path = report.write()
    console.print(f"[bold green]report:[/] {path}")
    return path
