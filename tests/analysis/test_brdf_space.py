"""BRDF space: NMF curves level off where the data's rank says, NMF expansion renders the same BRDF, Fresnel."""

from __future__ import annotations

import dataclasses

import numpy as np

from faceskin.analysis.brdf_space import (error_envelope, full_basis_coefficients, level_off_k, nmf_relative_errors,
                                          render_brdf_spheres)
from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database
from faceskin.fit.basis import nmf_basis
from faceskin.io.database import open_database
from faceskin.model.brdf import BRDFBasis
from faceskin.model.fresnel import fresnel_reflectance
from faceskin.model.halfdiff import N_SAMPLES
from faceskin.synth.traits import CONDITIONS, Traits

from .conftest import N_BASIS, small_subject


def _rank2_maps(rng, H, shape):
    """Coefficient maps ``W H`` with random non-negative ``W`` (H, W, 2): rank 2 by construction."""
    W = rng.uniform(0.0, 1.0, (*shape, H.shape[0]))
    return np.ascontiguousarray((W @ H).astype(np.float32))


def test_one_face_levels_off_before_a_multi_condition_database(tmp_path):
    # dataset A by construction: one identity under four conditions, each condition's coefficients of rank 2
    # over its own pair of basis BRDFs (rows of H), so a face has rank 2 and the database rank 8
    rng = np.random.default_rng(3)
    base = small_subject(Traits(31, "male", "II"), seed=5)
    db = open_database(tmp_path / "db", create=True)
    for c, condition in enumerate(CONDITIONS[:4]):
        H = np.zeros((2, N_BASIS))
        H[0, 2 * c], H[1, 2 * c + 1] = 1.0, 1.0
        H += rng.uniform(0.0, 0.05, H.shape)
        m = dataclasses.replace(base, coeffs=_rank2_maps(rng, H, base.coeffs.shape[:2]))
        t = Traits(31, "male", "II", condition)
        db.add_face(f"c{c}", m, traits=t.to_dict(), via="ground-truth", seeds={"subject": 5})
    r = analyze_database(tmp_path / "db", AnalysisOptions(progress=False, nmf_max_points=3000, sphere_size=32))
    assert r.brdf["points_per_face"] == 5000  # one identity, several conditions: dataset A's figure
    one, full = r.brdf["nmf_curves"]["one face (c0)"], r.brdf["nmf_curves"]["database"]
    for c in (one, full):
        e = np.asarray(c["relative_error"])
        assert np.all(np.diff(e) <= 0.02 * e[0] + 1e-12), e  # non-increasing up to local optima
        assert e[-1] < 0.01  # exact rank; measured 0.0005 (face) and 0.003-0.004 (database) at sklearn tol 1e-4
    # measured: one face levels off at 2, the database at 8
    assert one["level_off_k"] == 2 and 6 <= full["level_off_k"] <= 8, (one, full)
    assert one["level_off_k"] <= full["level_off_k"]
    # the conditions' average BRDFs differ: each is over its own pair of basis BRDFs
    avg = r.brdf["averages"]["condition"]
    assert sorted(avg) == sorted(CONDITIONS[:4])
    assert [int(np.argmax(avg[c])) // 2 for c in CONDITIONS[:4]] == [0, 1, 2, 3]


def test_level_off_rule_and_envelope():
    ks = np.arange(1, 7)
    assert level_off_k(ks, [1.0, 0.5, 0.1, 0.105, 0.1, 0.1]) == 3
    assert level_off_k(ks, [1.0, 0.5, 0.3, 0.2, 0.1, 0.0]) == 6
    assert level_off_k(ks, [0.0] * 6) == 1
    np.testing.assert_array_equal(error_envelope([3, 1, 2, 0.5]), [3, 1, 1, 0.5])
    X = np.random.default_rng(0).uniform(0, 1, (200, 1)) * np.random.default_rng(1).uniform(0, 1, (1, 6))
    assert nmf_relative_errors(X, (1, 2))[0] < 1e-6  # rank 1


def test_nmf_expansion_renders_the_same_brdf_and_fresnel_is_the_models():
    rng = np.random.default_rng(7)
    full = BRDFBasis(rng.uniform(0.0, 1.0, (N_SAMPLES, 5)).astype(np.float32), tuple("abcde"), "cube-root")
    H = rng.uniform(0.0, 1.0, (2, 5))
    H /= H.sum(axis=1, keepdims=True)
    small = nmf_basis(H, full)
    w = np.array([[0.7, 0.2], [0.1, 0.9]])
    x, names, space = full_basis_coefficients(w, small)
    assert names == tuple("abcde") and space == "cube-root"
    np.testing.assert_allclose(x, w @ H)
    a = render_brdf_spheres(small, w, eta=1.3, surface_fresnel=True, size=24)
    b = render_brdf_spheres(full, x, eta=1.3, surface_fresnel=True, size=24)
    np.testing.assert_allclose(a, b, rtol=2e-5, atol=1e-7)  # float32 combined tables
    no_fr = render_brdf_spheres(full, x, eta=1.3, surface_fresnel=False, size=24, light_dirs=[(0.0, 0.0, 1.0)])
    fr = render_brdf_spheres(full, x, eta=1.3, surface_fresnel=True, size=24, light_dirs=[(0.0, 0.0, 1.0)])
    g = (np.arange(24) + 0.5) / 12 - 1.0
    xx, yy = np.meshgrid(g, -g)
    inside = xx ** 2 + yy ** 2 < 1.0
    cos = np.sqrt(1.0 - xx[inside] ** 2 - yy[inside] ** 2)
    np.testing.assert_allclose(fr[0, 0][inside], no_fr[0, 0][inside] * fresnel_reflectance(cos, 1.3), rtol=1e-9)
