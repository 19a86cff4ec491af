"""What ``faceskin analyze`` writes: ``analysis.json``, ``histograms.npz``, PNG figures, ``report.html``.

``analysis.json`` (``format: "faceskin.analysis"``, ``schema_version: 1``)::

    {"faceskin": version, "units": {...},
     "meta": {database, n_faces, map_size, pyramid_height(_requested), n_bands, band_names, n_bins, skin, fill, ...},
     "faces": [{"id", "labels": {condition, gender, age, fitzpatrick, fitzpatrick_group, group}}, ...],
     "brdf": {basis_names, space, points_per_face, averages: {by: {value: [K coefficients]}},
              nmf_curves: {label: {ks, relative_error, level_off_k, n_points}}, level_off_rule, ...},
     "albedo": {color_space: {matrix, mean}, edges: {lo, hi: (n_bands, 3)}, pca: {scores, explained_variance_ratio},
                pca_by_region: {beard|no_beard: {faces, scores, explained_variance_ratio}},
                classification: {accuracy, confusion, ...}, rgb_histograms_by_group: {by: {value: (256, 3)}}},
     "translucency": {table2: {cheek|forehead|neck: {mean, var, std, n_faces}}, table2_by_group, per_face,
                      lowest, highest, ...},
     "traits": {file, n_nmf, traits: {name: {n_with, n_without, nmf_norm, hpca_norm, sigma_tr_skin_diff}}},
     "figures": {name: file}, "compare": {...} (with a second database)}

Non-finite numbers are written as ``null``. ``histograms.npz``: ``face_ids``,
``H_skin``, ``H_beard``, ``H_no_beard`` (``(F, 256, n_bands, 3)`` int64 counts),
``edges`` (``(n_bands, 3, 257)``), ``color_matrix`` (3, 3), ``color_mean`` (3,),
``band_names``, ``pyramid_height``, ``rgb_histograms`` (``(F, 256, 3)``, over
[0, 1]). ``traits.npz``: the trait vectors of §11 and their bases
(:func:`faceskin.analysis.trait_vectors.write_trait_vectors`), summarised
under ``"traits"`` in ``analysis.json``. The folder is written atomically as a whole
(:func:`faceskin.io.atomic.atomic_dir`, ``analysis.json`` its manifest): it
replaces only an earlier analysis or an empty folder, never a user's folder
or another kind of bundle, and a killed analysis leaves the earlier one as it was.
"""

from __future__ import annotations

import html
import math
import os
from pathlib import Path

import numpy as np

import faceskin
from faceskin.analysis.brdf_space import plot_brdf_spheres, plot_nmf_curves
from faceskin.analysis.trait_vectors import write_trait_vectors
from faceskin.io.atomic import atomic_dir, atomic_file
from faceskin.io.manifest import write_json
from faceskin.model.color import srgb_encode

__all__ = ["ANALYSIS_FORMAT", "ANALYSIS_MANIFEST", "ANALYSIS_SCHEMA_VERSION", "DB_TRAITS", "TRAITS_FILE", "compare_analyses",
           "write_analysis"]

ANALYSIS_FORMAT = "faceskin.analysis"
ANALYSIS_MANIFEST = "analysis.json"
TRAITS_FILE = "traits.npz"
"""The trait vectors beside ``analysis.json`` (:func:`faceskin.analysis.trait_vectors.write_trait_vectors`)."""
DB_TRAITS = Path("analysis") / TRAITS_FILE
"""Where a database keeps its own analysis' trait vectors (``faceskin analyze DB DB/analysis``), relative to DB."""
"""The file that marks a folder as an analysis (:data:`faceskin.io.atomic.MANIFEST_KINDS`)."""
ANALYSIS_SCHEMA_VERSION = 1


