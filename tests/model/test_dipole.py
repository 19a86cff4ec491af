"""Dipole: profile vs. closed form by quadrature, inverse, conversions, profile fit, refdata."""

import json

import numpy as np
import pytest
from scipy.integrate import quad

from faceskin.errors import FaceskinError, InputError
from faceskin.model.dipole import (
    ProfileFit,
    coefficients_from_rd_translucency,
    fit_profile,
    radial_profile,
    rd_profile_scalar,
    rd_translucency_from_coefficients,
    reduced_albedo,
    reduced_albedo_from_rd,
    sigma_tr,
    total_diffuse_reflectance,
)
from faceskin.model.fresnel import A

# Weyrich et al. 2006 Table 2 (cheek means, mm^-1) with a skin-like diffuse albedo Rd per channel
SKIN_SIGMA_TR = np.array([0.5572, 0.9751, 1.5494])
SKIN_RD = np.array([0.6, 0.4, 0.3])
FIBRES_MM = np.linspace(0.3, 8.0, 28)  # 28 detector fibres in a line, ~0.29 mm apart


@pytest.fixture(scope="module")
def ref(refdata):
    return json.loads((refdata / "dipole_reference.json").read_text())


@pytest.fixture(scope="module")
def skin():
    return coefficients_from_rd_translucency(SKIN_RD, 1.0 / SKIN_SIGMA_TR)


# ----------------------------------------------------------------------------
# closed form and reference data
# ----------------------------------------------------------------------------
def test_refdata_closed_form_rd(ref):
    for alpha, rd in ref["total_rd_closed_form"].items():
        assert float(total_diffuse_reflectance(float(alpha), ref["eta"])) == pytest.approx(rd, rel=1e-13)


