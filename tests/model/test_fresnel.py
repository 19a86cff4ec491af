"""Fresnel terms: analytic values, energy, total internal reflection, an independent s/p form, F_dr."""

import json

import numpy as np
import pytest
from scipy.integrate import quad

from faceskin.errors import FaceskinError, InputError
from faceskin.model.fresnel import (
    A,
    diffuse_fresnel_reflectance,
    diffuse_fresnel_reflectance_exact,
    fr_dielectric_scalar,
    fresnel_reflectance,
    fresnel_reflectance_inside,
    fresnel_transmittance,
)

ETAS = [1.0, 1.1, 1.3, 1.5, 2.4]


def _fr_angles(theta_i, eta_rel):
    """Independent Fresnel: Snell by arcsin, then the sine / tangent forms (Born & Wolf §1.5.2)."""
    theta_t = np.arcsin(np.sin(theta_i) / eta_rel)
    r_s = -np.sin(theta_i - theta_t) / np.sin(theta_i + theta_t)
    r_p = np.tan(theta_i - theta_t) / np.tan(theta_i + theta_t)
    return 0.5 * (r_s**2 + r_p**2)


@pytest.mark.parametrize("eta", ETAS)
def test_normal_incidence_closed_form(eta):
    expected = ((eta - 1.0) / (eta + 1.0)) ** 2
    assert fresnel_reflectance(1.0, eta) == pytest.approx(expected, rel=1e-14, abs=1e-16)
    # the same from inside: normal incidence is symmetric
    assert fresnel_reflectance(1.0, eta, inside=True) == pytest.approx(expected, rel=1e-14, abs=1e-16)


