"""``faceskin population build DB``: a database of faces, the paper's datasets or faceskin's inclusive one."""

from __future__ import annotations

from pathlib import Path

import typer

app = typer.Typer(help="Populations of faces (databases of model bundles, PAPER.md §7).", no_args_is_help=True)


@app.command("build")
def build(
    db: Path = typer.Argument(..., help="Database folder (created; an existing one is resumed)."),
    dataset: str = typer.Option("B", "--dataset", help="A (one man, seven conditions), B (Table 1's 87 faces) "
                                                       "or inclusive (Fitzpatrick I-VI, both genders, 13-80)."),
    faces: int | None = typer.Option(None, "--faces", help="How many faces (B: a stratified subset; "
                                                           "default: the whole dataset, inclusive 42)."),
    size: int = typer.Option(1024, "--size", help="Map resolution of the faces' ground truth."),
    via: str = typer.Option("ground-truth", "--via",
                            help="ground-truth (the synthetic models as they are) or capture (each face "
                                 "photographed in the virtual dome and fitted)."),
    image_size: int = typer.Option(256, "--image-size", help="With --via capture: the dome's image size."),
    lights: int = typer.Option(150, "--lights", help="With --via capture: the dome's lights."),
    cameras: int = typer.Option(16, "--cameras", help="With --via capture: the dome's cameras."),
    fit_size: int = typer.Option(256, "--fit-size", help="With --via capture: the fitted maps' resolution."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", metavar="ADDRESS",
        help="Build faces on a Dask scheduler (tcp://host:8786) or local processes ('processes[:N]'). "
             "Default: this process. The same seed gives the same database anywhere."),
    seed: int = typer.Option(0, "--seed", help="The build's seed (each face's seed derives from it)."),
) -> None:
    """Build (or resume) a database of faces; finished faces are skipped."""
    from faceskin.cli.outputs import check_creatable
    from faceskin.experiments.faces import FaceBuildOptions
    from faceskin.experiments.population import build_population

    check_creatable(db)  # a folder that cannot be made or written fails now, not after the first face

    opts = FaceBuildOptions(subject_size=size, image_size=image_size, n_lights=lights, n_cameras=cameras,
                            fit_size=min(fit_size, size), via=via)
    records = build_population(db, dataset, n_faces=faces, options=opts, seed=seed, scheduler=scheduler)
    done = sum(not r.resumed for r in records)
    typer.echo(f"database {db}: {len(records)} faces of dataset {dataset} ({done} built, "
               f"{len(records) - done} already there), via {via}")
