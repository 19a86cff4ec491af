"""Half/diff coordinates and MERL binning: round trips, reciprocity, the reference vectors."""

import json

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model import halfdiff as hd


def _sph(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


@pytest.fixture(scope="module")
def vectors(refdata):
    return json.loads((refdata / "merl_index_vectors.json").read_text())


def test_reference_vectors_reproduced(vectors):
    assert vectors["N_per_channel"] == hd.N_SAMPLES
    assert vectors["dims_header"] == [hd.N_THETA_H, hd.N_THETA_D, hd.N_PHI_D]
    robust = [v for v in vectors["vectors"] if not v["fragile"]]
    assert len(robust) >= 15
    wi = _sph(np.array([v["theta_in"] for v in robust]), np.array([v["phi_in"] for v in robust]))
    wo = _sph(np.array([v["theta_out"] for v in robust]), np.array([v["phi_out"] for v in robust]))
    np.testing.assert_array_equal(hd.merl_index(wi, wo), [v["index"] for v in robust])
    th, ph, td, pd = hd.halfdiff_from_directions(wi, wo)
    for got, key in ((th, "theta_half"), (ph, "phi_half"), (td, "theta_diff"), (pd, "phi_diff")):
        np.testing.assert_allclose(got, [v[key] for v in robust], atol=1e-9)
    ch, cd, cp = hd.merl_bins_from_halfdiff(th, td, pd)
    np.testing.assert_allclose(np.stack([ch, cd, cp], 1), [v["continuous"] for v in robust], atol=1e-7)
    i, j, k = hd.bins_from_merl_index(hd.merl_index(wi, wo))
    np.testing.assert_array_equal(np.stack([i, j, k], 1), [[v["i_theta_h"], v["i_theta_d"], v["i_phi_d"]] for v in robust])


def test_fragile_vectors_land_in_a_neighbouring_bin(vectors):
    for v in (v for v in vectors["vectors"] if v["fragile"]):
        wi, wo = _sph(v["theta_in"], v["phi_in"])[None], _sph(v["theta_out"], v["phi_out"])[None]
        got = np.array(hd.bins_from_merl_index(hd.merl_index(wi, wo)))[:, 0]
        want = np.array([v["i_theta_h"], v["i_theta_d"], v["i_phi_d"]])
        diff = np.abs(got - want)
        diff[2] = min(diff[2], 180 - diff[2])  # phi_d is periodic
        assert diff.max() <= 1, (v["note"], got, want)


def test_halfdiff_round_trip():
    rng = np.random.default_rng(1)
    n = 20000
    th = rng.uniform(0, 0.5 * np.pi, n)
    td = rng.uniform(0, 0.5 * np.pi, n)
    ph = rng.uniform(-np.pi, np.pi, n)
    pd = rng.uniform(-np.pi, np.pi, n)
    wi, wo = hd.directions_from_halfdiff(th, ph, td, pd)
    np.testing.assert_allclose(np.linalg.norm(wi, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(wo, axis=1), 1, atol=1e-12)
    back = hd.halfdiff_from_directions(wi, wo)
    for a, b in zip(back, (th, ph, td, pd)):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_directions_round_trip():
    rng = np.random.default_rng(2)
    wi = rng.normal(size=(5000, 3))
    wo = rng.normal(size=(5000, 3))
    wi[:, 2] = np.abs(wi[:, 2])
    wo[:, 2] = np.abs(wo[:, 2])
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    wi2, wo2 = hd.directions_from_halfdiff(*hd.halfdiff_from_directions(wi, wo))
    np.testing.assert_allclose(wi2, wi, atol=1e-9)
    np.testing.assert_allclose(wo2, wo, atol=1e-9)


def test_reciprocity_same_bin():
    rng = np.random.default_rng(3)
    wi = _sph(rng.uniform(0, 1.5, 50000), rng.uniform(-np.pi, np.pi, 50000))
    wo = _sph(rng.uniform(0, 1.5, 50000), rng.uniform(-np.pi, np.pi, 50000))
    a, b = hd.merl_index(wi, wo), hd.merl_index(wo, wi)
    # swapping maps phi_d -> phi_d + pi; equal bins except within float noise of a bin edge
    _, _, pd = hd.halfdiff_from_directions(wi, wo)[1:]
    cp = hd.merl_bins_from_halfdiff(0 * pd, 0 * pd, pd)[2]
    near_edge = np.abs(cp - np.round(cp)) < 1e-6
    assert np.mean(a == b) > 0.9999
    assert np.all((a == b) | near_edge)


def test_isotropy_rotating_both_directions_keeps_the_bin():
    rng = np.random.default_rng(4)
    wi = _sph(rng.uniform(0, 1.4, 2000), rng.uniform(-np.pi, np.pi, 2000))
    wo = _sph(rng.uniform(0, 1.4, 2000), rng.uniform(-np.pi, np.pi, 2000))
    c, s = np.cos(0.7), np.sin(0.7)
    rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    th, _, td, pd = hd.halfdiff_from_directions(wi, wo)
    th2, _, td2, pd2 = hd.halfdiff_from_directions(wi @ rz.T, wo @ rz.T)
    np.testing.assert_allclose(th2, th, atol=1e-9)
    np.testing.assert_allclose(td2, td, atol=1e-9)
    np.testing.assert_allclose(np.angle(np.exp(1j * (pd2 - pd))), 0, atol=1e-9)


def test_bin_centres_map_back_to_their_own_index():
    wi, wo = hd.merl_bin_directions(phi_h=0.3)
    idx = hd.merl_index(wi, wo)
    assert idx.shape == (hd.N_SAMPLES,)
    np.testing.assert_array_equal(idx, np.arange(hd.N_SAMPLES))


def test_bins_index_round_trip_and_errors():
    idx = np.array([0, 1, 179, 180, 16199, 16200, hd.N_SAMPLES - 1])
    np.testing.assert_array_equal(hd.merl_index_from_bins(*hd.bins_from_merl_index(idx)), idx)
    with pytest.raises(InputError):
        hd.bins_from_merl_index([hd.N_SAMPLES])
    with pytest.raises(InputError):
        hd.merl_index(np.zeros((3, 2)), np.zeros((3, 2)))
