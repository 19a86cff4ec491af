"""The subsurface models by name (faceskin.model.bssrdf): their identities, and each against transport.

The transport reference is faceskin's Monte Carlo random walk
(:func:`faceskin.synth.transport.simulate_beam`), itself checked against exact
transport theory (``tests/synth/test_transport.py``) and Mitsuba 3's volpath
(``tests/render/test_dipole_vs_volpath.py``).
"""

import math

import numpy as np
import pytest
from scipy.integrate import simpson

from faceskin.errors import InputError
from faceskin.model import bssrdf, dipole
from faceskin.model.dipole import coefficients_from_rd_translucency
from faceskin.model.fresnel import fresnel_transmittance
from faceskin.synth.transport import simulate_beam

ETA = 1.3
CHEEK = coefficients_from_rd_translucency((0.55, 0.35, 0.25), (1.8, 1.0, 0.65), ETA)  # Weyrich 2006 Table 2


def _ring_integral(m, s, a, lo, hi, n=4000):
    """``∫_lo^hi Rd(r) 2 pi r dr`` with ``lo, hi`` in mean free paths: Simpson's rule in ``ln r``."""
    st = s + a
    x = np.geomspace(lo, hi, n)
    return float(simpson(2 * math.pi * x * x * m.profile(x / st, s, a, ETA) / st**2, x=np.log(x)))


def test_registry():
    assert bssrdf.names()[0] == "dipole" and set(bssrdf.names()) == {"dipole", "pbd", "transport"}
    for name in bssrdf.names():
        assert bssrdf.get(name).name == name
    with pytest.raises(InputError, match="choose one of"):
        bssrdf.get("quantized")


def test_dipole_is_the_model_s_dipole():
    s, a = CHEEK
    r = np.geomspace(0.01, 20.0, 50)[:, None]
    m = bssrdf.get("dipole")
    np.testing.assert_array_equal(m.profile(r, s, a, ETA), dipole.radial_profile(r, s, a, ETA))
    ap = np.linspace(0.0, 1.0, 11)
    np.testing.assert_array_equal(m.total_reflectance(ap, ETA), dipole.total_diffuse_reflectance(ap, ETA))


@pytest.mark.parametrize("name", ["dipole", "pbd"])
@pytest.mark.parametrize("channel", [0, 1, 2])
def test_profile_integrates_to_the_total(name, channel):
    """``∫ Rd(r) 2 pi r dr = Rd(alpha')`` (Simpson on 20,000 radii of the profile; measured <= 3e-4 for the table)."""
    s, a = float(CHEEK[0][channel]), float(CHEEK[1][channel])
    m = bssrdf.get(name)
    total = _ring_integral(m, s, a, 1e-7, 250.0, n=20_000)
    assert total == pytest.approx(float(m.total_reflectance(s / (s + a), ETA)), rel=1e-3)


def test_profile_scales_with_the_mean_free_path():
    """``Rd(r; k sigma) = k^2 Rd(k r; sigma)``: the profile lives in optical units."""
    s, a = CHEEK
    r = np.geomspace(0.05, 10.0, 20)[:, None]
    for name in bssrdf.names():
        m = bssrdf.get(name)
        np.testing.assert_allclose(m.profile(r, 2.0 * s, 2.0 * a, ETA), 4.0 * m.profile(2.0 * r, s, a, ETA),
                                   rtol=1e-9)


def test_bad_input():
    m = bssrdf.get("pbd")
    with pytest.raises(InputError, match="r_mm"):
        m.profile(-1.0, 1.0, 0.1)
    with pytest.raises(InputError, match="alpha_prime"):
        m.total_reflectance(1.5)
    with pytest.raises(InputError, match="one number"):
        m.total_reflectance(0.5, [1.3, 1.4])
    with pytest.raises(InputError, match="weighting"):
        bssrdf.directional_weight(1.0, 1.0, ETA, "lambert")


def test_normalized_weighting_conserves_the_entered_light():
    """``∫ W cos_i dω_i = Ft(cos_o)`` for ``"normalized"``; the paper's is ``1 - F_dr,ext`` = 0.939 of that."""
    x, w = np.polynomial.legendre.leggauss(64)
    mu, w = 0.5 * (x + 1.0), 0.5 * w
    for kind, expect in (("normalized", 1.0), ("paper", 0.93888)):
        integral = 2 * math.pi * np.sum(w * bssrdf.directional_weight(mu, 1.0, ETA, kind) * mu)
        assert integral / float(fresnel_transmittance(1.0, ETA)) == pytest.approx(expect, abs=1e-4)


