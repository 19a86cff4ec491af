"""Table 2 against a direct numpy computation; nearest centroid separates the Fitzpatrick groups; lowest / highest."""

from __future__ import annotations

import numpy as np

from faceskin.analysis.skin_texels import skin_texels
from faceskin.experiments.population_analysis import face_regions
from faceskin.io.database import open_database


def _direct_region_means(db_root, ids, labels=None):
    db = open_database(db_root)
    out = {"cheek": [], "forehead": [], "neck": []}
    for face_id in ids:
        m = db.read_face(face_id, load_basis=False)
        tex = skin_texels(m)
        w = face_regions(m, tex)
        t = np.asarray(m.translucency, dtype=np.float64)
        for col, name in (("cheek", "cheeks"), ("forehead", "forehead"), ("neck", "neck")):
            sel = tex.skin & (w[name] > 0.5)
            out[col].append((1.0 / t[sel]).mean(axis=0))
    return {c: np.array(v) for c, v in out.items()}


def test_table2_equals_a_direct_numpy_computation(population_db, population_analysis):
    r = population_analysis
    direct = _direct_region_means(population_db, r.face_ids)
    for col, v in direct.items():
        t2 = r.translucency["table2"][col]
        assert t2["n_faces"] == len(r.face_ids)
        np.testing.assert_allclose(t2["mean"], v.mean(axis=0), rtol=1e-12)
        np.testing.assert_allclose(t2["var"], v.var(axis=0), rtol=1e-10)
        np.testing.assert_allclose(t2["std"], v.std(axis=0), rtol=1e-10)
        # per group: the faces of that group only
        grp = r.translucency["table2_by_group"]["fitzpatrick_group"]["V-VI"][col]
        sel = [lab["fitzpatrick_group"] == "V-VI" for lab in r.labels]
        np.testing.assert_allclose(grp["mean"], v[sel].mean(axis=0), rtol=1e-12)
    # the ground truth's sigma_tr is in the range of the paper's Table 2 (0.3-2 mm^-1), red < green < blue
    m = np.asarray(r.translucency["table2"]["cheek"]["mean"])
    assert np.all((m > 0.2) & (m < 3.0)) and m[0] < m[1] < m[2], m
    low, high = r.translucency["lowest"], r.translucency["highest"]
    assert np.mean(low["sigma_tr"]) <= np.mean(high["sigma_tr"]) and low["face"] != high["face"]


def test_nearest_centroid_separates_fitzpatrick_groups(population_analysis):
    cls = population_analysis.albedo["classification"]
    assert cls["n_faces"] == 12 and cls["classes"] == ["I-II", "III-IV", "V-VI"]
    # measured: 0.92 (11 / 12 right) at 64^2; chance is 1/3; at most twice the errors allowed
    assert cls["accuracy"] >= 10 / 12 - 1e-9, cls
    assert sum(map(sum, cls["confusion"])) == 12
    pca = population_analysis.albedo["pca"]
    assert len(pca["scores"]) == 12 and pca["explained_variance_ratio"][0] > pca["explained_variance_ratio"][1]