def _clean(x):
    """JSON-able copy: numpy to plain, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(float(x)) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def _rel(a, b):
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return ((b - a) / a).tolist()


def compare_analyses(a, b) -> dict:
    """The statistics of two analyses side by side, with relative differences ``(b - a) / a``."""
    t2 = {}
    for col, ta in a.translucency["table2"].items():
        tb = b.translucency["table2"][col]
        t2[col] = {"mean_a": ta["mean"], "mean_b": tb["mean"], "mean_rel_diff": _rel(ta["mean"], tb["mean"]),
                   "var_a": ta["var"], "var_b": tb["var"], "var_rel_diff": _rel(ta["var"], tb["var"])}
    common = [f for f in a.face_ids if f in b.face_ids]
    per_face = {}
    for f in common:
        pa, pb = a.translucency["per_face"][f], b.translucency["per_face"][f]
        per_face[f] = {col: _rel(pa[col], pb[col]) for col in pa}
    curves = {}
    for tag, r in (("a", a), ("b", b)):
        for label, c in r.brdf["nmf_curves"].items():
            curves[f"{tag}: {label}"] = c["level_off_k"]
    acc = {tag: (r.albedo["classification"] or {}).get("accuracy") for tag, r in (("a", a), ("b", b))}
    hist_dist = {}
    if common and a.rgb_histograms is not None and b.rgb_histograms is not None:
        ia, ib = [a.face_ids.index(f) for f in common], [b.face_ids.index(f) for f in common]
        # L1 distance of the RGB albedo histograms of the same face (0: identical, 2: disjoint)
        d = np.abs(a.rgb_histograms[ia] - b.rgb_histograms[ib]).sum(axis=1)
        hist_dist = {f: d[j].tolist() for j, f in enumerate(common)}
    return {"a": a.database, "b": b.database, "common_faces": common, "table2": t2,
            "per_face_region_sigma_tr_rel_diff": per_face, "nmf_level_off_k": curves,
            "classification_accuracy": acc, "rgb_histogram_l1_per_face": hist_dist,
            "relative_difference": "(b - a) / a"}


def _plot_rgb_histograms(result, out_png) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    by = result.albedo["rgb_histograms_by_group"]
    keys = [k for k in ("fitzpatrick_group", "gender", "group", "condition") if k in by] or ["all"]
    fig = Figure(figsize=(4.0 * len(keys), 3.2), dpi=110, facecolor="white")
    FigureCanvasAgg(fig)
    x = (np.arange(256) + 0.5) / 256
    styles = ["-", "--", ":", "-."]
    for j, key in enumerate(keys):
        ax = fig.add_subplot(1, len(keys), j + 1)
        for s, (value, h) in enumerate(by[key].items()):
            h = np.asarray(h)
            for ch, colour in enumerate(("tab:red", "tab:green", "tab:blue")):
                ax.plot(x, h[:, ch], styles[s % 4], color=colour, lw=1, label=str(value) if ch == 0 else None)
        ax.set_xlim(0, min(1.0, 1.2 * _upper(result.rgb_histograms)))
        ax.set_xlabel("diffuse albedo Rd")
        ax.set_ylabel("frequency")
        ax.set_title(f"by {key}", fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle("average colour histograms of the skin albedo (cf. Weyrich et al. 2006, Fig. 16)", fontsize=9)
    fig.tight_layout()
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", facecolor="white")


def _upper(rgb_h) -> float:
    """The albedo below which 99.9 % of the histograms' mass lies."""
    c = np.asarray(rgb_h).sum(axis=(0, 2)).cumsum()
    return float((np.searchsorted(c, 0.999 * c[-1]) + 1) / c.size)


def _plot_pca(result, out_png) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    s = np.asarray(result.albedo["pca"]["scores"])
    fig = Figure(figsize=(9.0, 3.4), dpi=110, facecolor="white")
    FigureCanvasAgg(fig)
    for j, key in enumerate(("fitzpatrick_group", "gender", "age")):
        ax = fig.add_subplot(1, 3, j + 1)
        vals = [lab[key] for lab in result.labels]
        y = s[:, 1] if s.shape[1] > 1 else np.zeros(len(s))
        if key == "age":
            ages = np.array([v if v is not None else np.nan for v in vals], dtype=float)
            sc = ax.scatter(s[:, 0], y, c=ages, cmap="viridis", s=18)
            fig.colorbar(sc, ax=ax, label="age")
        else:
            for v in sorted({str(v) for v in vals}):
                m = np.array([str(x) == v for x in vals])
                ax.scatter(s[m, 0], y[m], s=18, label=v)
            ax.legend(fontsize=7)
        ax.set_xlabel("PC 1")
        ax.set_ylabel("PC 2")
        ax.set_title(f"albedo histograms, by {key}", fontsize=9)
    fig.tight_layout()
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", facecolor="white")