@pytest.fixture(scope="module")
def transport():
    """Monte Carlo rings [0, 1), [1, 2), [2, 4), [4, 8) mean free paths and totals for the cheek's channels."""
    s, a = CHEEK
    out = []
    for c in range(3):
        rho = float(s[c] / (s[c] + a[c]))
        out.append(simulate_beam(rho, ETA, n_paths=200_000, seed=7, radius_edges=[1e-9, 1.0, 2.0, 4.0, 8.0]))
    return out


def _rings(m, c):
    s, a = float(CHEEK[0][c]), float(CHEEK[1][c])
    return np.array([_ring_integral(m, s, a, lo, hi) for lo, hi in ((1e-7, 1.0), (1.0, 2.0), (2.0, 4.0), (4.0, 8.0))])


@pytest.mark.parametrize("channel", [0, 1, 2])
def test_against_transport(transport, channel, record_property):
    """Each model's total and ring fractions against the random walk, for the cheek (alpha' 0.98 / 0.93 / 0.86).

    Measured (200k paths, s.e. ~0.15 % of the total): the dipole's total is
    -1.9 / +1.8 / +5.2 %, its rings [0, 1) mfp -18 to -20 %, [1, 2) +27 / +43
    / +61 %: no single scattering and a source smeared over one mfp. Photon
    beam diffusion (pbrt's) has the shape right and the total high: total
    +4.8 / +6.5 / +6.6 %, rings +0.8 to +8.8 %. Asserted: those signs, with bounds of
    about twice the measured figures; and that beam diffusion is the closer
    of the two to transport in the worst ring.
    """
    mc = transport[channel]
    ring_mc = mc.ring_fraction
    dev = {}
    for name in bssrdf.names():
        m = bssrdf.get(name)
        rho = mc.rho
        dev[name] = (float(m.total_reflectance(rho, ETA)) / mc.total - 1.0, _rings(m, channel) / ring_mc - 1.0)
        print(f"ch{channel} {name}: total {dev[name][0]:+.2%}, rings {np.round(100 * dev[name][1], 1)} %")
        record_property(f"{name}_total_dev", dev[name][0])
    d_total, d_rings = dev["dipole"]
    p_total, p_rings = dev["pbd"]
    assert abs(d_total) < 0.11
    assert -0.30 < d_rings[0] < -0.10 and d_rings[1] > 0.15  # the dipole's near-source error
    assert 0.02 < p_total < 0.13 and np.all(np.abs(p_rings) < 0.20)
    assert np.max(np.abs(p_rings)) < np.max(np.abs(d_rings))


@pytest.mark.parametrize("channel", [0, 1, 2])
def test_tabulated_transport_reproduces_the_random_walk(transport, channel, record_property):
    """Between its albedo nodes the shipped table gives the random walk's total and rings (cheek albedos).

    The cheek's albedos fall between the table's nodes, and the walk here uses
    other seeds: the differences are interpolation plus the two runs' noise.
    Measured: totals -0.1 / +0.8 / -0.1 %, rings within 2 %; bounds 1.5 % and 5 %.
    """
    mc = transport[channel]
    m = bssrdf.get("transport")
    total = float(m.total_reflectance(mc.rho, ETA))
    rings = _rings(m, channel)
    print(f"ch{channel}: total {total / mc.total - 1:+.3%}, rings {np.round(100 * (rings / mc.ring_fraction - 1), 2)} %")
    record_property("total_dev", total / mc.total - 1)
    assert abs(total / mc.total - 1) < 0.015
    np.testing.assert_allclose(rings[1:], mc.ring_fraction[1:], rtol=0.05)
    assert abs(rings.sum() / mc.ring_fraction.sum() - 1) < 0.02


def test_tabulated_transport_is_for_its_eta():
    with pytest.raises(InputError, match="eta = 1.3"):
        bssrdf.get("transport").total_reflectance(0.9, 1.4)


@pytest.mark.parametrize("rho", [0.861, 0.93])
def test_tabulated_transport_far_field_matches_a_fresh_walk(rho):
    """The table's far field (rings beyond its well-sampled ones) against 4M new paths, 12-24 mean free paths.

    Measured: within -1 to +6.5 % (the new walk's ring holds ~400 paths' weight); tolerance 15 %. The
    dipole's far-field shape, used before, left it 17-25 % low here.
    """
    t = simulate_beam(rho, n_paths=4_000_000, seed=33, radius_edges=np.array([6.0, 12.0, 24.0]))
    x = np.geomspace(12.0, 24.0, 2000)
    table = simpson(2 * np.pi * x * x * bssrdf.get("transport").profile(x, rho, 1.0 - rho), x=np.log(x))
    assert table == pytest.approx(t.ring_fraction[1], rel=0.15)
