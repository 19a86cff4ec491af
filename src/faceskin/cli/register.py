"""``faceskin register MODEL OUT --landmarks L.json``: a model bundle made on a scan, brought into the ICT atlas.

The paper's registration into a common uv space (20 feature points and a
thin-plate RBF warp, PAPER.md §7): :func:`faceskin.synth.ict_register.register_model`.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console


def register(
    model: Path = typer.Argument(..., help="SkinModel bundle made on a scan with its own uvs."),
    out: Path = typer.Argument(..., help="Model bundle directory to write (ICT topology, ICT atlas uvs)."),
    landmarks: Path = typer.Option(..., "--landmarks",
                                   help='JSON {"points": {name: vertex index or [x, y, z] mm}} with the 20 names of '
                                        "faceskin.synth.ict_register.FEATURE_POINTS."),
    modes: int = typer.Option(40, "--modes", help="ICT identity modes fitted to the points before the warp (0: similarity only)."),
    smoothing: float = typer.Option(1e4, "--smoothing", help="Thin-plate smoothing, scipy RBFInterpolator units (0: exact at the points)."),
    sigma: float = typer.Option(1.0, "--sigma", help="mm; landmark noise of the identity weights' Gaussian prior."),
    refine: int = typer.Option(0, "--refine", help="ICP iterations of the identity fit against the whole scan (0: the paper's way)."),
    max_distance: float = typer.Option(10.0, "--max-distance", help="mm; texels farther from the scan are outside the chart."),
    size: int | None = typer.Option(None, "--size", help="Side of the output maps (default: the model's)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it is an existing model bundle (never "
                                                                "anything else)."),
) -> None:
    """Register a model bundle made on a scan into faceskin's common uv space (the ICT atlas)."""
    from faceskin.cli.outputs import check_output
    from faceskin.errors import InputError
    from faceskin.io.model_bundle import MODEL_MANIFEST, read_model, write_model
    from faceskin.synth.ict_register import read_feature_points, register_model

    for name, value, ok, want in (("--modes", modes, modes >= 0, ">= 0"), ("--refine", refine, refine >= 0, ">= 0"),
                                  ("--sigma", sigma, sigma > 0, "> 0 mm"),
                                  ("--smoothing", smoothing, smoothing >= 0, ">= 0"),
                                  ("--max-distance", max_distance, max_distance > 0, "> 0 mm"),
                                  ("--size", size, size is None or 4 <= size <= 16384, "in 4..16384")):
        if not ok:  # NaN compares false: refused too
            raise InputError(f"{name} must be {want}, got {value}")
    check_output(out, manifest=MODEL_MANIFEST, overwrite=overwrite, inputs=(model, landmarks))
    skin = read_model(model)
    points = read_feature_points(landmarks, skin.mesh)
    registered, report = register_model(skin, points, n_modes=modes, sigma_mm=sigma, smoothing=smoothing, refine_iterations=refine,
                                        max_distance_mm=max_distance, size=size, source=str(landmarks))
    write_model(out, registered, overwrite=overwrite)
    d = report.as_dict()
    Console().print(f"wrote {out}: residuals at the 20 points {d['rms_fit_residual_mm']:.2f} mm after the identity fit, "
                    f"{d['rms_projected_residual_mm']:.2f} mm after warp and projection; RMS projection "
                    f"{d['rms_projection_mm']:.2f} mm; face island {100 * d['face_coverage']:.1f} % covered, "
                    f"atlas {100 * d['atlas_coverage']:.1f} %")