def _plot_translucency(result, out_png) -> None:
    """Figure 17: the translucency maps of the faces of lowest and highest sigma_tr and, when made, their renders."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    renders = getattr(result, "translucency_renders", None) or {}
    rows = 2 if renders else 1
    fig = Figure(figsize=(7.0, 3.6 * rows), dpi=110, facecolor="white")
    FigureCanvasAgg(fig)
    maps = result.translucency_maps
    hi = max(float(np.percentile(t, 99.5)) for _, t in maps.values())
    for j, name in enumerate(("lowest", "highest")):
        face_id, t = maps[name]
        ax = fig.add_subplot(rows, 2, j + 1)
        ax.imshow(np.clip(np.asarray(t) / hi, 0.0, 1.0))
        ax.set_axis_off()
        sig = result.translucency[name]["sigma_tr"]
        ax.set_title(f"{name} sigma_tr: {face_id}\n(" + ", ".join(f"{v:.3f}" for v in sig) + ") mm^-1", fontsize=8)
    if renders:
        peak = max(float(np.percentile(img, 99.5)) for _, img in renders.values()) or 1.0
        for j, name in enumerate(("lowest", "highest")):
            face_id, img = renders[name]
            ax = fig.add_subplot(rows, 2, 3 + j)
            ax.imshow(srgb_encode(np.clip(np.asarray(img) / peak, 0.0, 1.0)))
            ax.set_axis_off()
            ax.set_title(f"{face_id} lit from the side and behind (one exposure)", fontsize=8)
    fig.suptitle("translucency maps 1/sigma_tr (RGB, one scale) of the faces of lowest and highest sigma_tr, and "
                 "the faces rendered (cf. Fig. 17)", fontsize=8)
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", facecolor="white")


def _figures(result, out: Path, prefix: str, extra_curves: dict | None = None) -> dict:
    figs = {}
    for group, (labels, images) in result.spheres.items():
        name = f"{prefix}fig14_brdf_{group}.png"
        plot_brdf_spheres(images, labels, out / name, title=f"average surface BRDF by {group}")
        figs[f"fig14_brdf_{group}"] = name
    curves = {label: (c["ks"], c["relative_error"], c["level_off_k"]) for label, c in result.brdf["nmf_curves"].items()}
    curves.update(extra_curves or {})
    figs["fig15_nmf"] = f"{prefix}fig15_nmf.png"
    plot_nmf_curves(curves, out / figs["fig15_nmf"])
    figs["fig16_rgb_histograms"] = f"{prefix}fig16_rgb_histograms.png"
    _plot_rgb_histograms(result, out / figs["fig16_rgb_histograms"])
    if result.albedo.get("pca"):
        figs["albedo_pca"] = f"{prefix}albedo_pca.png"
        _plot_pca(result, out / figs["albedo_pca"])
    figs["fig17_translucency"] = f"{prefix}fig17_translucency.png"
    _plot_translucency(result, out / figs["fig17_translucency"])
    return figs


def _json_of(result, figures: dict) -> dict:
    e = result.edges
    return {"meta": result.meta,
            "faces": [{"id": f, "labels": lab} for f, lab in zip(result.face_ids, result.labels)],
            "brdf": result.brdf,
            "albedo": {**result.albedo, "color_space": result.color_space.to_json(),
                       "edges": {"lo": e[..., 0].tolist(), "hi": e[..., -1].tolist(), "n_bins": int(e.shape[-1] - 1),
                                 "layout": "(n_bands, 3 channels); 257 equal steps from lo to hi per band and "
                                           "channel, shared by every face (histograms.npz: edges)"}},
            "translucency": result.translucency, "figures": figures}


def _write_npz(path: Path, result) -> None:
    with atomic_file(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, face_ids=np.array(result.face_ids, dtype=np.str_),
                     **{f"H_{name}": v for name, v in result.histograms.items()},
                     edges=result.edges, color_matrix=result.color_space.matrix, color_mean=result.color_space.mean,
                     band_names=np.array(result.meta["band_names"], dtype=np.str_),
                     pyramid_height=np.int64(result.meta["pyramid_height"]), rgb_histograms=result.rgb_histograms)


def write_analysis(out, result, compare=None) -> dict:
    """Write ``analysis.json``, ``histograms.npz`` (and ``compare_histograms.npz``), figures and ``report.html``.

    ``result`` and ``compare`` are :class:`faceskin.experiments.population_analysis.PopulationAnalysis`.
    Returns the ``analysis.json`` document. ``out`` is replaced as a whole (module docstring); an
    :class:`~faceskin.errors.OutputExistsError` if it holds anything but an earlier analysis.
    """
    with atomic_dir(out, manifest=ANALYSIS_MANIFEST, overwrite=True) as tmp:  # checks what OUT holds first
        return _write_analysis_files(tmp, result, compare)


def _write_analysis_files(out: Path, result, compare) -> dict:
    extra = {}
    if compare is not None:
        extra = {f"compare: {label}": (c["ks"], c["relative_error"], c["level_off_k"])
                 for label, c in compare.brdf["nmf_curves"].items()}
    figures = _figures(result, out, "", extra)
    doc = {"format": ANALYSIS_FORMAT, "schema_version": ANALYSIS_SCHEMA_VERSION, "faceskin": faceskin.__version__,
           "units": {"lengths": "mm", "sigma_tr": "mm^-1", "translucency": "mm", "albedo": "diffuse reflectance Rd",
                     "brdf_coefficients": "dimensionless, over the basis in its fit space"},
           **_json_of(result, figures)}
    _write_npz(out / "histograms.npz", result)
    traits = getattr(result, "traits", None)
    if traits is not None:
        write_trait_vectors(out / TRAITS_FILE, traits)
        doc["traits"] = {"file": TRAITS_FILE, "definition": "mean of the faces with the trait minus the mean of "
                         "those without (faceskin.analysis.trait_vectors)", "n_nmf": traits.meta.get("n_nmf"),
                         "traits": traits.summary()}
    if compare is not None:
        cfig = _figures(compare, out, "compare_")
        doc["compare"] = {**compare_analyses(result, compare), "analysis": _json_of(compare, cfig)}
        _write_npz(out / "compare_histograms.npz", compare)
    doc = _clean(doc)
    write_json(out / ANALYSIS_MANIFEST, doc)
    _write_html(out / "report.html", doc)
    return doc


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _table(head, rows) -> str:
    h = "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
    body = "".join("<tr>" + "".join(f"<td>{_fmt(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _table2_html(t2: dict) -> str:
    cols = list(t2)
    head = ["sigma_tr (mm^-1)"] + [f"{c} {s}" for c in cols for s in ("mean", "var", "std")]
    rows = [[ch] + [t2[c][s][j] for c in cols for s in ("mean", "var", "std")]
            for j, ch in enumerate(("red", "green", "blue"))]
    counts = ", ".join(f"{c} {t2[c]['n_faces']}" for c in cols)
    return _table(head, rows) + f"<p>faces: {counts}</p>"


def _write_html(path: Path, doc: dict) -> None:
    m, b, a, t = doc["meta"], doc["brdf"], doc["albedo"], doc["translucency"]
    parts = [f"<h1>faceskin analysis of {html.escape(m['database'])}</h1>",
             f"<p>{m['n_faces']} faces, {m['map_size']}<sup>2</sup> maps, steerable pyramid height "
             f"{m['pyramid_height']} (requested {m['pyramid_height_requested']}), {m['n_bands']} bands x "
             f"{m['n_bins']} bins x 3 channels; faceskin {html.escape(doc['faceskin'])}.</p>",
             "<h2>Surface BRDF (§10.1)</h2>",
             f"<p>{b['points_per_face']} random skin texels per face; basis {len(b['basis_names'])} BRDFs "
             f"({b['space']}); excluded faces: {', '.join(b['excluded_faces']) or 'none'}. "
             f"Level-off rule: {html.escape(b['level_off_rule'])}.</p>",
             _table(["curve", "points", "level-off k"] + [f"e({k})" for k in next(iter(b["nmf_curves"].values()))["ks"]],
                    [[lab, c["n_points"], c["level_off_k"], *c["relative_error"]] for lab, c in b["nmf_curves"].items()])]
    for name, file in doc["figures"].items():
        if name.startswith("fig14") or name == "fig15_nmf":
            parts.append(f'<p><img src="{html.escape(file)}" alt="{name}"></p>')
    parts += ["<h2>Diffuse albedo (§10.2)</h2>",
              f"<p>Colour space (PCA of the skin RGB): rows {_fmt(a['color_space']['matrix'])}, mean "
              f"{_fmt(a['color_space']['mean'])}.</p>"]
    cls = a.get("classification")
    if cls:
        parts.append(f"<p>Nearest-centroid Fitzpatrick group, leave-one-out: accuracy <b>{cls['accuracy']:.3f}</b> "
                     f"over {cls['n_faces']} faces.</p>"
                     + _table(["true \\ predicted"] + cls["classes"],
                              [[c] + row for c, row in zip(cls["classes"], cls["confusion"])]))
    if a.get("pca"):
        parts.append("<p>PCA explained variance ratio: " + ", ".join(f"{v:.3f}" for v in
                                                                     a["pca"]["explained_variance_ratio"]) + "</p>")
    for name in ("fig16_rgb_histograms", "albedo_pca"):
        if name in doc["figures"]:
            parts.append(f'<p><img src="{html.escape(doc["figures"][name])}" alt="{name}"></p>')
    parts += ["<h2>Translucency (§10.3, Table 2)</h2>", _table2_html(t["table2"])]
    for key, groups in t["table2_by_group"].items():
        for v, t2 in groups.items():
            parts += [f"<h3>{html.escape(key)} = {html.escape(str(v))}</h3>", _table2_html(t2)]
    parts.append(f"<p>lowest sigma_tr: {html.escape(t['lowest']['face'])} {_fmt(t['lowest']['sigma_tr'])}; "
                 f"highest: {html.escape(t['highest']['face'])} {_fmt(t['highest']['sigma_tr'])} mm^-1</p>"
                 f'<p><img src="{html.escape(doc["figures"]["fig17_translucency"])}" alt="fig17"></p>')
    c = doc.get("compare")
    if c:
        parts += [f"<h2>Comparison: {html.escape(c['a'])} (a) vs {html.escape(c['b'])} (b)</h2>",
                  f"<p>common faces: {len(c['common_faces'])}; relative difference {html.escape(c['relative_difference'])}"
                  f"; classification accuracy a {_fmt(c['classification_accuracy']['a'])}, b "
                  f"{_fmt(c['classification_accuracy']['b'])}; NMF level-off k {_fmt(c['nmf_level_off_k'])}</p>"]
        rows = [[col, ch, v["mean_a"][j], v["mean_b"][j], v["mean_rel_diff"][j]]
                for col, v in c["table2"].items() for j, ch in enumerate(("red", "green", "blue"))]
        parts.append(_table(["region", "channel", "mean a", "mean b", "rel. diff"], rows))
        parts.append("<h3>b: Table 2</h3>" + _table2_html(c["analysis"]["translucency"]["table2"]))
        for name, file in c["analysis"]["figures"].items():
            parts.append(f'<p><img src="{html.escape(file)}" alt="b {name}"></p>')
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:2px 6px;font-size:12px;text-align:right}img{max-width:100%}")
    text = (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>faceskin analysis</title><style>{style}"
            f"</style></head><body>{''.join(parts)}</body></html>\n")
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
