"""Translucency: dipole fits of the contact-sensor profiles, dead fibres, the dense map."""

import dataclasses

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.fit.translucency import estimate_translucency, fit_site, interpolate_translucency
from faceskin.geometry.surfels import surfels_from_texture
from faceskin.io.capture_bundle import SensorProfile
from faceskin.model.dipole import coefficients_from_rd_translucency, radial_profile, rd_translucency_from_coefficients


@pytest.fixture(scope="module")
def truth(ground_truth):
    """Ground-truth texture surfels: positions and 1/sigma_tr per texel."""
    s, tx = surfels_from_texture(ground_truth.mesh, ground_truth.size)
    return s.position, ground_truth.translucency[tx[:, 0], tx[:, 1]].astype(np.float64)


def _site_truth(truth, position):
    pos, tr = truth
    return tr[int(np.argmin(np.linalg.norm(pos - position, axis=1)))]


def test_sites_recover_sigma_tr(capture, truth):
    """Measured: within 0.2 % per channel at every site (1 % sensor noise)."""
    res = estimate_translucency(capture.sensor)
    assert [s.location for s in res.sites] == [p.location for p in capture.sensor] and not res.warnings
    for site in res.sites:
        want = 1.0 / _site_truth(truth, site.position)
        assert site.success.all()
        np.testing.assert_allclose(site.sigma_tr, want, rtol=0.05)
        np.testing.assert_allclose(site.sigma_tr, want, rtol=0.01)  # measured 0.2 %
        # the PAPER.md §5 identity between the fitted coefficients and sigma_tr
        np.testing.assert_allclose(site.sigma_tr, np.sqrt(3 * site.sigma_a * (site.sigma_a + site.sigma_s_prime)),
                                   rtol=1e-12)
        assert (site.n_used >= 10).all() and (site.residual < 0.03).all()


def test_known_albedo_fit(capture, truth):
    """With alpha' fixed from the albedo the 1-D fit recovers sigma_tr as well."""
    free = estimate_translucency(capture.sensor)
    albedo = {}
    for site in free.sites:  # the albedo the free fit found, i.e. the sensor's own Rd
        albedo[site.location] = rd_translucency_from_coefficients(site.sigma_s_prime, site.sigma_a)[0]
    known = estimate_translucency(capture.sensor, albedo=albedo)
    for site in known.sites:
        assert site.albedo_known
        np.testing.assert_allclose(site.sigma_tr, 1.0 / _site_truth(truth, site.position), rtol=0.05)


def test_dead_fibre_is_skipped_and_reported(capture, truth):
    prof = capture.sensor[1]
    values = prof.values.copy()
    values[3] = 0.0  # a dead fibre in every channel
    values[6, 1] = np.nan  # and a broken reading in one channel
    broken = dataclasses.replace(prof, values=values)
    site, msgs = fit_site(broken)
    assert site.dead_fibres == (3, 6)
    assert any("dead fibre" in m and "[3, 6]" in m and prof.location in m for m in msgs)
    clean, _ = fit_site(prof)
    assert (site.n_used == clean.n_used - np.array([1, 2, 1])).all()
    np.testing.assert_allclose(site.sigma_tr, 1.0 / _site_truth(truth, prof.position), rtol=0.05)
    res = estimate_translucency([capture.sensor[0], broken, capture.sensor[2]])
    assert len(res.warnings) == 1 and "dead fibre" in res.warnings[0]
    with pytest.warns(UserWarning, match="dead fibre"):
        estimate_translucency([broken], warn=True)


def test_far_fibres_under_the_floor_are_not_dead():
    """Readings of a clean profile that fall under the noise floor are dropped, not reported."""
    rd, tr = np.array([0.5, 0.4, 0.3]), np.array([1.5, 0.9, 0.6])
    s, a = coefficients_from_rd_translucency(rd, tr)
    r = 0.6 + 0.26 * np.arange(28)
    v = radial_profile(r[:, None], s, a)
    v[-4:, 2] = -1e-9  # noise around zero at the far end of the blue channel
    p = SensorProfile("cheek", np.zeros(3), np.array([0.0, 0.0, 1.0]), r, v)
    site, msgs = fit_site(p)
    assert site.dead_fibres == () and not msgs
    assert site.n_below_floor[2] > 0
    np.testing.assert_allclose(site.translucency, tr, rtol=1e-4)  # exact data: exact fit
    np.testing.assert_allclose(1.0 - site.alpha_prime, 1.0 - (s / (s + a)), rtol=1e-3)


