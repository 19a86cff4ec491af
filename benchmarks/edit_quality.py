"""Benchmark: the albedo edit's Must-show figures on a 12-face ground-truth database (issue 15).

Builds the editing tests' database (``tests/edit/conftest.py``: two faces of
each Fitzpatrick type, 128^2, 8 basis BRDFs, 4 mm procedural faces; analysed
with 500 points a face) in a temporary folder, or uses ``--db`` when it was
built before, then edits four faces fully towards the other Fitzpatrick
group (one at half weight, four towards the middle group III-IV) with :func:`faceskin.edit.apply.edit_face`
and prints, per edit and number of Heeger-Bergen iterations:

* the share of the way from the face's H to the group's mean H covered along
  the line to it, and the group a nearest centroid trained without the face
  puts it in;
* the SSIM of the finest bands against the source
  (:func:`faceskin.edit.albedo.finest_band_structure`, each band at unit
  deviation; brightness channel, then the colour channels; also its
  structure term), minimum over the 5 bands;
* the histogram distance after / before matching, max over the channels,
  per group of bands (image, low-pass, full resolution, levels 1-2, levels 3 and coarser).

Usage::

    python benchmarks/edit_quality.py [--db DIR] [--size 128] [--iterations 1,3,5,8]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import tempfile
import warnings
from pathlib import Path

import numpy as np

EDITS = [("tVI-0", "types-I-II", 1.0), ("tV-1", "types-I-II", 1.0), ("tIII-0", "types-V-VI", 1.0),
         ("tI-0", "types-V-VI", 1.0), ("tV-1", "types-I-II", 0.5), ("tI-0", "types-III-IV", 1.0),
         ("tII-1", "types-III-IV", 1.0), ("tVI-0", "types-III-IV", 1.0), ("tV-0", "types-III-IV", 1.0)]
GROUPS = ("types-I-II", "types-III-IV", "types-V-VI")


def build(root: Path, size: int) -> None:
    """The editing tests' database (``tests/edit/conftest.py``), analysed into ``root/analysis``."""
    from faceskin.analysis.report import write_analysis
    from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database
    from faceskin.io.database import open_database
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import SKIN_TYPES, Traits

    db = open_database(root, create=True)
    for i, skin_type in enumerate(SKIN_TYPES):
        for j in range(2):
            seed = 10 * i + j
            t = Traits(25 + 7 * i + 3 * j, ("male", "female")[(i + j) % 2], skin_type)
            m = make_subject(t, seed=seed, size=size, resolution_mm=4.0)
            m = dataclasses.replace(m, basis=m.basis.subset(list(range(8))),
                                    coeffs=np.ascontiguousarray(m.coeffs[..., :8]))
            db.add_face(f"t{skin_type}-{j}", m, traits=t.to_dict(), via="ground-truth", seeds={"subject": seed})
    write_analysis(root / "analysis", analyze_database(root, AnalysisOptions(points_per_face=500, progress=False)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", type=Path, help="a database built by this script before (default: build one)")
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--iterations", default="5")
    ap.add_argument("--target", default="realised,moments", help="albedo target kinds (EditRequest.target)")
    args = ap.parse_args()

    from sklearn.neighbors import NearestCentroid

    from faceskin.analysis.histograms import face_histograms, normalize_histograms
    from faceskin.analysis.trait_vectors import read_trait_vectors
    from faceskin.edit.albedo import finest_band_structure
    from faceskin.edit.apply import EditRequest, edit_face
    from faceskin.edit.regions import face_regions_of
    from faceskin.io.database import open_database

    tmp = None
    root = args.db
    if root is None or not (root / "analysis" / "traits.npz").is_file():
        if root is None:
            tmp = tempfile.TemporaryDirectory()
            root = Path(tmp.name) / "db"
        build(root, args.size)
    tv = read_trait_vectors(root / "analysis" / "traits.npz")
    db = open_database(root)
    faces = {f: db.read_face(f) for f in tv.face_ids}
    skins = {f: face_regions_of(m).skin for f, m in faces.items()}

    def H(albedo, skin):
        return normalize_histograms(face_histograms(albedo, skin, {}, tv.color_space, tv.edges)["skin"]).ravel()

    X = np.stack([H(faces[f].albedo, skins[f]) for f in tv.face_ids])
    labels = np.array([GROUPS[int(np.argmax([tv.membership[i, tv.index(g)] for g in GROUPS]))]
                       for i in range(len(tv.face_ids))])
    height = (tv.edges.shape[0] - 3) // 4
    names = tv.band_names
    groups = {"image": ["image"], "lowpass": ["lowpass"],
              "full-res": [b for b in names if b == "highpass" or b.startswith("l0")],
              "l1-2": [b for b in names if b[:2] in ("l1", "l2")],
              "l3+": [b for b in names if b[0] == "l" and b[1:2].isdigit() and int(b[1]) >= 3]}
    print(f"database {root}, {args.size}^2, pyramid height {height}")
    print("| edit | w | target | iterations | share | classified | SSIM bright | SSIM colour | structure bright | "
          + " | ".join(f"after/before {g}" for g in groups) + " |")
    print("| --- " * (9 + len(groups)) + "|")
    for kind, it, (src, trait, w) in itertools.product(args.target.split(","),
                                                         [int(x) for x in args.iterations.split(",")], EDITS):
        m, skin = faces[src], skins[src]
        res = edit_face(m, tv, EditRequest(traits={trait: w}, seed=1, iterations=it, target=kind))
        i = tv.face_ids.index(src)
        mu, h0, h1 = X[tv.membership[:, tv.index(trait)]].mean(axis=0), X[i], H(res.model.albedo, skin)
        share = float(np.dot(h1 - h0, mu - h0) / np.dot(mu - h0, mu - h0))
        keep = np.arange(len(labels)) != i
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pred = NearestCentroid().fit(X[keep], labels[keep]).predict(h1[None])[0]
        ss = finest_band_structure(m.albedo, res.model.albedo, skin, tv.color_space, height, standardize=True)
        st = finest_band_structure(m.albedo, res.model.albedo, skin, tv.color_space, height, standardize=True,
                                   term="structure")
        d = res.report["histogram_distance"]
        ratio = dict(zip(d["bands"], np.array(d["after"]) / np.array(d["before"])))
        cells = [f"{max(ratio[b] for b in bs):.3f}" for bs in groups.values() if all(b in ratio for b in bs)]
        print(f"| {src} -> {trait} | {w} | {kind} | {it} | {share:.2f} | {pred} | {ss[:, 0].min():.3f} | "
              f"{ss[:, 1:].min():.3f} | {st[:, 0].min():.3f} | " + " | ".join(cells) + " |")
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
