"""The demo: the whole chain on the embedded default, gathered in ``out/report.html``.

Stages (each shows progress and is timed in the report):

1. the default 59-BRDF basis, written as MERL files, and its contact sheet;
2. a synthetic subject (procedural face, ground-truth maps from traits);
3. the virtual dome capture (16 cameras x 150 lights, HDR, contact sensor);
4. a dome contact sheet (every camera under one light, one camera under many);
5. renders of the ground truth: hierarchical subsurface, component images
   (surface / subsurface / BRDF approximation, the paper's Figure 12), and the
   real head scan of ``../shared/refdata/heads/leeperrysmith`` with a
   different subject's traits.

``quick=True`` makes a smaller capture (8 cameras x 40 lights at 256^2).
"""

from __future__ import annotations

import html
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rich.console import Console

from faceskin.errors import MissingFileError

HEAD_DIR = Path(__file__).resolve().parents[2] / ".." / "shared" / "refdata" / "heads" / "leeperrysmith"
HEAD_SCALE_MM = 53.0  # the scan's units are about 53 mm (chin to crown ~4.3 units)


@dataclass
class DemoConfig:
    n_lights: int = 150
    n_cameras: int = 16
    image_size: int = 512
    map_size: int = 512
    render_size: int = 1024
    seed: int = 0

    @classmethod
    def quick(cls) -> DemoConfig:
        return cls(n_lights=40, n_cameras=8, image_size=256, map_size=256, render_size=512)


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

    from faceskin.io.capture_bundle import read_capture
    from faceskin.io.png import srgb_encode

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


def run_demo(out: Path, *, quick: bool = False, config: DemoConfig | None = None) -> Path:
    """Run the demo into ``out``; returns the report's path."""
    from faceskin.analysis.basis_plot import plot_basis_sheet
    from faceskin.cli.render import default_camera, parse_light
    from faceskin.io.merl import write_basis_merl
    from faceskin.io.mesh import read_mesh
    from faceskin.io.model_bundle import write_model
    from faceskin.io.png import write_png
    from faceskin.model.library import default_basis
    from faceskin.render.renderer import Renderer, RenderOptions
    from faceskin.rig.dome import make_dome
    from faceskin.synth.dome import virtual_capture
    from faceskin.synth.subject import make_subject, read_color_map, sensor_sites
    from faceskin.synth.traits import Traits

    cfg = config or (DemoConfig.quick() if quick else DemoConfig())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    console = Console()
    report = Report(out)
    t_start = time.perf_counter()

    with _stage(report, console, "basis"):
        basis = default_basis()
        write_basis_merl(basis, out / "basis")
        plot_basis_sheet(basis, out / "basis.png")
    report.add("The default BRDF basis",
               f"<p>{basis.n_basis} monochrome dielectric BRDFs in the MERL layout, written to <code>basis/</code> "
               "as MERL <code>.binary</code> files; each on a lit sphere under two light directions.</p>"
               + _img(out / "basis.png", "basis contact sheet", out))

    traits = Traits(age=31, gender="male", skin_type="caucasian", condition="normal")
    with _stage(report, console, "subject"):
        subject = make_subject(traits, seed=cfg.seed, size=cfg.map_size, basis=basis)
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
        key = parse_light("250,200,650")
        ren = Renderer(subject, RenderOptions(subsurface="hierarchical", spp=4))
        res = ren.render(cam, [key])
        figs = []
        for name in ("radiance", "surface", "subsurface", "brdf"):
            p = out / f"render_{name}.png"
            write_png(p, getattr(res, name), exposure=2.0 if name != "surface" else 6.0)
            figs.append(_img(p, {"radiance": "full model", "surface": "surface only (x3)",
                                 "subsurface": "subsurface only", "brdf": "BRDF approximation only"}[name], out, 330))
        head_html = ""
        obj = HEAD_DIR / "LeePerrySmith_converted.obj"
        if obj.is_file():
            head_mesh = read_mesh(obj, scale=HEAD_SCALE_MM)
            head = make_subject(Traits(age=45, gender="male", skin_type="asian", condition="normal"),
                                seed=cfg.seed + 1, size=cfg.map_size, mesh=head_mesh, basis=basis,
                                color_map=read_color_map(HEAD_DIR / "Map-COL.jpg"))
            hcam = default_camera(head, cfg.render_size)
            hres = Renderer(head, RenderOptions(subsurface="hierarchical", spp=4)).render(hcam, [key])
            write_png(out / "head_render.png", hres.radiance, exposure=2.0)
            head_html = _img(out / "head_render.png", "real head scan (Lee Perry-Smith), another subject's traits",
                             out, 330)
        else:
            raise MissingFileError(obj, "the real head scan of ../shared/refdata is missing")
    report.add("Renders of the ground truth (Figure 12 components)", "".join(figs) + head_html)

    report.timings["total"] = time.perf_counter() - t_start
    path = report.write()
    console.print(f"[bold green]report:[/] {path}")
    return path