@pytest.mark.parametrize("eta", [1.1, 1.3, 1.5, 2.4, 0.7])
def test_matches_independent_sine_tangent_form(eta):
    theta = np.linspace(0.01, np.pi / 2 - 0.01, 400)
    ours = fresnel_reflectance(np.cos(theta), eta)
    if eta < 1.0:  # keep below the critical angle for the arcsin reference
        keep = np.sin(theta) < eta
        theta, ours = theta[keep], ours[keep]
    np.testing.assert_allclose(ours, _fr_angles(theta, eta), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("eta", ETAS)
def test_reflectance_plus_transmittance_is_one(eta):
    c = np.linspace(-0.2, 1.2, 301)
    for inside in (False, True):
        fr = fresnel_reflectance(c, eta, inside=inside)
        ft = fresnel_transmittance(c, eta, inside=inside)
        np.testing.assert_allclose(fr + ft, 1.0, rtol=0, atol=1e-15)
        assert np.all((fr >= 0.0) & (fr <= 1.0))


def test_grazing_and_below_horizon_reflect_everything():
    for eta in (1.3, 1.5, 0.8):
        assert np.all(fresnel_reflectance([0.0, -0.5, -1.0], eta) == 1.0)
        assert np.all(fresnel_transmittance([0.0, -0.3], eta) == 0.0)
    # clipping above 1: rounding past normal incidence counts as normal incidence
    assert fresnel_reflectance(1.0 + 1e-9, 1.3) == fresnel_reflectance(1.0, 1.3)


def test_monotone_in_angle_from_outside():
    c = np.linspace(0.0, 1.0, 2001)
    fr = fresnel_reflectance(c, 1.3)
    assert np.all(np.diff(fr) < 0.0)  # more reflection towards grazing


@pytest.mark.parametrize("eta", [1.1, 1.3, 1.5])
def test_total_internal_reflection_from_inside(eta):
    cos_c = np.sqrt(1.0 - 1.0 / eta**2)  # critical angle, sin = 1/eta
    beyond = np.linspace(0.0, cos_c * (1 - 1e-9), 200)
    assert np.all(fresnel_reflectance_inside(beyond, eta) == 1.0)
    assert np.all(fresnel_reflectance(beyond, 1.0 / eta) == 1.0)  # eta < 1 is the same thing
    within = np.linspace(cos_c * (1 + 1e-6), 1.0, 200)
    assert np.all(fresnel_reflectance_inside(within, eta) < 1.0)


@pytest.mark.parametrize("eta", [1.1, 1.3, 1.5])
def test_inside_outside_reciprocity(eta):
    """Across the boundary the reflectance is the same at Snell-conjugate angles."""
    cos_out = np.linspace(0.01, 1.0, 100)
    cos_in = np.sqrt(1.0 - (1.0 - cos_out**2) / eta**2)
    np.testing.assert_allclose(
        fresnel_reflectance(cos_out, eta), fresnel_reflectance_inside(cos_in, eta), rtol=1e-12
    )


def test_broadcasting_and_numba_scalar_agree():
    c = np.linspace(-0.1, 1.0, 23)[:, None]
    eta = np.array([0.75, 1.0, 1.3, 1.6])
    fr = fresnel_reflectance(c, eta)
    assert fr.shape == (23, 4)
    scalar = np.array([[fr_dielectric_scalar(float(ci), float(e)) for e in eta] for ci in c[:, 0]])
    np.testing.assert_allclose(fr, scalar, rtol=1e-14, atol=1e-16)


def test_nan_propagates():
    out = fresnel_reflectance([np.nan, 0.5], 1.3)
    assert np.isnan(out[0]) and np.isfinite(out[1])


@pytest.mark.parametrize("bad", [0.0, -1.3, np.nan, np.inf])
def test_bad_eta_raises(bad):
    with pytest.raises(InputError, match="eta"):
        fresnel_reflectance(0.5, bad)
    with pytest.raises(FaceskinError, match="eta"):
        diffuse_fresnel_reflectance(bad)


def test_non_numeric_cos_raises():
    with pytest.raises(InputError, match="cos_theta"):
        fresnel_reflectance("grazing", 1.3)


@pytest.mark.parametrize("eta", [1.05, 1.3, 1.5, 2.0, 0.8])
@pytest.mark.parametrize("inside", [True, False])
def test_exact_diffuse_reflectance_against_quad(eta, inside):
    """Our Gauss-Legendre + change of variables vs. scipy quad of 2 ∫ Fr(mu) mu dmu directly."""
    eta_rel = 1.0 / eta if inside else eta
    kink = [np.sqrt(1.0 - eta_rel**2)] if eta_rel < 1.0 else None  # critical angle
    ref, _ = quad(
        lambda mu: 2.0 * fresnel_reflectance(mu, eta_rel) * mu, 0.0, 1.0,
        points=kink, epsabs=1e-14, epsrel=1e-13, limit=200,
    )
    assert float(diffuse_fresnel_reflectance_exact(eta, inside=inside)) == pytest.approx(ref, abs=1e-12)


def test_polynomial_approximates_the_inside_definition():
    """Jensen's polynomial is the internal diffuse reflectance: within 1 % at eta = 1.3."""
    poly = float(diffuse_fresnel_reflectance(1.3))
    inside = float(diffuse_fresnel_reflectance_exact(1.3, inside=True))
    outside = float(diffuse_fresnel_reflectance_exact(1.3, inside=False))
    assert abs(poly / inside - 1.0) < 0.01  # measured: 6.9e-4
    assert abs(poly / outside - 1.0) > 5.0  # 0.445 vs. 0.061: clearly not the external one
    # the two sides are tied by the change of variables 1 - F_in = (1 - F_out) / eta^2
    assert 1.0 - inside == pytest.approx((1.0 - outside) / 1.3**2, rel=1e-13)


def test_exact_vectorised_over_eta():
    eta = np.array([1.1, 1.3, 1.5])
    vec = diffuse_fresnel_reflectance_exact(eta)
    one = [float(diffuse_fresnel_reflectance_exact(e)) for e in eta]
    assert vec.shape == (3,)
    np.testing.assert_allclose(vec, one, rtol=1e-15)
    assert float(diffuse_fresnel_reflectance_exact(1.0)) == pytest.approx(0.0, abs=1e-15)


def test_refdata_f_dr_and_a(refdata):
    ref = json.loads((refdata / "dipole_reference.json").read_text())
    eta = ref["eta"]
    assert float(diffuse_fresnel_reflectance(eta)) == pytest.approx(ref["F_dr_polynomial"], rel=1e-14)
    assert float(A(eta)) == pytest.approx(ref["A"], rel=1e-14)
    f_dr = ref["F_dr_polynomial"]
    assert ref["A"] == pytest.approx((1 + f_dr) / (1 - f_dr), rel=1e-14)
