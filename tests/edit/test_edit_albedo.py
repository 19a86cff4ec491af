"""Albedo edits (Must show): towards the trait, the person kept, the matching converging, physical, round trip."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from faceskin.analysis.histograms import face_histograms, normalize_histograms
from faceskin.edit.albedo import RD_MAX, RD_MIN, finest_band_structure, match_quantiles, quantile_function
from faceskin.edit.apply import EditRequest, edit_face
from faceskin.edit.regions import face_regions_of
from faceskin.io.database import open_database

# (source face, trait): fully towards the other Fitzpatrick group
EDITS = [("tVI-0", "types-I-II", "I-II"), ("tV-1", "types-I-II", "I-II"), ("tIII-0", "types-V-VI", "V-VI"),
         ("tI-0", "types-V-VI", "V-VI")]


def _h(albedo, skin, tv):
    return normalize_histograms(face_histograms(albedo, skin, {}, tv.color_space, tv.edges)["skin"]).ravel()


@pytest.fixture(scope="module")
def edits(types_db):
    root, r = types_db
    db = open_database(root)
    out = {}
    for src, trait, _ in EDITS:
        m = db.read_face(src)
        out[src] = (m, edit_face(m, r.traits, EditRequest(traits={trait: 1.0}, seed=1)))
    return out


def test_match_quantiles_onto_its_own_quantile_function_is_near_identity():
    rng = np.random.default_rng(0)
    v = rng.normal(size=20000)
    w = match_quantiles(v, quantile_function(v))
    err = np.abs(w - v)
    # measured: 99.9 % within 0.018 of the unit spread, the worst 0.45 (the extreme sample of a sparse tail,
    # beyond the last of the 4096 quantile points)
    assert np.quantile(err, 0.999) < 0.035 and err.max() < 0.9, (np.quantile(err, 0.999), err.max())
    w = match_quantiles(v, quantile_function(rng.normal(2.0, 0.5, size=20000)))
    assert abs(w.mean() - 2.0) < 0.02 and abs(w.std() - 0.5) < 0.02
    assert np.all(np.diff(w[np.argsort(v)]) >= 0)  # monotone: the order of the texels is kept


@pytest.mark.parametrize("src,trait,group", EDITS)
def test_edit_moves_towards_the_group_and_is_classified_there(types_db, edits, src, trait, group):
    _, r = types_db
    tv = r.traits
    m, res = edits[src]
    skin = face_regions_of(m).skin
    X = normalize_histograms(r.histograms["skin"]).reshape(len(r.face_ids), -1)
    i = r.face_ids.index(src)
    mem = tv.membership[:, tv.index(trait)]
    mu, h0, h1 = X[mem].mean(axis=0), X[i], _h(res.model.albedo, skin, tv)
    # the share of the way to the group mean covered along the line to it (measured 0.66 .. 0.83)
    share = np.dot(h1 - h0, mu - h0) / np.dot(mu - h0, mu - h0)
    assert share >= 0.5, share
    from sklearn.neighbors import NearestCentroid

    labels = np.array([lab["fitzpatrick_group"] for lab in r.labels])
    keep = np.arange(len(labels)) != i
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pred = NearestCentroid().fit(X[keep], labels[keep]).predict(h1[None])[0]
    assert pred == group


@pytest.mark.parametrize("src", ["tI-1", "tII-0", "tIII-1"])
def test_edit_towards_male_moves_and_is_classified_male(types_db, src):
    """A third trait beside the two Fitzpatrick extremes: gender (the middle group III-IV minus the rest is
    near zero in location, and age correlates with type in this database)."""
    root, r = types_db
    tv = r.traits
    m = open_database(root).read_face(src)
    skin = face_regions_of(m).skin
    e = edit_face(m, tv, EditRequest(traits={"male": 1.0}, seed=1)).model
    X = normalize_histograms(r.histograms["skin"]).reshape(len(r.face_ids), -1)
    i = r.face_ids.index(src)
    mem = tv.membership[:, tv.index("male")]
    assert not mem[i]
    mu, h0, h1 = X[mem].mean(axis=0), X[i], _h(e.albedo, skin, tv)
    # measured 0.67 / 0.72 / 0.79 of the way, each labelled male by a nearest centroid trained without it
    share = np.dot(h1 - h0, mu - h0) / np.dot(mu - h0, mu - h0)
    assert share >= 0.5, share
    from sklearn.neighbors import NearestCentroid

    keep = np.arange(len(X)) != i
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert NearestCentroid().fit(X[keep], mem[keep]).predict(h1[None])[0]


@pytest.mark.parametrize("src,trait,group", EDITS)
def test_edit_keeps_the_person_and_stays_physical(types_db, edits, src, trait, group):
    tv = types_db[1].traits
    m, res = edits[src]
    e = res.model
    skin = face_regions_of(m).skin
    np.testing.assert_array_equal(e.normal, m.normal)  # no feature added: the normal map is untouched
    assert e.albedo[skin].min() >= RD_MIN and e.albedo[skin].max() <= RD_MAX
    np.testing.assert_array_equal(e.albedo[~skin], m.albedo[~skin])
    assert (e.translucency > 0).all() and (e.coeffs >= 0).all()
    from faceskin.model.energy import peak_surface_albedo

    assert peak_surface_albedo(e.coeffs, e.basis, eta=e.eta, surface_fresnel=e.surface_fresnel).max() <= 1.0
    # structure: SSIM of the finest bands (high-pass, level 0), each band at unit deviation (the edit changes
    # their amplitude on purpose), brightness channel. Measured, min over the 5 bands: 0.994 / 0.995 / 0.993 /
    # 0.981 (type I towards V-VI); its structure term 0.990 or more; the two colour channels' SSIM 0.72 or more
    # (III -> V-VI reaches Rd's lower bound on a few hundred texels)
    ssim = finest_band_structure(m.albedo, e.albedo, skin, tv.color_space, 5, standardize=True)
    assert ssim[:, 0].min() >= 0.95 and ssim.min() >= 0.6, ssim
    s = finest_band_structure(m.albedo, e.albedo, skin, tv.color_space, 5, standardize=True, term="structure")
    assert s[:, 0].min() >= 0.96, s


@pytest.mark.parametrize("src,trait,group", EDITS)
def test_histogram_matching_converges_in_every_band(edits, src, trait, group):
    _, res = edits[src]
    d = res.report["histogram_distance"]
    ratio = np.array(d["after"]) / np.array(d["before"])
    by = dict(zip(d["bands"], ratio))
    # measured over the four edits, max over the channels: image and low-pass <= 0.001, the full-resolution
    # bands <= 0.008, levels 1-2 <= 0.017, levels 3-4 (131 and 31 skin texels) <= 0.021; the bound 0.1
    assert len(ratio) == 23 and ratio.max() <= 0.05, by
    assert by["image"] <= 0.005 and by["lowpass"] <= 0.005, by


def test_the_moments_target_is_no_image_and_its_matching_stalls(types_db):
    """The per-band target (each band moved on its own) is kept for comparison: its coarse bands stay far."""
    root, r = types_db
    m = open_database(root).read_face("tV-1")
    res = edit_face(m, r.traits, EditRequest(traits={"types-I-II": 1.0}, seed=1, target="moments"))
    d = res.report["histogram_distance"]
    by = dict(zip(d["bands"], np.array(d["after"]) / np.array(d["before"])))
    # measured: levels 3-4 up to 0.45 of their distance, the full-resolution bands 0.14 (realised: 0.024, 0.008)
    assert max(v for b, v in by.items() if b[:2] in ("l3", "l4")) > 0.2, by


def test_round_trip_returns_near_the_source(types_db):
    from faceskin.edit.albedo import histogram_distance

    root, r = types_db
    tv = r.traits
    m = open_database(root).read_face("tV-1")
    skin = face_regions_of(m).skin
    there = edit_face(m, tv, EditRequest(traits={"types-I-II": 0.5}, brdf=False, translucency=False, seed=2)).model
    back = edit_face(there, tv, EditRequest(traits={"types-I-II": -0.5}, brdf=False, translucency=False, seed=3)).model

    def H(a):
        return face_histograms(a, skin, {}, tv.color_space, tv.edges)["skin"]

    h0, h1, h2 = H(m.albedo), H(there.albedo), H(back.albedo)
    away = dict(zip(tv.band_names, histogram_distance(h1, h0).max(axis=1)))
    left = dict(zip(tv.band_names, histogram_distance(h2, h0).max(axis=1)))
    # earth mover's distance in bins; measured: image 70.8 away, 0.044 left; full-resolution bands 3.1-4.3 away,
    # at most 0.060 left; mean |Rd change| 0.0003
    assert left["image"] <= 0.09 and away["image"] > 30
    assert max(v for b, v in left.items() if b == "highpass" or b.startswith("l0")) <= 0.15
    assert np.abs(back.albedo[skin] - m.albedo[skin]).mean() < 0.002


def test_a_region_edit_changes_only_that_region(types_db):
    root, r = types_db
    tv = r.traits
    m = open_database(root).read_face("tII-0")
    reg = face_regions_of(m)
    beard = reg.mask("beard")
    res = edit_face(m, tv, EditRequest(traits={"types-V-VI": 1.0}, region="beard", seed=5))
    e = res.model
    outside = ~beard
    np.testing.assert_array_equal(e.albedo[outside], m.albedo[outside])
    np.testing.assert_array_equal(e.coeffs[outside], m.coeffs[outside])
    np.testing.assert_array_equal(e.translucency[outside], m.translucency[outside])
    assert np.mean(e.albedo[beard]) < 0.8 * np.mean(m.albedo[beard])
    d = res.report["histogram_distance"]
    assert d["after"][0] <= 0.05 * d["before"][0]  # the region's image histogram reaches its target
    assert res.report["region_texels"] == int(beard.sum()) > 100
