"""``faceskin edit MODEL OUT --db DB --trait NAME=W ...``: edit a face by a database's traits (PAPER.md §8, §11).

The trait vectors come from the database's analysis, cached in
``DB/analysis/traits.npz`` (beside ``analysis.json``; ``faceskin analyze DB
DB/analysis`` writes it): when it is missing, the analysis is run once with
the default options and written there.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console


def _trait_vectors(db: Path):
    from faceskin.analysis.report import DB_TRAITS
    from faceskin.analysis.trait_vectors import read_trait_vectors
    from faceskin.io.database import open_database

    open_database(db)  # a bad path fails first, naming it
    cached = db / DB_TRAITS
    if not cached.is_file():
        from faceskin.analysis.report import write_analysis
        from faceskin.experiments.population_analysis import analyze_database

        Console(stderr=True).print(f"no {cached}: analysing the database once (faceskin analyze {db} {cached.parent})")
        write_analysis(cached.parent, analyze_database(db))
    return read_trait_vectors(cached)


def _weights(items: list[str], names) -> dict:
    from faceskin.analysis.trait_vectors import check_trait_weights
    from faceskin.errors import InputError

    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        try:
            out[name.strip()] = float(value) if sep else 1.0
        except ValueError:
            raise InputError(f"--trait {item!r}: the weight must be a number in [-1, 1]") from None
    return check_trait_weights(out, names)


def edit(
    model_path: Path | None = typer.Argument(None, metavar="MODEL", help="The face to edit (a model bundle)."),
    out: Path | None = typer.Argument(None, help="Where to write the edited model bundle."),
    db: Path = typer.Option(..., "--db", help="The face database whose traits to use."),
    trait: list[str] = typer.Option([], "--trait", help="NAME=W, W in [-1, 1], the |W| summing to at most 1 "
                                                        "(repeatable; --list names them)."),
    region: str = typer.Option("all", "--region", help="all | beard | no-beard: where the edit applies."),
    add: str | None = typer.Option(None, "--add", help="Local features: freckles=N,moles=N,follicles=S "
                                                       "(expected counts; beard strength S in [0, 1])."),
    translucency: str | None = typer.Option(None, "--translucency", help="r,g,b: scale the translucency "
                                                                         "(1/sigma_tr) per channel."),
    seed: int = typer.Option(0, "--seed", help="Seed of the matching noise and the features."),
    list_traits: bool = typer.Option(False, "--list", help="Print the database's trait labels and exit."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it is an existing model bundle (never "
                                                                "anything else)."),
) -> None:
    """Move a face's albedo (histogram matching), surface BRDF and translucency towards traits of a database,
    and add moles, freckles or beard follicles."""
    from faceskin.errors import InputError

    tv = _trait_vectors(db)
    if list_traits:
        Console().print("traits: " + ", ".join(f"{n} ({int(tv.membership[:, j].sum())} faces)"
                                               for j, n in enumerate(tv.names)))
        return
    if model_path is None or out is None:
        raise InputError("faceskin edit needs MODEL and OUT (or --list)")
    from faceskin.edit.apply import EditRequest, edit_face
    from faceskin.edit.features import FeatureSpec, parse_features
    from faceskin.edit.regions import EDIT_REGIONS
    from faceskin.cli.outputs import check_output
    from faceskin.io.model_bundle import MODEL_MANIFEST, read_model, write_model

    check_output(out, manifest=MODEL_MANIFEST, overwrite=overwrite, inputs=(model_path, db))
    if region not in EDIT_REGIONS:
        raise InputError(f"unknown --region {region!r}; regions: {', '.join(EDIT_REGIONS)}")
    weights = _weights(trait, tv.names)
    scale = None
    if translucency is not None:
        try:
            scale = tuple(float(v) for v in translucency.split(","))
        except ValueError:
            raise InputError(f"--translucency {translucency!r}: three positive numbers r,g,b") from None
        if len(scale) != 3 or min(scale) <= 0:
            raise InputError(f"--translucency {translucency!r}: three positive numbers r,g,b")
    features = parse_features(add) if add else FeatureSpec()
    model = read_model(model_path)
    result = edit_face(model, tv, EditRequest(traits=weights, region=region, features=features,
                                              translucency_scale=scale, seed=seed))
    write_model(out, result.model, overwrite=overwrite)
    rep = result.report
    msg = f"wrote {out}: region {region}, {rep['region_texels']} texels"
    if "histogram_distance" in rep:
        d = rep["histogram_distance"]
        msg += f"; histogram distance (max band) {max(d['before']):.2f} -> {max(d['after']):.2f} bins"
    if "features" in rep:
        msg += "; added " + ", ".join(f"{v} {k}" for k, v in rep["features"].items() if k != "changed_normals")
    Console().print(msg)
