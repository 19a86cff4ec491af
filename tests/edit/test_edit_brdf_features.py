"""BRDF and translucency edits (dataset A), the energy bound, local features."""

from __future__ import annotations

import numpy as np
import pytest

from faceskin.analysis.trait_vectors import nmf_coefficients
from faceskin.edit.apply import EditRequest, edit_face
from faceskin.edit.features import FeatureSpec, add_features, parse_features
from faceskin.edit.regions import face_landmarks, face_regions_of
from faceskin.errors import InputError
from faceskin.io.database import open_database
from faceskin.model.brdf import directional_albedo
from faceskin.model.energy import ENERGY_THETAS, energy_project, peak_surface_albedo
from faceskin.model.fresnel import fresnel_reflectance


@pytest.mark.parametrize("trait", ["sweat", "lotion", "powder"])
def test_brdf_edit_moves_mean_nmf_coefficients_towards_the_condition(a_db, trait):
    root, r = a_db
    tv = r.traits
    m = open_database(root).read_face("a-normal")
    res = edit_face(m, tv, EditRequest(traits={trait: 1.0}, albedo=False))
    skin = face_regions_of(m).skin
    w0 = nmf_coefficients(tv, m.coeffs[skin]).mean(axis=0)
    w1 = nmf_coefficients(tv, res.model.coeffs[skin]).mean(axis=0)
    goal = tv.nmf_face_means[tv.face_ids.index(f"a-{trait}")]
    # the share of the way to the condition's face along the line to it (measured 0.78 / 0.77 / 0.83)
    share = np.dot(w1 - w0, goal - w0) / np.dot(goal - w0, goal - w0)
    assert share >= 0.5, share
    e = res.model
    assert (e.coeffs >= 0).all()
    assert peak_surface_albedo(e.coeffs, e.basis, eta=e.eta, surface_fresnel=e.surface_fresnel).max() <= 1.0
    np.testing.assert_array_equal(e.normal, m.normal)
    np.testing.assert_array_equal(e.albedo, m.albedo)


def test_energy_projection_caps_and_leaves_the_rest(a_db):
    root, _ = a_db
    m = open_database(root).read_face("a-sweat")
    c = np.asarray(m.coeffs, dtype=np.float64).reshape(-1, m.basis.n_basis)[:500]
    kw = dict(eta=m.eta, surface_fresnel=m.surface_fresnel)
    big = c * 50.0
    out, n = energy_project(big, m.basis, **kw)
    peak = peak_surface_albedo(out, m.basis, **kw)
    assert n > 0 and peak.max() <= 1.0 and peak[peak > 0].max() > 0.99
    same, n0 = energy_project(c, m.basis, **kw)
    np.testing.assert_allclose(same, c.astype(np.float32), rtol=0, atol=0) if n0 == 0 else None
    # one basis BRDF: the peak is Fr(theta) a_k(theta) maximised over theta
    k = 2
    a = directional_albedo(m.basis, ENERGY_THETAS, n=48)[:, k]
    fr = fresnel_reflectance(np.cos(ENERGY_THETAS), m.eta) if m.surface_fresnel else 1.0
    e = np.eye(m.basis.n_basis)[k]
    np.testing.assert_allclose(peak_surface_albedo(e, m.basis, **kw), (fr * a).max(), rtol=1e-9)
    # cube-root space: the Minkowski bound is above the exact value, and equal for a single BRDF
    cube = m.basis.to_space("cube-root")
    x = np.abs(np.random.default_rng(0).normal(size=(20, m.basis.n_basis))) * 0.3
    exact = peak_surface_albedo(x, cube, exact=True, **kw)
    bound = peak_surface_albedo(x, cube, exact=False, **kw)
    assert np.all(bound >= exact * (1 - 1e-6)) and np.all(exact > 0)
    np.testing.assert_allclose(peak_surface_albedo(e, cube, exact=True, **kw),
                               peak_surface_albedo(e, cube, exact=False, **kw), rtol=2e-2)
    capped, _ = energy_project(x * 20, cube, **kw)
    assert peak_surface_albedo(capped, cube, **kw).max() <= 1.0


def test_translucency_by_trait_and_scale_stays_positive(a_db):
    from faceskin.analysis.trait_vectors import sigma_tr_ratio

    root, r = a_db
    tv = r.traits
    m = open_database(root).read_face("a-normal")
    res = edit_face(m, tv, EditRequest(traits={"hot": 1.0}, albedo=False, brdf=False,
                                       translucency_scale=(2.0, 1.0, 0.5)))
    t0, t1 = m.translucency, res.model.translucency
    reg = face_regions_of(m)
    assert (t1 > 0).all()
    ratio = t1 / t0
    scale = np.array([2.0, 1.0, 0.5])
    # deep in a Table 2 region: that region's own trait difference; away from them: the whole skin's
    fore = reg.skin & (reg.weights["forehead"] > 0.9)
    other = reg.skin & (reg.weights["cheeks"] + reg.weights["forehead"] + reg.weights["neck"] < 0.01)
    assert fore.sum() > 20 and other.sum() > 20
    want = scale / sigma_tr_ratio(tv, {"hot": 1.0}, "forehead")
    assert np.abs(want - scale / sigma_tr_ratio(tv, {"hot": 1.0}, "skin")).max() > 0.05  # the regions differ here
    np.testing.assert_allclose(ratio[fore].mean(0), want, rtol=0.015)
    np.testing.assert_allclose(ratio[other].mean(0), scale / sigma_tr_ratio(tv, {"hot": 1.0}, "skin"), rtol=1e-4)


def test_features_change_albedo_normals_and_oil_only_where_drawn(a_db):
    root, _ = a_db
    m = open_database(root).read_face("a-normal")
    spec = FeatureSpec(freckles=60, moles=4, follicles=0.8)
    maps, counts = add_features(m, spec, landmarks=face_landmarks(m), seed=3)
    assert counts["freckles"] > 20 and counts["moles"] >= 1 and counts["follicles"] > 100
    changed_albedo = np.any(maps["albedo"] != m.albedo, axis=-1)
    changed_normal = np.any(maps["normal"] != m.normal, axis=-1)
    assert 0 < counts["changed_normals"] == changed_normal.sum() < changed_albedo.size
    assert changed_normal.sum() < changed_albedo.sum()  # freckles and stubble tint but do not bend
    np.testing.assert_allclose(np.linalg.norm(maps["normal"], axis=-1), 1.0, atol=1e-5)
    assert (maps["coeffs"] <= m.coeffs + 1e-7).all() and (maps["coeffs"] >= 0).all()  # less oil, never more
    assert (maps["coeffs"] < m.coeffs - 1e-7).any()
    skin = face_regions_of(m).skin
    assert maps["albedo"][skin].min() > 0 and maps["albedo"].max() < 1
    # the region: features only inside it
    reg = face_regions_of(m).mask("beard")
    maps2, _ = add_features(m, FeatureSpec(moles=30), landmarks=face_landmarks(m), region_weight=reg, seed=3)
    moved = np.any(maps2["albedo"] != m.albedo, axis=-1)
    from scipy.ndimage import binary_dilation

    assert moved.any() and not (moved & ~binary_dilation(reg, iterations=4)).any()


def test_parse_features():
    s = parse_features("freckles=200,moles=3,follicles=0.6")
    assert (s.freckles, s.moles, s.follicles) == (200, 3, 0.6)
    with pytest.raises(InputError, match="features: freckles=N, moles=N, follicles=N"):
        parse_features("warts=3")
    with pytest.raises(InputError, match=r"beard strength in \[0, 1\]"):
        parse_features("follicles=2")
