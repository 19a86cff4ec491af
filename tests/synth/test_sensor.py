"""Simulated imager (bracketed exposures -> HDR) and contact sensor."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model.dipole import coefficients_from_rd_translucency, fit_profile, radial_profile, sigma_tr
from faceskin.synth.sensor import FIBRE_DISTANCES_MM, N_FIBRES, ImagerModel, contact_profile, photograph


def test_hdr_merge_is_unbiased_across_the_range():
    imager = ImagerModel()
    rng = np.random.default_rng(0)
    levels = np.geomspace(1e-3, 0.9 * imager.saturation_radiance, 12)
    img = np.repeat(levels[:, None, None], 4000, axis=1).repeat(3, axis=2)
    hdr, sat = photograph(img, imager, rng)
    assert not sat.any()
    mean = hdr.mean(axis=1)[:, 0]
    # shot + read noise averaged over 4000 pixels; quantisation of 1 count at the low end
    np.testing.assert_allclose(mean, levels, rtol=0.01, atol=imager.gain / imager.electrons_per_unit)


def test_saturation_is_flagged_and_bounded():
    imager = ImagerModel()
    img = np.full((4, 4, 3), 10 * imager.saturation_radiance)
    hdr, sat = photograph(img, imager, np.random.default_rng(1))
    assert sat.all()
    np.testing.assert_allclose(hdr, imager.saturation_radiance, rtol=1e-6)


def test_same_seed_same_bytes():
    img = np.random.default_rng(2).uniform(0, 2, (16, 16, 3))
    a, _ = photograph(img, ImagerModel(), np.random.default_rng(7))
    b, _ = photograph(img, ImagerModel(), np.random.default_rng(7))
    assert a.tobytes() == b.tobytes()


def test_contact_profile_recovers_sigma_tr():
    rd = np.array([0.55, 0.35, 0.25])
    tr = 1.0 / np.array([0.5572, 0.9751, 1.5494])  # Table 2 cheek means
    prof = contact_profile(rd, tr, rng=np.random.default_rng(3))
    assert prof.shape == (N_FIBRES, 3)
    fit = fit_profile(FIBRE_DISTANCES_MM, prof)
    np.testing.assert_allclose(sigma_tr(fit.sigma_s_prime, fit.sigma_a), 1.0 / tr, rtol=0.05)
    # noiseless profile = core-averaged dipole: above the point value at the fibre centre (the profile
    # is convex) and within 3 % of it for a 0.2 mm core
    ssp, sa = coefficients_from_rd_translucency(rd, tr)
    exact = contact_profile(rd, tr)
    point = radial_profile(FIBRE_DISTANCES_MM[:, None], ssp, sa)
    assert np.all(exact >= point)
    np.testing.assert_allclose(exact, point, rtol=0.03)


def test_contact_profile_bad_input():
    with pytest.raises(InputError):
        contact_profile([1.2, 0.3, 0.3], [1.0, 1.0, 1.0])
