"""Monte Carlo transport in a half-space (faceskin.synth.transport) against exact transport theory.

The reference is independent of the code: for an index-matched boundary
(eta = 1) and isotropic scattering, the fraction of a normally incident beam
that a semi-infinite medium of single-scattering albedo ``w`` reflects is
``1 - H(1) sqrt(1 - w)`` with Chandrasekhar's H-function (Radiative Transfer,
1960, §V.41; the H-function here solved by fixed-point iteration of
``1 / H(mu) = sqrt(1 - w) + (w / 2) ∫ mu' H(mu') / (mu + mu') dmu'``, to 1e-14).
The comparison with Mitsuba 3's volumetric path tracer at eta = 1.3 is in
``tests/render/test_dipole_vs_volpath.py``.
"""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.synth.transport import simulate_beam


def _h_function(w: float, n: int = 200):
    """Nodes, weights and Chandrasekhar's H(mu) on [0, 1] (Gauss-Legendre), by fixed-point iteration."""
    x, wt = np.polynomial.legendre.leggauss(n)
    mu, wt = 0.5 * (x + 1.0), 0.5 * wt
    h = np.ones(n)
    for _ in range(5000):
        h_new = 1.0 / (np.sqrt(1.0 - w) + 0.5 * w * (wt * mu * h / (mu[:, None] + mu)).sum(axis=1))
        if np.max(np.abs(h_new - h)) < 1e-14:
            break
        h = h_new
    return mu, wt, h


def chandrasekhar_albedo(w: float) -> float:
    """``1 - H(1) sqrt(1 - w)``: the exact normal-incidence albedo of an index-matched half-space."""
    mu, wt, h = _h_function(w)
    h1 = 1.0 / (np.sqrt(1.0 - w) + 0.5 * w * np.sum(wt * mu * h / (1.0 + mu)))
    return 1.0 - h1 * np.sqrt(1.0 - w)


@pytest.mark.parametrize("w", [0.6, 0.9, 0.99])
def test_chandrasekhar_reference_is_right(w):
    """The reference itself: the zeroth moment of H is ``(2 / w) (1 - sqrt(1 - w))`` exactly (Chandrasekhar §V.39)."""
    mu, wt, h = _h_function(w)
    assert np.sum(wt * h) == pytest.approx(2.0 / w * (1.0 - np.sqrt(1.0 - w)), rel=1e-9)


@pytest.mark.parametrize("w", [0.6, 0.9, 0.99])
def test_total_reflectance_matches_transport_theory(w, record_property):
    """Index-matched total reflectance within 4 standard errors of the exact value (measured 0.2-1.8 s.e.)."""
    r = simulate_beam(w, 1.0, n_paths=200_000, seed=1)
    exact = chandrasekhar_albedo(w)
    print(f"w {w}: Monte Carlo {r.total:.5f} +- {r.total_stderr:.5f}, exact {exact:.5f}")
    record_property("deviation_in_stderr", float((r.total - exact) / r.total_stderr))
    assert abs(r.total - exact) < 4.0 * r.total_stderr
    assert r.total_stderr < 2e-3


def test_tallies_add_up_and_do_not_depend_on_threads():
    r = simulate_beam(0.95, 1.3, n_paths=40_000, seed=3, radius_edges=[1e-3, 0.5, 1.0, 2.0, 4.0])
    assert r.ring_fraction.sum() + r.beyond == pytest.approx(r.total, rel=1e-12)
    assert r.angle_fraction.sum() == pytest.approx(r.total, rel=1e-12)
    assert r.tail[0] == pytest.approx(r.total, rel=1e-12) and np.all(np.diff(r.tail) <= 0)
    one = simulate_beam(0.95, 1.3, n_paths=40_000, seed=3, radius_edges=[1e-3, 0.5, 1.0, 2.0, 4.0], workers=1)
    assert one.total == r.total and np.array_equal(one.ring_fraction, r.ring_fraction)
    # a denser boundary traps light: less leaves at grazing angles than index-matched
    matched = simulate_beam(0.95, 1.0, n_paths=40_000, seed=3)
    assert r.angle_fraction[0] / r.total < matched.angle_fraction[0] / matched.total


def test_oblique_beams_return_more_light():
    """A beam entering obliquely scatters first nearer the surface: more of it re-emerges (volpath: +6 % at 70°)."""
    normal = simulate_beam(0.98, 1.3, n_paths=100_000, seed=4)
    oblique = simulate_beam(0.98, 1.3, n_paths=100_000, seed=4, cos_i=np.cos(np.radians(70.0)))
    assert oblique.total - normal.total > 4.0 * np.hypot(normal.total_stderr, oblique.total_stderr)


def test_bad_input():
    for kw, msg in [({"rho": 1.0}, "rho"), ({"rho": 0.5, "cos_i": 0.0}, "cos_i"),
                    ({"rho": 0.5, "radius_edges": [1.0, 0.5]}, "radius_edges"),
                    ({"rho": 0.5, "n_paths": 1}, "n_paths"), ({"rho": 0.5, "eta": -1.0}, "eta")]:
        with pytest.raises(InputError, match=msg):
            simulate_beam(**kw)
