"""``faceskin info PATH``: summarise a model bundle, a capture bundle or a MERL file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from faceskin.errors import FileFormatError, MissingFileError


def info(path: Path = typer.Argument(..., help="A SkinModel bundle, a CaptureBundle or a MERL .binary file.")) -> None:
    """Summarise a model bundle, a capture bundle or a MERL file."""
    console = Console()
    if not path.exists():
        raise MissingFileError(path, "no such file or directory")
    if path.is_dir() and (path / "model.json").is_file():
        from faceskin.io.model_bundle import read_model

        model = read_model(path)  # the basis too (0.4 s for 59 BRDFs): NaN or negative tables are an error here as in render
        table = Table(title=f"SkinModel bundle {path}")
        table.add_column("item")
        table.add_column("value")
        table.add_row("mesh", f"{model.mesh.n_vertices} vertices, {model.mesh.n_faces} faces")
        table.add_row("maps", f"{model.albedo.shape[1]}x{model.albedo.shape[0]}")
        table.add_row("fit space", model.fit_space)
        table.add_row("subsurface", f"{model.subsurface}, {model.weighting} weighting, eta {model.eta:g}")
        table.add_row("surface term", "Fr(eta, n.wi) fs (the paper's)" if model.surface_fresnel
                      else "fs (the basis BRDFs' own Fresnel)")
        table.add_row("basis", f"{model.basis.n_basis} BRDFs: {', '.join(model.basis.names[:6])}{' ...' if model.basis.n_basis > 6 else ''}")
        console.print(table)
        params = Table(title="parameters (SkinModel.parameters())")
        for col in ("name", "units", "range", "fitted", "edited", "value (mean per channel)"):
            params.add_column(col)
        for p in model.parameters():
            value = np.asarray(getattr(model, p.attribute), dtype=np.float64)
            if p.kind == "scalar":
                shown = f"{float(value):.4g}"
            elif len(p.channels) <= 3:
                shown = ", ".join(f"{v:.4g}" for v in value.reshape(-1, len(p.channels)).mean(axis=0))
            else:
                shown = f"{len(p.channels)} channels, sum {value.sum(axis=2).mean():.4g}"
            params.add_row(p.name, p.units, p.interval, "yes" if p.fittable else "no", "yes" if p.editable else "no",
                           shown)
        console.print(params)
        return
    if path.is_dir() and (path / "rig.json").is_file():
        from faceskin.io.capture_bundle import read_capture

        cap = read_capture(path)
        cap.images.check_sizes()  # every image's header: a 0-byte or truncated image is an error, not "present"
        table = Table(title=f"CaptureBundle {path}")
        table.add_column("item")
        table.add_column("value")
        table.add_row("cameras", str(len(cap.rig.cameras)))
        table.add_row("lights", str(len(cap.rig.lights)))
        n_expected = len(cap.rig.cameras) * len(cap.rig.lights)
        table.add_row("images", f"{len(cap.images)} of {n_expected} present (headers read)")
        if cap.rig.cameras:
            c = cap.rig.cameras[0]
            table.add_row("image size", f"{c.width}x{c.height}")
        table.add_row("mesh", f"{cap.mesh.n_vertices} vertices, {cap.mesh.n_faces} faces")
        table.add_row("sensor profiles", ", ".join(p.location for p in cap.sensor) or "none")
        table.add_row("ground truth", str(cap.ground_truth_path) if cap.ground_truth_path else "none")
        console.print(table)
        return
    if path.is_file():
        from faceskin.io.merl import read_merl

        rgb = read_merl(path)
        valid = rgb >= 0
        table = Table(title=f"MERL BRDF {path}")
        table.add_column("channel")
        table.add_column("valid samples")
        table.add_column("max (1/sr)")
        table.add_column("median (1/sr)")
        for c, name in enumerate("RGB"):
            v = rgb[valid[:, c], c]
            table.add_row(name, f"{v.size}", f"{v.max():.4g}" if v.size else "-", f"{float(np.median(v)):.4g}" if v.size else "-")
        console.print(table)
        return
    raise FileFormatError(path, "not a model bundle (model.json), a capture bundle (rig.json) or a MERL file")