def test_refdata_materials(ref):
    """Each material's alpha' and Rd from its (sigma_s', sigma_a), to 1e-12 relative."""
    eta = ref["eta"]
    for name, m in ref["materials_mm_inv"].items():
        s, a = np.array(m["sigma_s_prime"]), np.array(m["sigma_a"])
        np.testing.assert_allclose(reduced_albedo(s, a), m["alpha_prime"], rtol=1e-12, err_msg=name)
        rd, tr = rd_translucency_from_coefficients(s, a, eta)
        np.testing.assert_allclose(rd, m["Rd"], rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(
            total_diffuse_reflectance(np.array(m["alpha_prime"]), eta), m["Rd"], rtol=1e-12, err_msg=name
        )
        with np.errstate(divide="ignore"):
            np.testing.assert_allclose(tr, 1.0 / np.sqrt(3 * a * (a + s)), rtol=1e-14, err_msg=name)


def test_refdata_materials_inverse(ref):
    """(Rd, 1/sigma_tr) -> (sigma_s', sigma_a) recovers the published coefficients (absorbing ones)."""
    eta = ref["eta"]
    for name, m in ref["materials_mm_inv"].items():
        s, a = np.array(m["sigma_s_prime"]), np.array(m["sigma_a"])
        if np.any(a == 0.0):
            continue  # Spectralon: no absorption, see test_rd_one_is_not_invertible_to_coefficients
        np.testing.assert_allclose(reduced_albedo_from_rd(m["Rd"], eta), m["alpha_prime"], rtol=1e-12)
        s2, a2 = coefficients_from_rd_translucency(m["Rd"], 1.0 / sigma_tr(s, a), eta)
        np.testing.assert_allclose(s2, s, rtol=1e-9, err_msg=name)
        np.testing.assert_allclose(a2, a, rtol=1e-9, err_msg=name)


def test_non_absorbing_medium(ref):
    m = ref["materials_mm_inv"]["Spectralon"]
    rd, tr = rd_translucency_from_coefficients(m["sigma_s_prime"], m["sigma_a"])
    np.testing.assert_array_equal(rd, m["Rd"])
    assert np.all(np.isinf(tr))
    assert float(total_diffuse_reflectance(1.0)) == 1.0 and float(total_diffuse_reflectance(0.0)) == 0.0


def _integrate_profile(sigma_s_prime, sigma_a, eta=1.3):
    """∫ Rd(r) 2 pi r dr by quad in u = ln r, split at the profile's length scales."""
    sigma_t_prime = sigma_s_prime + sigma_a
    zr = 1.0 / sigma_t_prime
    zv = zr * (1.0 + 4.0 / 3.0 * float(A(eta)))
    s_tr = float(sigma_tr(sigma_s_prime, sigma_a))
    r_hi = zv + 80.0 / s_tr if s_tr > 0 else 1e9 * zv  # e^-80 tail, or 1/r^3 tail ~ 1e-9
    scales = [zr, zv] + ([1.0 / s_tr, 10.0 / s_tr, 30.0 / s_tr] if s_tr > 0 else [1e3 * zv, 1e6 * zv])
    knots = np.log(sorted([1e-7 * zr] + [x for x in scales if x < r_hi] + [r_hi]))

    def f(u):
        r = np.exp(u)
        return float(radial_profile(r, sigma_s_prime, sigma_a, eta)) * 2.0 * np.pi * r * r

    total = 0.0
    for lo, hi in zip(knots[:-1], knots[1:]):
        val, _ = quad(f, lo, hi, epsabs=0.0, epsrel=1e-12, limit=200)
        total += val
    return total


@pytest.mark.parametrize("alpha_prime", [0.05, 0.2, 0.5, 0.8, 0.95, 0.99, 0.999])
@pytest.mark.parametrize("sigma_t_prime", [0.5, 3.0])
def test_profile_integrates_to_closed_form(alpha_prime, sigma_t_prime):
    s, a = alpha_prime * sigma_t_prime, (1.0 - alpha_prime) * sigma_t_prime
    numeric = _integrate_profile(s, a)
    closed = float(total_diffuse_reflectance(alpha_prime))
    assert numeric == pytest.approx(closed, rel=1e-4)  # measured: <= 1e-10
    assert numeric == pytest.approx(closed, rel=1e-9)


def test_profile_of_non_absorbing_medium_integrates_to_one():
    assert _integrate_profile(2.0, 0.0) == pytest.approx(1.0, rel=1e-7)


def test_profile_broadcast_and_numba_scalar():
    s, a = np.array([0.74, 0.88, 1.01]), np.array([0.032, 0.17, 0.48])  # Jensen's Skin1
    r = np.linspace(0.0, 10.0, 41)
    prof = radial_profile(r[:, None], s, a)
    assert prof.shape == (41, 3) and np.all(prof > 0)
    a_coef = float(A(1.3))
    scalar = np.array([[rd_profile_scalar(ri, s[c], a[c], a_coef) for c in range(3)] for ri in r])
    np.testing.assert_allclose(prof, scalar, rtol=1e-13)
    # a monotone fall-off with distance, faster for the more absorbing channel
    assert np.all(np.diff(prof, axis=0) < 0)
    assert prof[-1, 0] / prof[0, 0] > prof[-1, 2] / prof[0, 2]


def test_profile_at_r0_closed_form():
    """Rd(0) = alpha'/(4 pi) sum_z (1 + sigma_tr z) e^{-sigma_tr z} / z^2 for z = zr, zv."""
    s, a = 1.2, 0.05
    st = s + a
    zr, zv = 1.0 / st, (1.0 + 4.0 / 3.0 * float(A(1.3))) / st
    s_tr = np.sqrt(3 * a * st)
    expected = (s / st) / (4 * np.pi) * sum((1 + s_tr * z) * np.exp(-s_tr * z) / z**2 for z in (zr, zv))
    assert float(radial_profile(0.0, s, a)) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize(
    "args, match",
    [
        ((-0.1, 1.0, 0.1), "r_mm"),
        ((np.nan, 1.0, 0.1), "r_mm"),
        ((1.0, -1.0, 0.1), "sigma_s_prime"),
        ((1.0, 1.0, np.inf), "sigma_a"),
        ((1.0, 0.0, 0.0), "extinction"),
        ((np.ones(4), np.ones(3), 0.1), "broadcast"),
    ],
)
def test_profile_bad_input(args, match):
    with pytest.raises(InputError, match=match):
        radial_profile(*args)


# ----------------------------------------------------------------------------
# the inverse alpha'(Rd)
# ----------------------------------------------------------------------------
ALPHA_GRID = np.unique(
    np.concatenate(
        [
            np.linspace(0.0, 1.0, 20001),
            np.geomspace(1e-12, 1e-2, 500),  # near 0
            1.0 - np.geomspace(1e-15, 1e-2, 500),  # near 1
        ]
    )
)


@pytest.mark.parametrize("eta", [1.3, 1.0, 1.5, 0.8])
def test_closed_form_strictly_increasing(eta):
    rd = total_diffuse_reflectance(ALPHA_GRID[ALPHA_GRID < 1.0 - 1e-13], eta)
    assert np.all(np.diff(rd) > 0.0)
    assert rd[0] == 0.0 and rd[-1] < 1.0


@pytest.mark.parametrize("eta", [1.3, 1.0, 1.5, 0.8])
def test_inverse_round_trip(eta):
    back = reduced_albedo_from_rd(total_diffuse_reflectance(ALPHA_GRID, eta), eta)
    err = np.abs(back - ALPHA_GRID)
    assert err.max() < 1e-7  # the brief's requirement; measured: 4.4e-16
    assert err.max() < 1e-14
    small = ALPHA_GRID < 1e-2
    assert np.max(err[small] / ALPHA_GRID[small].clip(1e-300)) < 1e-13  # relative precision near 0
    assert np.all(np.diff(back) >= 0.0)


def test_inverse_forward_round_trip():
    rd = np.random.default_rng(7).random(20000) * 0.999
    back = total_diffuse_reflectance(reduced_albedo_from_rd(rd))
    # above Rd ~ 0.999 alpha' (stored in float64) no longer resolves Rd: dRd/dalpha' -> inf
    np.testing.assert_allclose(back, rd, rtol=1e-11, atol=0)


def test_inverse_broadcasts_over_eta():
    rd = np.array([[0.1], [0.5], [0.9]])
    eta = np.array([1.2, 1.3, 1.4])
    ap = reduced_albedo_from_rd(rd, eta)
    assert ap.shape == (3, 3)
    np.testing.assert_allclose(total_diffuse_reflectance(ap, eta), np.broadcast_to(rd, (3, 3)), rtol=1e-13)
    # larger eta -> larger A (more internal reflection) -> less light escapes per bounce,
    # so the same Rd needs a larger alpha'
    assert np.all(np.diff(ap, axis=1) > 0)


@pytest.mark.parametrize("bad", [-1e-9, 1.0 + 1e-12, 2.0, np.nan, [0.3, np.nan]])
def test_inverse_out_of_range(bad):
    with pytest.raises(InputError, match=r"\[0, Rd\(1\)\] = \[0, 1\]"):
        reduced_albedo_from_rd(bad)


def test_inverse_end_points():
    np.testing.assert_array_equal(reduced_albedo_from_rd([0.0, 1.0]), [0.0, 1.0])


# ----------------------------------------------------------------------------
# conversions
# ----------------------------------------------------------------------------
def test_conversions_round_trip(skin):
    s, a = skin
    # consistency with the definitions of ARCHITECTURE.md
    np.testing.assert_allclose(sigma_tr(s, a), SKIN_SIGMA_TR, rtol=1e-13)
    np.testing.assert_allclose(total_diffuse_reflectance(reduced_albedo(s, a)), SKIN_RD, rtol=1e-13)
    rd, tr = rd_translucency_from_coefficients(s, a)
    np.testing.assert_allclose(rd, SKIN_RD, rtol=1e-13)
    np.testing.assert_allclose(tr, 1.0 / SKIN_SIGMA_TR, rtol=1e-13)


def test_conversions_on_maps():
    rng = np.random.default_rng(3)
    rd = rng.uniform(0.0, 0.95, (16, 16, 3))
    tr = rng.uniform(0.3, 3.0, (16, 16, 3))
    s, a = coefficients_from_rd_translucency(rd, tr)
    assert s.shape == a.shape == (16, 16, 3) and np.all(s >= 0) and np.all(a > 0)
    rd2, tr2 = rd_translucency_from_coefficients(s, a)
    np.testing.assert_allclose(rd2, rd, rtol=1e-11, atol=1e-15)
    np.testing.assert_allclose(tr2, tr, rtol=1e-12)


def test_rd_one_is_not_invertible_to_coefficients():
    with pytest.raises(InputError, match="no absorption"):
        coefficients_from_rd_translucency([0.5, 1.0], 1.0)


@pytest.mark.parametrize("tr", [0.0, -1.0, np.inf, np.nan])
def test_bad_translucency(tr):
    with pytest.raises(InputError, match="translucency_mm"):
        coefficients_from_rd_translucency(0.5, tr)


def test_bad_coefficients_are_faceskin_errors():
    with pytest.raises(FaceskinError, match="sigma_a"):
        rd_translucency_from_coefficients(1.0, -0.1)
    with pytest.raises(FaceskinError, match="extinction"):
        sigma_tr(0.0, 0.0)
    with pytest.raises(InputError, match="alpha_prime"):
        total_diffuse_reflectance(1.5)


# ----------------------------------------------------------------------------
# profile fit
# ----------------------------------------------------------------------------
def _noisy_profile(skin, noise, seed):
    s, a = skin
    clean = radial_profile(FIBRES_MM[:, None], s, a)
    rng = np.random.default_rng(seed)
    return clean * np.exp(rng.normal(0.0, noise, clean.shape))


def test_fit_exact_data(skin):
    s, a = skin
    values = radial_profile(FIBRES_MM[:, None], s, a)
    fit = fit_profile(FIBRES_MM, values)
    assert isinstance(fit, ProfileFit) and fit.sigma_s_prime.shape == (3,)
    assert np.all(fit.success) and np.all(fit.n_used == 28)
    np.testing.assert_allclose(fit.sigma_s_prime, s, rtol=1e-6)
    np.testing.assert_allclose(fit.sigma_a, a, rtol=1e-6)
    np.testing.assert_allclose(fit.rd, SKIN_RD, rtol=1e-6)
    np.testing.assert_allclose(fit.translucency, 1.0 / SKIN_SIGMA_TR, rtol=1e-6)
    assert np.all(fit.residual < 1e-7) and np.all(fit.scale == 1.0)


def test_fit_noisy_profile_within_two_percent(skin):
    """1 % multiplicative noise (seed 0): every coefficient within 2 % (measured <= 0.75 %)."""
    s, a = skin
    fit = fit_profile(FIBRES_MM, _noisy_profile(skin, 0.01, seed=0))
    assert np.all(fit.success)
    np.testing.assert_allclose(fit.sigma_s_prime, s, rtol=0.02)
    np.testing.assert_allclose(fit.sigma_a, a, rtol=0.02)
    assert np.all((fit.residual > 0.005) & (fit.residual < 0.02))  # the noise level comes back


def test_fit_error_is_unbiased_and_at_the_noise_level(skin):
    """Over 12 seeds: |mean relative error| < 0.6 % (measured <= 0.4 %), spread < 1.5 % (<= 1.05 %)."""
    s, a = skin
    errs = np.array(
        [
            [fit.sigma_s_prime / s - 1, fit.sigma_a / a - 1]
            for fit in (fit_profile(FIBRES_MM, _noisy_profile(skin, 0.01, seed)) for seed in range(12))
        ]
    )  # (12, 2, 3)
    assert np.all(np.abs(errs.mean(axis=0)) < 0.006)
    assert np.all(errs.std(axis=0) < 0.015)


def test_fit_with_a_dead_fibre(skin):
    s, a = skin
    values = _noisy_profile(skin, 0.01, seed=0)
    values[5] = 0.0  # a dead fibre in every channel
    values[17, 1] = np.nan  # and a bad sample in green only
    fit = fit_profile(FIBRES_MM, values)
    np.testing.assert_array_equal(fit.n_used, [27, 26, 27])
    assert np.all(fit.success)
    np.testing.assert_allclose(fit.sigma_s_prime, s, rtol=0.02)
    np.testing.assert_allclose(fit.sigma_a, a, rtol=0.02)


def test_fit_scale_for_uncalibrated_sensor(skin):
    s, a = skin
    values = 3.7 * radial_profile(FIBRES_MM[:, None], s, a)
    calibrated = fit_profile(FIBRES_MM, values)
    assert np.all(calibrated.residual > 0.05)  # wrong scale: the calibrated fit cannot explain it
    fit = fit_profile(FIBRES_MM, values, fit_scale=True)
    np.testing.assert_allclose(fit.scale, 3.7, rtol=1e-5)
    np.testing.assert_allclose(fit.sigma_s_prime, s, rtol=1e-5)
    np.testing.assert_allclose(fit.sigma_a, a, rtol=1e-5)


def test_fit_single_profile_and_weights(skin):
    s, a = skin
    v = radial_profile(FIBRES_MM, s[0], a[0])
    v_bad = v.copy()
    v_bad[3] *= 5.0  # an outlier, weighted out
    w = np.ones(28)
    w[3] = 0.0
    fit = fit_profile(FIBRES_MM, v_bad, weights=w)
    assert fit.sigma_s_prime.shape == () and int(fit.n_used) == 27 and bool(fit.success)
    assert float(fit.sigma_s_prime) == pytest.approx(s[0], rel=1e-6)
    assert float(fit.sigma_a) == pytest.approx(a[0], rel=1e-6)


def test_fit_too_few_samples_is_reported_not_raised():
    v = np.full((28, 2), np.nan)
    v[:2, 0] = [1e-2, 5e-3]
    v[:, 1] = radial_profile(FIBRES_MM, 1.0, 0.1)
    fit = fit_profile(FIBRES_MM, v)
    np.testing.assert_array_equal(fit.success, [False, True])
    np.testing.assert_array_equal(fit.n_used, [2, 28])
    assert np.isnan(fit.sigma_a[0]) and fit.sigma_a[1] == pytest.approx(0.1, rel=1e-6)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"r_mm": np.ones((28, 1))}, "1-D"),
        ({"r_mm": -FIBRES_MM}, "r_mm"),
        ({"values": np.ones(27)}, "shape"),
        ({"weights": -np.ones(28)}, "weights"),
        ({"weights": np.ones(5)}, "weights"),
        ({"eta": 0.0}, "eta"),
    ],
)
def test_fit_bad_input(kwargs, match):
    args = {"r_mm": FIBRES_MM, "values": np.ones(28)} | kwargs
    with pytest.raises(InputError, match=match):
        fit_profile(args.pop("r_mm"), args.pop("values"), **args)
