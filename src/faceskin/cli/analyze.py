"""``faceskin analyze DB OUT``: the population analysis of a face database (PAPER.md §7, Weyrich et al. 2006 §10)."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console


def analyze(
    db: Path = typer.Argument(..., help="Face database (a folder with database.json)."),
    out: Path = typer.Argument(..., help="Folder for analysis.json, histograms.npz, figures and report.html."),
    compare: Path | None = typer.Option(None, "--compare", help="A second database, analysed the same way and "
                                                                 "compared side by side (e.g. fitted vs ground truth)."),
    points: int | None = typer.Option(None, "--points", help="Random skin texels per face for the BRDF analysis "
                                                             "(default: 5,000 for one identity under several "
                                                             "conditions, else 2,000 -- the paper's)."),
    height: int = typer.Option(7, "--height", help="Steerable pyramid levels (7: the paper's; smaller maps get "
                                                   "the largest that fits)."),
    face: str | None = typer.Option(None, "--face", help="Face of the one-face NMF curve (default: the first)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the texel samples and the NMF / PCA."),
) -> None:
    """BRDF space (average BRDFs, NMF curves), albedo histograms (colour space, steerable pyramid, PCA,
    nearest-centroid skin type) and translucency statistics (Table 2) of a database."""
    from faceskin.analysis.report import ANALYSIS_MANIFEST, write_analysis
    from faceskin.cli.outputs import check_output
    from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database
    from faceskin.io.database import open_database

    # OUT may lie inside DB (DB/analysis, where `faceskin edit` looks) and may hold an earlier analysis, which
    # it refreshes (derived data); never the database itself, a folder holding it, or a folder of anything else
    check_output(out, manifest=ANALYSIS_MANIFEST, overwrite=True, inputs=(db, compare), inside_ok=True)
    open_database(db)
    if compare is not None:
        open_database(compare)  # a bad second path fails before the first analysis runs
    opts = AnalysisOptions(points_per_face=points, seed=seed, height=height, one_face=face)
    result = analyze_database(db, opts)
    other = analyze_database(compare, AnalysisOptions(points_per_face=points, seed=seed, height=height)) \
        if compare is not None else None
    doc = write_analysis(out, result, other)
    t2 = doc["translucency"]["table2"]
    cls = doc["albedo"].get("classification")
    curves = ", ".join(f"{k}: k={c['level_off_k']}" for k, c in doc["brdf"]["nmf_curves"].items())
    Console().print(f"wrote {out}: {doc['meta']['n_faces']} faces; NMF levels off at {curves}; "
                    + (f"Fitzpatrick group leave-one-out accuracy {cls['accuracy']:.2f}; " if cls else "")
                    + "cheek sigma_tr mean " + ", ".join(f"{v:.3f}" if v is not None else "-"
                                                         for v in t2["cheek"]["mean"]) + " mm^-1")
