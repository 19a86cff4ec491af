"""The angular factors of subsurface light (model.angular) against fresh Monte Carlo and their own identities."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model import angular, bssrdf
from faceskin.model.fresnel import diffuse_fresnel_reflectance_exact, fresnel_transmittance
from faceskin.synth.transport import simulate_beam

SKIN_ALPHAS = (0.7, 0.86, 0.93, 0.98, 0.995)


def test_gain_is_one_at_normal_incidence_and_grows_towards_grazing():
    a = np.array(SKIN_ALPHAS)[:, None]
    mu = np.array([1.0, 0.87, 0.6, 0.34, 0.1])
    g = angular.incidence_gain(a, mu)
    np.testing.assert_allclose(g[:, 0], 1.0, atol=1e-12)
    assert np.all(np.diff(g, axis=1) > 0.0)
    # less light is lost at high albedo, so the gain is smaller there
    assert np.all(np.diff(g[:, -1]) < 0.0)


def test_exit_shape_leaves_the_entered_light_in_the_same_total():
    # 2 ∫ Ft(mu) b(mu) mu dmu = 1 - F_dr,ext: the exit shape redistributes, it does not add
    mu = np.linspace(0.0, 1.0, 4001)
    w = fresnel_transmittance(mu, 1.3) * mu
    c = 1.0 - diffuse_fresnel_reflectance_exact(1.3, inside=False)
    for a in (0.5, *SKIN_ALPHAS):
        total = 2.0 * np.trapezoid(angular.exit_shape(a, mu) * w, mu)
        assert total == pytest.approx(c, rel=1e-4)


@pytest.mark.parametrize(("alpha", "cos_i"), [(0.95, 0.342), (0.8, 0.5)])
def test_gain_agrees_with_a_fresh_random_walk_between_the_nodes(alpha, cos_i):
    # cosines and albedos off the table's nodes, other seeds: the table's interpolation against new paths.
    # Measured: within 0.5 % (1.5 s.e.); tolerance 1.2 %
    normal = simulate_beam(alpha, cos_i=1.0, n_paths=200_000, seed=11)
    oblique = simulate_beam(alpha, cos_i=cos_i, n_paths=200_000, seed=12)
    ratio = oblique.total / normal.total
    assert float(angular.incidence_gain(alpha, cos_i)) == pytest.approx(ratio, rel=0.012)


def test_exit_shape_agrees_with_a_fresh_random_walk():
    # the exitant radiance of a normal beam binned by exit cosine, over what Ft(mu_o) predicts.
    # Measured: within 1.5 % per bin of width 1/8 above mu = 0.125; tolerance 3 %
    t = simulate_beam(0.9, n_paths=400_000, seed=21, n_cos=8)
    mu = np.linspace(0.0, 1.0, 8001)
    w = fresnel_transmittance(mu, 1.3) * mu
    e = t.cos_edges
    pred_ft = np.array([np.trapezoid(w[(mu >= lo) & (mu <= hi)], mu[(mu >= lo) & (mu <= hi)])
                        for lo, hi in zip(e[:-1], e[1:])])
    pred_b = np.array([np.trapezoid((w * angular.exit_shape(0.9, mu))[(mu >= lo) & (mu <= hi)],
                                    mu[(mu >= lo) & (mu <= hi)]) for lo, hi in zip(e[:-1], e[1:])])
    got = t.angle_fraction / t.angle_fraction.sum()
    np.testing.assert_allclose((pred_b / pred_b.sum())[1:], got[1:], rtol=0.03)
    # and Ft alone is measurably worse at grazing exit: the shape is there to be found
    assert abs((pred_ft / pred_ft.sum())[1] / got[1] - 1.0) > 0.03


def test_mean_gain_is_the_hemispherical_mean():
    mu = np.linspace(0.0, 1.0, 4001)
    w = fresnel_transmittance(mu, 1.3) * mu
    for a in SKIN_ALPHAS:
        direct = np.trapezoid(angular.incidence_gain(a, mu) * w, mu) / np.trapezoid(w, mu)
        assert float(angular.mean_incidence_gain(a)) == pytest.approx(direct, rel=1e-4)


def test_angular_weighting_needs_the_albedo_and_its_eta():
    with pytest.raises(InputError, match="alpha_prime"):
        bssrdf.directional_weight(1.0, 1.0, 1.3, "angular")
    with pytest.raises(InputError, match="eta"):
        angular.incidence_gain(0.9, 0.5, eta=1.4)
    w = bssrdf.directional_weight(0.5, 0.8, 1.3, "angular", alpha_prime=0.9)
    n = bssrdf.directional_weight(0.5, 0.8, 1.3, "normalized")
    assert float(w / n) == pytest.approx(float(angular.incidence_gain(0.9, 0.5) * angular.exit_shape(0.9, 0.8)))


def test_angular_albedo_inverts_the_mean_gain():
    rd = np.array([0.55, 0.35, 0.25])
    a = bssrdf.get("pbd").reduced_albedo_from_rd(rd)
    estimate = rd * angular.mean_incidence_gain(a)
    np.testing.assert_allclose(bssrdf.angular_albedo(estimate, "pbd"), rd, rtol=1e-4)


def test_a_damaged_table_names_the_file(tmp_path):
    from faceskin.errors import FileFormatError

    bad = tmp_path / "bad.npz"
    np.savez(bad, rho=np.array([0.5]))
    with pytest.raises(FileFormatError, match="bad.npz"):
        angular.load_table(bad)


def test_sample_factors_are_gain_times_exit_shape():
    rng = np.random.default_rng(4)
    alpha = rng.uniform(0.5, 0.999, (7, 3))
    index = rng.integers(0, 7, 500)
    ci, co = rng.uniform(-0.1, 1.0, 500), rng.uniform(-0.1, 1.0, 500)
    got = angular.sample_factors(alpha, index, ci, co)
    a = alpha[index]
    want = angular.incidence_gain(a, np.clip(ci, 0, 1)[:, None]) * angular.exit_shape(a, np.clip(co, 0, 1)[:, None])
    np.testing.assert_allclose(got, want, rtol=1e-12)
    with pytest.raises(InputError, match="index"):
        angular.sample_factors(alpha, index + 7, ci, co)
