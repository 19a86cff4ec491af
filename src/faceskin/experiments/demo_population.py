"""The demo's population: a few faces built through the dome and fitted, analysed beside their ground truth.

The paper's §10 analyses a database of faces (PAPER.md §7). The demo builds a
small one the way a lab with a dome would (:func:`faceskin.experiments.faces.build_faces`,
``via="capture"``: each face a synthetic ICT subject of the honest world,
photographed by a small virtual dome and fitted with faceskin's options),
the same faces' ground truth beside them (``FaceBuildOptions.truth_db``: the
bundles a ``via="ground-truth"`` build makes, each subject made once), and
analyses both (:func:`faceskin.experiments.population_analysis.analyze_database`,
:func:`faceskin.analysis.report.write_analysis` with the ground truth as the
comparison): how much of each statistic survives measurement. The full
analyses (87 faces of dataset B, the inclusive dataset) are documented
commands (README, "A population and its analysis").
"""

from __future__ import annotations

import html
from dataclasses import dataclass, replace
from pathlib import Path

from faceskin.analysis.albedo_stats import fitzpatrick_group
from faceskin.analysis.report import write_analysis
from faceskin.errors import InputError
from faceskin.experiments.faces import FaceBuildOptions, build_faces
from faceskin.experiments.population import dataset_specs
from faceskin.experiments.edit_figure import edit_progression_figure
from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database
from faceskin.io.database import open_database

__all__ = ["PopulationDemo", "population_section", "progression_traits"]


@dataclass(frozen=True)
class PopulationDemo:
    """The demo population's size: faces of the inclusive dataset and their small dome.

    ``subject_size`` is the fit's (``fit_size``): the ground truth compared at the fitted maps'
    resolution, and a 128^2 photograph of the face resolves no finer map. ``nmf_points``: each
    fit's NMF sample (the full-basis NNLS and the basis refit run on it; the paper: 5,000), a
    little above the ``points_per_face`` the analysis draws from it (its trusted lumitexels).
    """

    dataset: str = "inclusive"
    n_faces: int = 6          # one per Fitzpatrick type
    subject_size: int = 128
    image_size: int = 128
    n_lights: int = 40
    n_cameras: int = 8
    fit_size: int = 128
    points_per_face: int = 1000
    nmf_points: int = 1200
    figure19_size: int = 256

    def __post_init__(self):
        if self.nmf_points < self.points_per_face:
            raise InputError(f"PopulationDemo.nmf_points ({self.nmf_points}) must be >= points_per_face "
                             f"({self.points_per_face}): the analysis draws its points from each fit's NMF sample")

    @classmethod
    def quick(cls) -> PopulationDemo:
        return cls(n_faces=3, subject_size=128, image_size=96, n_lights=24, n_cameras=6, fit_size=96,
                   points_per_face=500, figure19_size=128)


def population_section(out: Path, cfg: PopulationDemo, *, seed: int = 0, progress: bool = True) -> str:
    """Build the two databases under ``out/population``, analyse them into ``out/analysis``; the report's HTML."""
    out = Path(out)
    specs = dataset_specs(cfg.dataset, cfg.n_faces, seed=seed)
    cap = FaceBuildOptions(subject_size=cfg.subject_size, image_size=cfg.image_size, n_lights=cfg.n_lights,
                           n_cameras=cfg.n_cameras, fit_size=min(cfg.fit_size, cfg.subject_size),
                           nmf_points=cfg.nmf_points)
    fitted_db, truth_db = out / "population" / "fitted", out / "population" / "truth"
    build_faces(specs, fitted_db, replace(cap, truth_db=str(truth_db)), progress=progress)  # the truth kept
    opts = AnalysisOptions(points_per_face=cfg.points_per_face, seed=seed, progress=progress)
    fitted = analyze_database(fitted_db, opts)
    truth = analyze_database(truth_db, opts)
    doc = write_analysis(out / "analysis", fitted, truth)
    html_text = _html(out, doc, specs, cfg)
    if fitted.traits is not None:
        names = progression_traits(fitted.traits.names, specs[0].traits)
        if names:
            source = open_database(fitted_db).read_face(specs[0].face_id)
            edit_progression_figure(source, fitted.traits, names, out / "figure19.png", size=cfg.figure19_size,
                                    seed=seed)
            html_text += (f"<p>Figure 19: {html.escape(specs[0].face_id)} edited towards "
                          f"{html.escape(', '.join(names))} at 0, 1/3, 2/3 and 1 (the trait vectors of the fitted "
                          "database; albedo by histogram matching, surface BRDF, translucency), one light.</p>"
                          '<figure><img src="figure19.png" width="880"></figure>')
    return html_text


def progression_traits(names, source) -> list[str]:
    """Two traits to edit the demo's first face towards: another Fitzpatrick group, and makeup (or a condition)."""
    own = f"types-{fitzpatrick_group(source.fitzpatrick)}"
    groups = [n for n in names if n.startswith("types-") and n != own]
    conditions = [n for n in ("makeup", "lotion", "sweat", "powder") if n in names and n != source.condition]
    return (groups[-1:] + conditions[:1])[:2]


def _html(out: Path, doc: dict, specs, cfg: PopulationDemo) -> str:
    faces = ", ".join(f"{s.face_id} ({s.traits.skin_type}, {s.traits.gender}, {s.traits.age}, "
                      f"{s.traits.condition})" for s in specs)
    parts = [f"<p>{len(specs)} faces of the {cfg.dataset} dataset ({html.escape(faces)}): ICT identities of the "
             f"honest world, each photographed by a {cfg.n_cameras} x {cfg.n_lights} dome at "
             f"{cfg.image_size}<sup>2</sup> and fitted at {cfg.fit_size}<sup>2</sup> with faceskin's options "
             f"(<code>population/fitted</code>), and the same faces as their ground truth "
             f"(<code>population/truth</code>, {cfg.subject_size}<sup>2</sup> maps). The full analysis: "
             f"<a href=\"analysis/report.html\">analysis/report.html</a>, <code>analysis/analysis.json</code>.</p>"]
    t2 = doc.get("compare", {}).get("table2", {})
    rows = [f"<tr><td>{html.escape(site)}</td>" + "".join(
        "<td>-</td>" if d is None else f"<td>{100 * d:+.2f} %</td>" for d in v["mean_rel_diff"]) + "</tr>"
        for site, v in t2.items()]
    if rows:
        parts.append("<p>Table 2's means, the ground truth against the fitted models (relative difference "
                     "(truth - fitted) / fitted of the mean sigma_tr, R / G / B):</p><table><tr><th>site</th>"
                     "<th>R</th><th>G</th><th>B</th></tr>" + "".join(rows) + "</table>")
    curves = doc.get("brdf", {}).get("nmf_curves", {})
    if curves:
        parts.append("<p>NMF level-off k (fitted): " + ", ".join(
            f"{html.escape(k)}: {c['level_off_k']}" for k, c in curves.items()) + "</p>")
    cls = doc.get("albedo", {}).get("classification")
    if cls:
        parts.append(f"<p>Nearest-centroid Fitzpatrick group, leave-one-out (fitted): {cls['accuracy']:.2f} over "
                     f"{cls['n_faces']} faces (a tiny population: one or two faces a group).</p>")
    for name, file in doc.get("figures", {}).items():
        parts.append(f'<figure><img src="analysis/{html.escape(file)}" width="440">'
                     f"<figcaption>{html.escape(name)}</figcaption></figure>")
    return "".join(parts)
