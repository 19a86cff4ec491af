"""``faceskin fit CAPTURE OUT``: fit a SkinModel to a capture bundle (PAPER.md §2-5, :mod:`faceskin.fit.pipeline`)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from faceskin.errors import InputError


def fit(
    capture: Path = typer.Argument(..., help="Capture bundle (virtual or real)."),
    out: Path = typer.Argument(..., help="Model bundle directory to write."),
    size: int = typer.Option(1024, "--size", help="Map resolution (2048: the paper's)."),
    k: int = typer.Option(4, "--k", help="NMF bases (0: choose from the error curve)."),
    space: str = typer.Option("cube-root", "--space", help="cube-root (the paper) | linear"),
    basis: Path | None = typer.Option(None, "--basis", help="Directory of MERL .binary files instead of the default basis."),
    curve_png: Path | None = typer.Option(None, "--curve", help="Write the NMF error-vs-k curve (Figure 15) here."),
    full_basis: str = typer.Option(
        "sample", "--full-basis",
        help="sample: the 59-BRDF basis on the NMF sample only, the k NMF BRDFs everywhere (the paper's order); "
             "everywhere: the full basis on every lumitexel too (slower)."),
    nmf_points: int = typer.Option(5000, "--nmf-points", help="Lumitexels of the NMF sample (the paper: 5,000)."),
    memory_gb: float = typer.Option(
        2.0, "--memory", metavar="GB",
        help="A lumitexel store estimated larger than this is kept on disk (next to OUT, or in --work-dir)."),
    work_dir: Path | None = typer.Option(None, "--work-dir", help="Folder for an on-disk lumitexel store "
                                                                   "(default: OUT's folder); removed afterwards."),
    subsurface: str = typer.Option("dipole", "--subsurface",
                                   help="Subsurface model fitted: dipole (the paper's) | pbd | transport"),
    weighting: str = typer.Option("paper", "--weighting",
                                  help="Directional weighting: paper (Ft Ft / pi) | normalized (pbrt's) | "
                                       "angular (transport's incidence gain and exit shape)"),
    surface: str = typer.Option("fr-fs", "--surface",
                                help="Surface term: fr-fs (the paper's Fr(n.wi) fs) | fs (the basis lobes' own "
                                     "Fresnel only; faceskin's option)"),
    scheduler: str | None = typer.Option(
        None, "--scheduler", metavar="ADDRESS",
        help="Run the per-tile fits on a Dask scheduler (tcp://host:8786), or on local worker processes "
             "('processes' or 'processes:N'). Default: this process."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it is an existing model bundle (never "
                                                                "anything else)."),
    strict: bool = typer.Option(False, "--strict", help="Treat the fit's warnings about the input (missing images, "
                                                          "saturated or NaN pixels, ...) as an error: write nothing."),
) -> None:
    """Lumitexels -> normals -> albedo -> NNLS -> NMF -> translucency -> baked maps.

    With ``--scheduler`` the per-tile NNLS fits run on Dask workers (same
    environment on every worker); the result is bit-identical to the
    single-process fit. A bad address stops before anything is read.
    """
    from faceskin.fit.basis import plot_error_curve
    from faceskin.fit.distributed import TilePool
    from faceskin.fit.input_report import check_rig_matches_images
    from faceskin.fit.pipeline import FitOptions, fit_capture
    from faceskin.io.basis_cache import cached_default_basis
    from faceskin.io.capture_bundle import read_capture
    from faceskin.io.merl import load_basis
    from faceskin.io.model_bundle import write_model

    from faceskin.cli.outputs import check_output
    from faceskin.io.model_bundle import MODEL_MANIFEST

    check_output(out, manifest=MODEL_MANIFEST, overwrite=overwrite, inputs=(capture, basis))
    if not 4 <= size <= 16384:
        raise InputError(f"--size must be in 4..16384 (map texels a side), got {size}")
    if k < 0:
        raise InputError(f"--k must be >= 0 (0: choose from the error curve), got {k}")
    if nmf_points < 1:
        raise InputError(f"--nmf-points must be >= 1, got {nmf_points}")
    if not memory_gb > 0:
        raise InputError(f"--memory must be > 0 GB, got {memory_gb}")
    if surface not in ("fr-fs", "fs"):
        raise InputError(f"--surface must be fr-fs or fs, got {surface!r}")
    opts = FitOptions(size=size, n_nmf=k or None, space=space, full_basis=full_basis, nmf_points=nmf_points,
                      memory_limit_bytes=int(memory_gb * 1e9), subsurface=subsurface, weighting=weighting,
                      surface_fresnel=surface == "fr-fs")
    with TilePool(scheduler) as pool:  # connect first: a bad address fails fast
        cap = read_capture(capture)
        check_rig_matches_images(cap.rig, cap.images, capture)
        b = load_basis(basis) if basis is not None else cached_default_basis()
        if k > b.n_basis:
            raise InputError(f"--k {k}: the basis has only {b.n_basis} BRDFs (k NMF bases need k <= {b.n_basis})")
        res = fit_capture(cap, b, opts, scheduler=pool,
                          work_dir=work_dir if work_dir is not None else Path(out).resolve().parent)
    for line in res.warnings:
        typer.echo(f"warning: {line}", err=True)
    if strict and res.warnings:
        raise InputError(f"{capture}: --strict: {len(res.warnings)} warning(s) about the input, the first: "
                         f"{res.warnings[0]}; nothing written to {out}")
    write_model(out, res.model, overwrite=overwrite)
    if curve_png is not None and res.curve is not None:
        plot_error_curve(res.curve, curve_png, chosen_k=res.model.basis.n_basis)
    Console().print(f"wrote {out}: k={res.model.basis.n_basis}, median relative residual "
                    f"{res.residual_full:.3f} (full basis) / {res.residual_nmf:.3f} (NMF) on the NMF sample; "
                    f"{res.counts.get('badly_conditioned', 0)} badly conditioned lumitexels filled")
