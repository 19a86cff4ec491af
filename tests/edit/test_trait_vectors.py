"""Trait vectors: the labels, the lossless PCA difference, the quantile vectors, traits.npz, the weight checks."""

from __future__ import annotations

import json

import numpy as np
import pytest

from faceskin.analysis import trait_vectors as T
from faceskin.analysis.histograms import normalize_histograms
from faceskin.errors import InputError


def test_labels_cover_types_groups_gender_and_age_bands(types_db):
    _, r = types_db
    tv = r.traits
    for name in ("type-I", "type-VI", "types-I-II", "types-V-VI", "male", "female", "age-20s", "age-60s"):
        assert name in tv.names
    m = tv.membership
    assert m.shape == (12, len(tv.names)) and np.all(m.sum(axis=0) >= 1) and np.all(m.sum(axis=0) <= 11)
    assert m[:, tv.index("type-VI")].sum() == 2 and m[:, tv.index("types-V-VI")].sum() == 4


def test_pca_trait_vector_is_the_difference_of_group_means(types_db):
    _, r = types_db
    tv = r.traits
    X = normalize_histograms(r.histograms["skin"])
    for name in ("types-V-VI", "female", "age-30s"):
        mem = tv.membership[:, tv.index(name)]
        want = X[mem].mean(axis=0) - X[~mem].mean(axis=0)
        got = T.delta_histogram(tv, {name: 1.0})
        np.testing.assert_allclose(got, want, atol=1e-9 * np.abs(want).max() + 1e-12)
    # the quantile vector of the darker group moves the image band's quantiles (channel 0: the brightness axis)
    dq = T.delta_quantiles(tv, {"types-V-VI": 1.0})
    assert abs(dq[:, 0, 0].mean()) > 10.0, dq[:, 0, 0].mean()


def test_nmf_vectors_are_group_differences_of_projected_face_means(a_db):
    _, r = a_db
    tv = r.traits
    assert tv.nmf_components.shape[1] == len(tv.basis_names) and (tv.nmf_components >= 0).all()
    assert (tv.nmf_face_means >= 0).all()
    for name in ("sweat", "lotion"):
        mem = tv.membership[:, tv.index(name)]
        np.testing.assert_allclose(tv.nmf_vectors[tv.index(name)],
                                   tv.nmf_face_means[mem].mean(0) - tv.nmf_face_means[~mem].mean(0), atol=1e-12)


def test_traits_npz_round_trips_and_analysis_json_lists_them(types_db):
    root, r = types_db
    tv = T.read_trait_vectors(root / "analysis" / "traits.npz")
    assert tv.names == r.traits.names and tv.face_ids == r.traits.face_ids
    for region, p in r.traits.pca.items():
        for k, v in p.items():
            np.testing.assert_array_equal(tv.pca[region][k], v)
    np.testing.assert_array_equal(tv.edges, r.traits.edges)
    np.testing.assert_array_equal(tv.color_space.matrix, r.traits.color_space.matrix)
    doc = json.loads((root / "analysis" / "analysis.json").read_text())
    assert doc["traits"]["file"] == "traits.npz" and doc["traits"]["traits"]["type-VI"]["n_with"] == 2


def test_weights_are_checked(types_db):
    tv = types_db[1].traits
    with pytest.raises(InputError, match="unknown trait 'asian'.*type-VI"):
        T.check_trait_weights({"asian": 0.5}, tv.names)
    with pytest.raises(InputError, match=r"outside \[-1, 1\]"):
        T.check_trait_weights({"male": 1.5}, tv.names)
    with pytest.raises(InputError, match="sum to 1.2"):
        T.check_trait_weights({"male": 0.6, "type-I": -0.6}, tv.names)
    assert T.check_trait_weights({"male": 0.5, "type-I": -0.5}, tv.names) == {"male": 0.5, "type-I": -0.5}


def test_histogram_quantiles_invert_the_cdf():
    h = np.zeros((256, 1, 3))
    h[100:110] = 1.0
    q = T.histogram_quantiles(h)
    assert q.shape == h.shape
    p = (np.arange(256) + 0.5) / 256
    np.testing.assert_allclose(q[:, 0, 1], 100.0 + 10.0 * p, atol=1e-6)  # uniform over bins 100..109


def test_moment_vectors_are_group_differences_of_location_and_log_scale(types_db):
    _, r = types_db
    tv = r.traits
    loc, log_scale = T.quantile_moments(r.histograms["skin"])
    Q = T.histogram_quantiles(r.histograms["skin"])
    np.testing.assert_allclose(loc, Q.mean(axis=1), atol=1e-12)
    np.testing.assert_allclose(np.exp(log_scale), Q.std(axis=1), rtol=1e-12)
    for name in ("types-V-VI", "female"):
        mem = tv.membership[:, tv.index(name)]
        dm, ds = T.delta_moments(tv, {name: 0.5})
        np.testing.assert_allclose(dm, 0.5 * (loc[mem].mean(0) - loc[~mem].mean(0)), atol=1e-9)
        np.testing.assert_allclose(ds, 0.5 * (log_scale[mem].mean(0) - log_scale[~mem].mean(0)), atol=1e-9)
    dm, ds = T.delta_moments(tv, {"types-V-VI": 1.0})
    # the darker group: the brightness image band lower by many bins and its spread narrower
    assert dm[0, 0] < -10.0 and ds[0, 0] < -0.2, (dm[0, 0], ds[0, 0])
    empty = np.zeros((2, 256, 1, 3))
    empty[0, 10] = 1.0
    lo, ls = T.quantile_moments(empty)
    assert np.isnan(lo[1]).all() and np.isfinite(lo[0]).all() and np.isnan(ls[1]).all()


def test_an_older_traits_file_asks_for_the_analysis_again(tmp_path):
    p = tmp_path / "traits.npz"
    np.savez(p, format=np.array("faceskin.traits/1"))
    with pytest.raises(InputError, match=r"faceskin\.traits/1.*run `faceskin analyze`"):
        T.read_trait_vectors(p)