def test_a_dead_channel_is_left_out_of_the_map(capture):
    prof = capture.sensor[0]
    values = prof.values.copy()
    values[:, 2] = 0.0
    res = estimate_translucency([dataclasses.replace(prof, values=values), *capture.sensor[1:]],
                                capture.mesh.vertices)
    assert not res.sites[0].success[2] and np.isnan(res.sites[0].sigma_tr[2])
    assert any("channel B" in m for m in res.warnings)
    assert np.isfinite(res.translucency).all()
    only = estimate_translucency([dataclasses.replace(prof, values=values)])
    with pytest.raises(InputError, match="channel B"):
        interpolate_translucency(only.sites, capture.mesh.vertices)


def test_translucency_map(capture, truth):
    """Measured: median |error| (5.3, 2.9, 0.3) %, 95th pct (16, 10, 0.6) % over the face."""
    pos, tr = truth
    res = estimate_translucency(capture.sensor, pos, head_center=capture.rig.head_center)
    m = res.translucency
    sites = np.stack([s.translucency for s in res.sites])
    # a convex combination: within the sites' range, and the site values at the sites
    assert (m >= sites.min(axis=0) - 1e-12).all() and (m <= sites.max(axis=0) + 1e-12).all()
    at = interpolate_translucency(res.sites, np.stack([s.position for s in res.sites]))
    np.testing.assert_allclose(at, sites, rtol=2e-3)
    rel = np.abs(m / tr - 1.0)
    assert (np.median(rel, axis=0) < [0.08, 0.05, 0.01]).all(), np.median(rel, axis=0)
    assert (np.percentile(rel, 95, axis=0) < [0.22, 0.14, 0.015]).all(), np.percentile(rel, 95, axis=0)
    # the mirrored cheek helps the other cheek
    plain = interpolate_translucency(res.sites, pos, mirror=False)
    assert np.percentile(np.abs(plain / tr - 1.0), 95, axis=0)[1] > np.percentile(rel, 95, axis=0)[1]


def test_bad_inputs(capture):
    with pytest.raises(InputError, match="no contact-sensor"):
        estimate_translucency([])
    with pytest.raises(InputError, match="SensorProfile"):
        fit_site("forehead")
    with pytest.raises(InputError, match="albedo"):
        fit_site(capture.sensor[0], albedo=[0.5, 1.2, 0.3])
    with pytest.raises(InputError, match="floor_relative"):
        fit_site(capture.sensor[0], floor_relative=1.0)
    with pytest.raises(InputError, match="points"):
        interpolate_translucency([], np.zeros((2, 2)))
    with pytest.raises(InputError, match="no sensor site"):
        interpolate_translucency([], np.zeros((2, 3)))


def test_each_subsurface_model_fitted_to_transport_readings(record_property):
    """Sensor readings made by transport (the virtual world's), fitted with each model: the paper's dipole is biased.

    Cheek and forehead of Table 2 (coefficients from the dipole's relations;
    readings by :class:`faceskin.model.bssrdf.TabulatedTransport`, 1 % noise,
    seed 0). Measured translucency errors (R / G / B): dipole -0.6 / +4.7 /
    +12.5 % and +0.7 / +8.6 / +16.9 % (the blue channel's far tail decays more
    slowly than the dipole's ``sigma_tr`` says); photon beam diffusion within
    -1.2 ... +0.9 %; the transport model itself within 0.15 % (the fitter
    recovers the model that made the data). Bounds: about twice those.
    """
    from faceskin.io.capture_bundle import SensorProfile
    from faceskin.model import bssrdf
    from faceskin.synth.sensor import FIBRE_CORE_MM, FIBRE_DISTANCES_MM, contact_profile

    rng = np.random.default_rng(0)
    for site, rd_dipole, tr in (("cheek", (0.55, 0.35, 0.25), (1.8, 1.0, 0.65)),
                                ("forehead", (0.5, 0.3, 0.2), (1.6, 0.9, 0.55))):
        s, a = bssrdf.get("dipole").coefficients_from_rd_translucency(rd_dipole, tr)
        rd_true = bssrdf.get("transport").total_reflectance(s / (s + a))
        values = contact_profile(rd_true, tr, subsurface="transport", rng=rng, noise=0.01)
        prof = SensorProfile(location=site, position=np.zeros(3), normal=np.array([0.0, 0.0, 1.0]),
                             distances_mm=FIBRE_DISTANCES_MM.copy(), values=values,
                             source_radius_mm=FIBRE_CORE_MM / 2, metadata={"fibre_core_mm": FIBRE_CORE_MM})
        err = {}
        for name in bssrdf.names():
            fit, _ = fit_site(prof, subsurface=name)
            err[name] = fit.translucency / np.asarray(tr) - 1.0
            record_property(f"{site}_{name}", [float(x) for x in err[name]])
            print(f"{site} {name}: translucency {np.round(100 * err[name], 2)} %")
        assert np.all(np.abs(err["transport"]) < 0.005)
        assert np.all(np.abs(err["pbd"]) < 0.03)
        assert err["dipole"][2] > 0.08 and np.all(np.abs(err["dipole"][:1]) < 0.02)
