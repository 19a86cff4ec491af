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


def _photograph_numpy(radiance, imager, rng):
    """The imager as plain numpy (the reference the kernels reproduce bit for bit; draws in the documented order)."""
    from faceskin.synth.sensor import POISSON_EXACT_BELOW, dark_sum_cdf

    flat = radiance.reshape(-1)
    lit = np.nonzero(flat > 0)[0]
    lams = [(flat[lit] * np.asarray(t * imager.electrons_per_unit, dtype=flat.dtype)).astype(np.float32)
            for t in imager.exposures]
    z = rng.standard_normal(size=(len(lams), lit.size), dtype=np.float32)
    electrons = [lam + zk * np.sqrt(lam + np.float32(imager.read_noise_e ** 2)) for lam, zk in zip(lams, z)]
    small = [np.nonzero((lam > 0) & (lam < POISSON_EXACT_BELOW))[0] for lam in lams]
    n_small = sum(s.size for s in small)
    pois = rng.poisson(np.concatenate([lam[s] for lam, s in zip(lams, small)]))
    z_small = rng.standard_normal(n_small, dtype=np.float32)
    at = 0
    for e, s in zip(electrons, small):
        e[s] = pois[at:at + s.size].astype(np.float32) + z_small[at:at + s.size] * np.float32(imager.read_noise_e)
        at += s.size
    num = np.zeros(lit.size)
    den = np.zeros(lit.size)
    for e, t in zip(electrons, imager.exposures):
        c = np.floor(np.clip(e, 0.0, imager.full_well_e) / np.float32(imager.gain) + np.float32(0.5))
        w = np.where(c >= (2 ** imager.bits - 1) - 1, 0.0, t)
        num += w * (c.astype(np.float64) * imager.gain / (t * imager.electrons_per_unit))
        den += w
    all_sat = den <= 0.0
    merged = np.empty(flat.size, dtype=np.float32)
    merged[lit] = np.where(all_sat, imager.saturation_radiance, num / np.where(all_sat, 1.0, den))
    dark = np.setdiff1d(np.arange(flat.size), lit)
    u = rng.random(dark.size)
    sums = np.searchsorted(dark_sum_cdf(imager)[:-1], u, side="right")
    merged[dark] = sums * (imager.gain / (imager.electrons_per_unit * sum(imager.exposures)))
    sat = np.zeros(flat.size, dtype=bool)
    sat[lit] = all_sat
    return merged.reshape(radiance.shape), sat.reshape(radiance.shape).any(axis=-1)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_photograph_equals_the_numpy_imager_bit_for_bit(dtype):
    """Same draws in the same order, same float32 / float64 steps: the kernels change no byte."""
    imager = ImagerModel()
    gen = np.random.default_rng(11)
    img = np.zeros((64, 80, 3))
    img[8:56, 10:70] = gen.gamma(0.5, 0.3, (48, 60, 3))  # dark (exact Poisson) to saturated
    img[20:24, 30:34] = 3.0 * imager.saturation_radiance
    img[30, 5] = -0.1
    img = img.astype(dtype)
    a, sa = photograph(img, imager, np.random.default_rng(5))
    b, sb = _photograph_numpy(img, imager, np.random.default_rng(5))
    assert sa.any() and a.dtype == np.float32
    assert a.tobytes() == b.tobytes()
    np.testing.assert_array_equal(sa, sb)


def test_dark_values_read_the_read_noise_of_every_exposure():
    """The direct draw of a dark value's count sum has the distribution of exposing it: chi-square against
    exposures of zero radiance simulated draw by draw (read noise only, clipped at 0, quantised)."""
    from scipy import stats

    from faceskin.synth.sensor import dark_sum_cdf

    imager = ImagerModel()
    n = 400_000
    gen = np.random.default_rng(21)
    counts = sum(np.floor(np.clip(imager.read_noise_e * gen.standard_normal(n), 0.0, None) / imager.gain + 0.5)
                 for _ in imager.exposures).astype(np.int64)
    hdr, sat = photograph(np.zeros((n // 4, 4, 1)), imager, np.random.default_rng(22))
    assert not sat.any()
    direct = np.rint(hdr.reshape(-1) * imager.electrons_per_unit * sum(imager.exposures) / imager.gain).astype(int)
    top = 6  # sums >= 6 pooled (expected ~ 0.3 % of values)
    table = np.array([np.bincount(np.minimum(x, top), minlength=top + 1) for x in (counts, direct)])
    chi2, p, _, _ = stats.chi2_contingency(table)
    assert p > 1e-3, (table, chi2)
    cdf = dark_sum_cdf(imager)
    assert cdf[-1] == 1.0 and np.all(np.diff(cdf) >= 0)
    np.testing.assert_allclose(np.bincount(direct, minlength=cdf.size)[:top] / direct.size,
                               np.diff(np.concatenate([[0.0], cdf]))[:top], atol=4e-3)
