"""The population analysis of a face database (Weyrich et al. 2006 §10): BRDF space, albedo histograms, translucency.

:func:`analyze_database` chains the pieces of :mod:`faceskin.analysis` over a
database (:func:`faceskin.io.database.open_database`) in three passes over
its faces (each with a progress bar):

1. per face: the skin texels and their region weights (:func:`face_regions`),
   ``points_per_face`` random skin texels' full-basis coefficient vectors
   (:func:`faceskin.analysis.brdf_space.full_basis_coefficients`; a face
   fitted from a capture contributes its fit's NMF sample instead,
   ``samples/<id>.npz`` of :func:`faceskin.experiments.faces.write_nmf_sample`:
   the full basis's own NNLS solutions, as the paper's §10.1 fits them), the Table 2
   region means of ``sigma_tr``, a seeded sample of skin RGB for the colour
   space, the RGB histograms of Figure 16;
2. per face: the ranges of every pyramid band in the database's colour space
   (the histograms' shared edges);
3. per face: the histograms ``H`` (whole skin, beard, no beard).

The trait vectors of §11 (:mod:`faceskin.analysis.trait_vectors`: albedo
histogram PCA, the database's NMF basis of the coefficients, ``sigma_tr``)
come last, from the same samples (``PopulationAnalysis.traits``).

Then the database-level statistics: average coefficient vectors per
condition / Fitzpatrick group / gender / paper group and their spheres
(Figure 14), NMF error curves for one face and for the database (Figure 15),
PCA of the normalised histograms and the leave-one-out nearest-centroid
accuracy of the Fitzpatrick group, Table 2 per database and per group, the
faces of lowest and highest ``sigma_tr`` (Figure 17). Albedo maps are kept in
memory between passes while they take less than ``AnalysisOptions.cache_mb``.

The region lookup (:func:`face_regions`) is
:func:`faceskin.edit.regions.face_region_weights`: it needs the face model
(:mod:`faceskin.synth`), which :mod:`faceskin.analysis` may not import, and the
editor needs the same regions; only the mesh and its landmarks are used, so
any face model with landmarks (procedural, ICT) works.

The NMF curves use at most ``nmf_max_points`` (50,000) of the sampled
vectors (a seeded subsample; the paper's dataset B, 87 x 2,000 = 174,000).

``points_per_face=None`` picks the paper's figure: 5,000 for a dataset-A-like
database (one identity -- one ``made.seeds`` record -- under more than one
condition), 2,000 otherwise (dataset B).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from faceskin._progress import progress
from faceskin.analysis import albedo_stats, brdf_space, histograms as hist, trait_vectors as tvs
from faceskin.analysis import translucency_stats as trs
from faceskin.analysis.skin_texels import SkinTexels, skin_texels
from faceskin.errors import InputError
from faceskin.experiments.faces import SAMPLES_DIR, read_nmf_sample
from faceskin.io.database import open_database
from faceskin.model.skin import SkinModel
from faceskin.edit.regions import face_region_weights
from faceskin.synth.traits import Traits

__all__ = ["AnalysisOptions", "PopulationAnalysis", "analyze_database", "face_labels", "face_regions",
           "translucency_render"]

BEARD_THRESHOLD = 0.5
GROUP_KEYS = ("condition", "fitzpatrick_group", "gender", "group")
COLOR_SAMPLES_PER_FACE = 20000


@dataclass(frozen=True)
class AnalysisOptions:
    """Knobs of :func:`analyze_database` (defaults: the paper's)."""

    points_per_face: int | None = None
    seed: int = 0
    height: int = hist.PAPER_HEIGHT
    ks: tuple = brdf_space.KS
    level_off_tol: float = brdf_space.LEVEL_OFF_TOL
    one_face: str | None = None
    sphere_size: int = 96
    n_components: int = 5
    cache_mb: float = 2048.0
    nmf_max_points: int | None = 50_000
    render_size: int = 256  # Figure 17's renders of the faces of lowest and highest sigma_tr (0: none)
    progress: bool = True

    def __post_init__(self):
        if self.points_per_face is not None and int(self.points_per_face) < 1:
            raise InputError(f"points_per_face must be >= 1, got {self.points_per_face}")
        if not self.ks or min(self.ks) < 1:
            raise InputError(f"ks must be positive numbers of NMF bases, got {self.ks}")


@dataclass
class PopulationAnalysis:
    """Everything :func:`faceskin.analysis.report.write_analysis` writes (arrays and JSON-able dicts)."""

    database: str
    face_ids: list
    labels: list
    meta: dict
    brdf: dict
    albedo: dict
    translucency: dict
    histograms: dict = field(default_factory=dict)  # "skin" / "beard" / "no_beard" -> (F, 256, n_bands, 3) int64
    edges: np.ndarray | None = None
    color_space: hist.ColorSpace | None = None
    rgb_histograms: np.ndarray | None = None  # (F, 256, 3)
    spheres: dict = field(default_factory=dict)  # "by condition" -> (labels, (M, L, s, s) images)
    translucency_maps: dict = field(default_factory=dict)  # "lowest" / "highest" -> (face id, (H, W, 3) translucency)
    translucency_renders: dict = field(default_factory=dict)  # "lowest" / "highest" -> (face id, (s, s, 3) radiance)
    traits: object = None  # faceskin.analysis.trait_vectors.TraitVectors, or None (one face, or no trait)


def face_regions(model: SkinModel, texels: SkinTexels) -> dict[str, np.ndarray]:
    """Region weights ``(H, W)`` of a face's texels (0 outside the charts), :data:`faceskin.synth.regions.REGIONS`.

    Landmarks: the model's ``provenance["landmarks"]`` (synthetic subjects
    record theirs), else located on the mesh
    (:func:`faceskin.synth.face.find_landmarks`).
    """
    return face_region_weights(model, texels)


def face_labels(traits: dict) -> dict:
    """The labels a face is grouped by, from its database traits (missing ones are ``None``)."""
    out = {"condition": traits.get("condition"), "gender": traits.get("gender"), "age": traits.get("age"),
           "fitzpatrick": None, "fitzpatrick_group": None, "group": None}
    if traits.get("skin_type") is not None:
        t = Traits(**{k: traits[k] for k in ("age", "gender", "skin_type", "condition") if k in traits})
        out.update(fitzpatrick=t.fitzpatrick, fitzpatrick_group=albedo_stats.fitzpatrick_group(t.fitzpatrick),
                   group=t.group)
    return out


def _auto_points(db) -> int:
    conditions = {r.traits.get("condition") for r in db.records}
    identities = {repr(sorted((r.made.get("seeds") or {}).items())) for r in db.records}
    return 5000 if len(conditions) > 1 and len(identities) == 1 else 2000


def _basis_key(model: SkinModel):
    _, names, space = brdf_space.full_basis_coefficients(np.zeros((1, model.basis.n_basis)), model.basis)
    return names, space


def analyze_database(root, options: AnalysisOptions = AnalysisOptions()) -> PopulationAnalysis:
    """The §10 statistics of the database at ``root`` (module docstring)."""
    db = open_database(root)
    records = db.records
    if len(records) == 0:
        raise InputError(f"{db.manifest}: the database has no faces")
    opts = options
    n_points = int(opts.points_per_face) if opts.points_per_face is not None else _auto_points(db)
    ids = [r.id for r in records]
    labels = [face_labels(r.traits) for r in records]
    one_face = opts.one_face or ids[0]
    if one_face not in ids:
        raise InputError(f"{db.manifest}: no face {one_face!r} for the one-face NMF curve")

    sizes, skins, beards, albedo_cache, cache_bytes = [], [], [], {}, 0.0
    coeff_samples, keys, render_info = [], [], {}
    region_sigma, whole_sigma, color_samples, rgb_h = [], [], [], []
    with progress("faces (coefficients, translucency, regions)", len(records), opts.progress) as bar:
        for i, rec in enumerate(records):
            model = db.read_face(rec.id, load_basis=False)
            tex = skin_texels(model)
            if not tex.skin.any():
                raise InputError(f"{db.bundle_path(rec.id)}: no skin texels (albedo > 0 inside the uv charts)")
            weights = face_regions(model, tex)
            rng = np.random.default_rng([opts.seed, i])
            sizes.append(model.size)
            skins.append(np.packbits(tex.skin))
            beards.append(np.packbits(tex.skin & (weights["beard"] > BEARD_THRESHOLD)))
            idx = brdf_space.sample_texels(tex.skin, n_points, rng)
            c = np.asarray(model.coeffs).reshape(-1, model.basis.n_basis)[idx]
            full, names, space = brdf_space.full_basis_coefficients(c, model.basis)
            sample_path = db.root / SAMPLES_DIR / f"{rec.id}.npz"
            if rec.made.get("via") == "capture" and sample_path.is_file():
                # a face fitted in the paper's order keeps its NMF sample's full-basis solutions (§10.1):
                # those, not its k NMF coefficients expanded (which span only its own k BRDFs)
                sample = read_nmf_sample(sample_path)
                pick = rng.permutation(sample["coeffs"].shape[0])[:n_points]
                full, names = sample["coeffs"][pick].astype(np.float64), tuple(str(n) for n in sample["basis_names"])
            coeff_samples.append(np.maximum(full, 0.0))
            keys.append((names, space))
            render_info.setdefault((names, space), (rec.id, model.eta, bool(model.surface_fresnel),
                                                    model.basis.metadata.get("nmf_H") is not None))
            t = np.asarray(model.translucency)
            reg = trs.region_sigma_tr(t, tex.skin, weights)
            region_sigma.append(np.stack([reg[c_] for c_ in trs.TABLE2_REGIONS]))
            whole_sigma.append(trs.face_sigma_tr(t, tex.skin))
            a = np.asarray(model.albedo, dtype=np.float32)
            cidx = brdf_space.sample_texels(tex.skin, COLOR_SAMPLES_PER_FACE, rng)
            color_samples.append(a.reshape(-1, 3)[cidx])
            rgb_h.append(hist.rgb_histograms(a, tex.skin))
            if cache_bytes + a.nbytes <= opts.cache_mb * 1e6:
                albedo_cache[rec.id] = a
                cache_bytes += a.nbytes
            bar.advance()
    size = sizes[0]
    if any(s != size for s in sizes):
        raise InputError(f"{db.manifest}: the faces' maps differ in size ({sorted(set(sizes))}); the histograms "
                         f"need one size")
    height = hist.pyramid_height(size, opts.height)

    def unpack(p):
        return np.unpackbits(p, count=size * size).reshape(size, size).astype(bool)

    def albedo_of(face_id):
        if face_id in albedo_cache:
            return albedo_cache[face_id]
        return np.asarray(db.read_face(face_id, load_basis=False).albedo, dtype=np.float32)

    # ---- albedo: colour space, ranges, counts
    color = hist.fit_color_space(np.concatenate(color_samples), seed=opts.seed)
    with progress("faces (histogram ranges)", len(records), opts.progress) as bar:
        ranges = []
        for i, face_id in enumerate(ids):
            ranges.append(hist.band_ranges(albedo_of(face_id), unpack(skins[i]), color, height))
            bar.advance()
    edges = hist.edges_from_ranges(np.stack(ranges))
    H = {"skin": [], "beard": [], "no_beard": []}
    with progress("faces (histograms)", len(records), opts.progress) as bar:
        for i, face_id in enumerate(ids):
            skin, beard = unpack(skins[i]), unpack(beards[i])
            h = hist.face_histograms(albedo_of(face_id), skin, {"beard": beard, "no_beard": skin & ~beard},
                                     color, edges)
            for name in H:
                H[name].append(h[name])
            bar.advance()
    H = {name: np.stack(v) for name, v in H.items()}
    vectors = hist.normalize_histograms(H["skin"]).reshape(len(ids), -1)
    albedo = {"pca": None, "classification": None}
    if len(ids) >= 2:
        pca = albedo_stats.histogram_pca(vectors, n_components=opts.n_components, seed=opts.seed)
        albedo["pca"] = {"scores": pca["scores"].tolist(),
                         "explained_variance_ratio": pca["explained_variance_ratio"].tolist(),
                         "input": "normalised whole-skin H (each band and channel sums to 1), flattened"}
        albedo["pca_by_region"] = {}
        for name in ("beard", "no_beard"):  # the paper's region-specific bases, over the faces with such texels
            have = [i for i in range(len(ids)) if H[name][i].sum() > 0]
            if len(have) >= 2:
                p = albedo_stats.histogram_pca(hist.normalize_histograms(H[name][have]).reshape(len(have), -1),
                                               n_components=opts.n_components, seed=opts.seed)
                albedo["pca_by_region"][name] = {"faces": [ids[i] for i in have], "scores": p["scores"].tolist(),
                                                 "explained_variance_ratio": p["explained_variance_ratio"].tolist()}
    # The same H as cumulative histograms (each band's CDF; the same information): the Euclidean distance of two
    # CDFs grows with the shift between the distributions (an L2 Cramer-von Mises distance), that of two
    # histograms saturates once they stop overlapping, so a skin type's colour shift is drowned in H's 30
    # detail bands (measured, 42 inclusive faces: 55 % leave-one-out on H, 95 % on the CDFs' PCA scores)
    cdf = albedo_stats.cumulative_histograms(hist.normalize_histograms(H["skin"])).reshape(len(ids), -1)
    if len(ids) >= 2:
        pc = albedo_stats.histogram_pca(cdf, n_components=opts.n_components, seed=opts.seed)
        albedo["pca_cdf"] = {"scores": pc["scores"].tolist(),
                             "explained_variance_ratio": pc["explained_variance_ratio"].tolist(),
                             "input": "the normalised whole-skin H as cumulative histograms (per band and "
                                      "channel), flattened"}
    groups = [lab["fitzpatrick_group"] for lab in labels]
    if None not in groups and len(set(groups)) >= 2 and len(ids) >= 3:
        albedo["classification"] = {**albedo_stats.nearest_centroid_loo(np.asarray(albedo["pca_cdf"]["scores"]),
                                                                        groups),
                                    "target": "fitzpatrick_group", "method": "sklearn NearestCentroid, "
                                    "leave-one-out, on the PCA scores of the cumulative whole-skin H "
                                    f"({len(albedo['pca_cdf']['scores'][0])} components)"}
    rgb_h = np.stack(rgb_h)
    albedo["rgb_histograms_by_group"] = _group_means(rgb_h, labels)

    # ---- BRDF
    main_key = max(set(keys), key=keys.count)
    use = [i for i, k in enumerate(keys) if k == main_key]
    X = {ids[i]: coeff_samples[i] for i in use}
    brdf = {"basis_names": list(main_key[0]), "space": main_key[1], "points_per_face": n_points,
            "excluded_faces": [ids[i] for i in range(len(ids)) if i not in use],
            "coefficients": "full-basis NNLS coefficients of the ground truth, or a fitted face's NMF expansion w H",
            "per_face_mean": {f: v.mean(axis=0).tolist() for f, v in X.items()}}
    averages = {}
    for key in GROUP_KEYS:
        vals = sorted({labels[i][key] for i in use if labels[i][key] is not None})
        if vals:
            averages[key] = {v: np.concatenate([X[ids[i]] for i in use if labels[i][key] == v]).mean(axis=0).tolist()
                             for v in vals}
    averages["all"] = {"all": np.concatenate(list(X.values())).mean(axis=0).tolist()}
    brdf["averages"] = averages
    curves = {}
    with progress("NMF error curves", 2, opts.progress) as bar:
        for label, data in ((f"one face ({one_face})", X.get(one_face)),
                            ("database", np.concatenate(list(X.values())))):
            if data is not None:
                if opts.nmf_max_points is not None and data.shape[0] > opts.nmf_max_points:
                    rows = np.sort(np.random.default_rng([opts.seed, 1]).choice(
                        data.shape[0], size=int(opts.nmf_max_points), replace=False))
                    data = data[rows]  # a seeded subsample keeps the curve's NMF affordable (sklearn, 12 k's)
                e = brdf_space.nmf_relative_errors(data, opts.ks, seed=opts.seed)
                curves[label] = {"ks": list(opts.ks), "relative_error": e.tolist(),
                                 "relative_error_envelope": brdf_space.error_envelope(e).tolist(),
                                 "level_off_k": brdf_space.level_off_k(opts.ks, e, tol=opts.level_off_tol),
                                 "n_points": int(data.shape[0])}
            bar.advance()
    brdf["nmf_curves"] = curves
    brdf["level_off_rule"] = (f"first k with E(k) <= min_k E(k) + {opts.level_off_tol} E(1), E(k) = min_(j<=k) e(j); "
                              "e(k) = ||X - WH||_F / ||X||_F (sklearn NMF, nndsvda, cd, seed "
                              f"{opts.seed})")
    spheres = _spheres(db, main_key, render_info[main_key], averages, opts)
    brdf["spheres"] = (f"{len(spheres)} figure(s): the average coefficient vectors through the full basis, "
                       f"lights {[list(d) for d in brdf_space.LIGHT_DIRS]} (towards the light, viewer at +z)"
                       if spheres else "not rendered: the faces' NMF bases come from a basis other than the "
                       "default one, whose tables the bundles do not keep")

    # ---- translucency
    region_sigma, whole_sigma = np.stack(region_sigma), np.stack(whole_sigma)
    tr = {"units": "mm^-1 (sigma_tr = 1 / translucency)", "regions": dict(trs.TABLE2_REGIONS),
          "region_threshold": trs.REGION_THRESHOLD, "variance": "population (ddof 0) over faces",
          "per_face": {f: {c: region_sigma[i, j].tolist() for j, c in enumerate(trs.TABLE2_REGIONS)}
                       for i, f in enumerate(ids)},
          "table2": {c: trs.table2(region_sigma[:, j]) for j, c in enumerate(trs.TABLE2_REGIONS)},
          "table2_by_group": {}}
    for key in GROUP_KEYS:
        vals = sorted({lab[key] for lab in labels if lab[key] is not None})
        if vals:
            tr["table2_by_group"][key] = {
                v: {c: trs.table2(region_sigma[[lab[key] == v for lab in labels], j])
                    for j, c in enumerate(trs.TABLE2_REGIONS)} for v in vals}
    rank = np.nanmean(whole_sigma, axis=1)
    lo, hi = int(np.nanargmin(rank)), int(np.nanargmax(rank))
    tr["lowest"] = {"face": ids[lo], "sigma_tr": whole_sigma[lo].tolist()}
    tr["highest"] = {"face": ids[hi], "sigma_tr": whole_sigma[hi].tolist()}
    tr["ranking"] = "mean over RGB of the face's mean sigma_tr over its skin texels"
    maps = {name: (ids[i], np.asarray(db.read_face(ids[i], load_basis=False).translucency))
            for name, i in (("lowest", lo), ("highest", hi))}
    renders = {name: (ids[i], translucency_render(db.read_face(ids[i]), opts.render_size))
               for name, i in (("lowest", lo), ("highest", hi))} if opts.render_size else {}

    traits = None
    names, _ = tvs.trait_membership(labels)
    if names and not brdf["excluded_faces"]:
        traits = tvs.compute_trait_vectors(
            ids, labels, histograms=H, coeff_samples=[X[f] for f in ids], basis_names=list(main_key[0]),
            space=main_key[1], n_nmf=curves["database"]["level_off_k"],
            sigma_face_means=np.concatenate([whole_sigma[:, None], region_sigma], axis=1),
            sigma_regions=["skin", *trs.TABLE2_REGIONS], edges=edges, color_space=color,
            band_names=hist.band_names(height), seed=opts.seed, nmf_max_points=opts.nmf_max_points or 50_000,
            meta={"beard_threshold": BEARD_THRESHOLD, "database": str(Path(root)), "pyramid_height": height,
                  "map_size": size,
                  "nmf_k_rule": "the level-off k of the database's NMF error curve"})

    meta = {"database": str(Path(root)), "n_faces": len(ids), "map_size": size, "pyramid_height": height,
            "pyramid_height_requested": int(opts.height), "pyramid_order": hist.ORDER,
            "n_bands": 4 * height + 3, "band_names": hist.band_names(height), "n_bins": hist.N_BINS,
            "seed": opts.seed, "skin": "texel centre inside a uv triangle and albedo > 0 in every channel",
            "fill": "non-skin texels filled by push-pull (faceskin.geometry.pushpull.fill_holes) before the pyramid",
            "regions": {"beard": f"skin and beard weight > {BEARD_THRESHOLD}", "no_beard": "skin, not beard"},
            "band_mask": "a band texel takes the full-resolution mask at the texel nearest its centre"}
    return PopulationAnalysis(database=str(Path(root)), face_ids=ids, labels=labels, meta=meta, brdf=brdf,
                              albedo=albedo, translucency=tr, histograms=H, edges=edges, color_space=color,
                              rgb_histograms=rgb_h, spheres=spheres, translucency_maps=maps,
                              translucency_renders=renders, traits=traits)


def translucency_render(model: SkinModel, size: int) -> np.ndarray:
    """A face under a light from its side and behind, where translucency shows (Figure 17): (size, size, 3) linear.

    The light (x 400, y 150, z -50 mm: grazing the cheek from behind the ear)
    makes the light bleed past the shadow terminator, the paper's cue for
    translucency; texture-space diffusion (:class:`faceskin.render.renderer.Renderer`).
    """
    from faceskin.render.cameras import default_camera, light_from_text
    from faceskin.render.renderer import Renderer, RenderOptions

    cam = default_camera(model, int(size))
    return Renderer(model, RenderOptions(subsurface="texture")).render(cam, [light_from_text("400,150,-50:3")]).radiance


def _group_means(rgb_h: np.ndarray, labels: list) -> dict:
    out = {"all": {"all": rgb_h.mean(axis=0).tolist()}}
    for key in GROUP_KEYS:
        vals = sorted({lab[key] for lab in labels if lab[key] is not None})
        if vals:
            out[key] = {v: rgb_h[[lab[key] == v for lab in labels]].mean(axis=0).tolist() for v in vals}
    return out


def _spheres(db, key, info, averages, opts) -> dict:
    """Figure 14's images of the average coefficient vectors, through the full basis of ``key``."""
    face_id, eta, surface_fresnel, expanded = info
    names, space = key
    if expanded:
        from faceskin.io.basis_cache import cached_default_basis

        basis = cached_default_basis(space)
        if tuple(basis.names) != tuple(names):
            return {}  # the NMF's source basis is not the default one: nothing to render it with
    else:
        basis = db.read_face(face_id, load_basis=False).basis
    out = {}
    for group in ("condition", "fitzpatrick_group", "all"):
        if group in averages:
            lab = list(averages[group])
            c = np.array([averages[group][v] for v in lab])
            out[group] = (lab, brdf_space.render_brdf_spheres(basis, c, eta=eta, surface_fresnel=surface_fresnel,
                                                              size=opts.sphere_size))
    return out
