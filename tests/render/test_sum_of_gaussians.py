"""Tests of the sum-of-Gaussians fit of the dipole profile (faceskin.render.sum_of_gaussians).

References: faceskin.model.dipole (profile, total Rd), scipy quadrature.
"""

import numpy as np
import pytest
from scipy import integrate as sint

from faceskin.errors import InputError
from faceskin.model import dipole
from faceskin.render import sum_of_gaussians as sog


# ----------------------------------------------------------------------------
# sum-of-Gaussians fit
# ----------------------------------------------------------------------------
def test_fit_energy_exact_and_profile_error_in_skin_range():
    rd = np.array([0.05, 0.2, 0.4, 0.6, 0.8])[:, None]
    tr = np.array([0.5, 1.0, 2.0, 3.0])[None, :]
    fit = sog.fit_sum_of_gaussians(rd, tr)
    assert fit.weights.shape == (5, 4, sog.DEFAULT_VARIANCES_MM2.size)
    assert np.all(fit.weights >= 0.0)
    np.testing.assert_allclose(fit.weights.sum(-1), np.broadcast_to(rd, (5, 4)), rtol=1e-14)
    # reported bounds in the skin range: L2 max 1.85 %, misplaced energy max 4.5 %
    assert fit.rel_l2.max() < 0.0186 and fit.misplaced_energy.max() < 0.046
    assert np.all(np.abs(fit.energy_rescale - 1.0) < 0.01)


def test_fit_error_figure_agrees_with_quadrature():
    """The reported rel_l2 recomputed independently with scipy quad."""
    rd, tr = 0.4, 1.2
    fit = sog.fit_sum_of_gaussians(rd, tr)
    s, a = dipole.coefficients_from_rd_translucency(rd, tr)

    def sq_err(r):
        g = sog.gaussian_profile([r], fit.weights, fit.variances_mm2)[0]
        return (g - float(dipole.radial_profile(r, s, a))) ** 2 * r

    def sq_ref(r):
        return float(dipole.radial_profile(r, s, a)) ** 2 * r

    brk = [0.01, 0.05, 0.2, 1.0, 5.0]
    num = sum(sint.quad(sq_err, lo, hi, limit=200)[0] for lo, hi in zip([0.0] + brk, brk + [80.0]))
    den = sum(sint.quad(sq_ref, lo, hi, limit=200)[0] for lo, hi in zip([0.0] + brk, brk + [80.0]))
    assert np.sqrt(num / den) == pytest.approx(float(fit.rel_l2), rel=0.05)
    # and the total of the Gaussians over the plane is Rd_total
    assert float(np.sum(fit.weights)) == pytest.approx(rd, rel=1e-14)


def test_table_interpolation():
    tab = sog.default_sog_table()
    # at the nodes: the fits themselves
    i, j = 20, 11
    w = sog.sog_weights(tab.rd[i], np.exp(tab.log_translucency[j]), table=tab)
    np.testing.assert_allclose(w, tab.fractions[i, j] * tab.rd[i], rtol=1e-12, atol=1e-15)
    # between the nodes (skin range): total exact, profile within the reported bound
    rng = np.random.default_rng(4)
    rd = rng.uniform(0.05, 0.8, 12)
    tr = np.exp(rng.uniform(np.log(0.5), np.log(3.0), 12))
    w = sog.sog_weights(rd, tr, table=tab)
    np.testing.assert_allclose(w.sum(-1), rd, rtol=1e-13)
    for k in range(12):
        s, a = dipole.coefficients_from_rd_translucency(rd[k], tr[k])
        r = np.geomspace(1e-4, 60.0, 3000)
        q = r * r  # log-spaced: r dr = r^2 du
        p = dipole.radial_profile(r, s, a)
        g = sog.gaussian_profile(r, w[k], tab.variances_mm2)
        assert np.sqrt(np.sum(q * (g - p) ** 2) / np.sum(q * p * p)) < 0.02
    # maps: (H, W, 3) -> (H, W, 3, K)
    assert sog.sog_weights(np.full((4, 5, 3), 0.3), np.ones((4, 5, 3)), table=tab).shape == (4, 5, 3, tab.n_gaussians)


def test_bad_input_raises_typed_errors():
    with pytest.raises(InputError, match="rd must lie in"):
        sog.fit_sum_of_gaussians(1.2, 1.0)
    with pytest.raises(InputError, match="translucency_mm must be > 0"):
        sog.fit_sum_of_gaussians(0.3, -1.0)
    with pytest.raises(InputError, match="strictly increasing"):
        sog.fit_sum_of_gaussians(0.3, 1.0, variances_mm2=[1.0, 0.5])
    with pytest.raises(InputError, match="variances_mm2 must be > 0"):
        sog.fit_sum_of_gaussians(0.3, 1.0, variances_mm2=[0.0, 0.5])
