"""The per-texel GGX fit: it recovers a GGX basis lobe it is given, and its error on a real subject is the measured one."""

import numpy as np
import pytest

from faceskin.export.specular_fit import fit_specular, ggx_lobe, model_surface_samples, sample_directions
from faceskin.model.brdf import BRDFBasis
from faceskin.model.halfdiff import merl_bin_directions
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel


def _ggx_table(alpha, eta):
    """Walter et al. 2007 GGX with separable Smith G and the exact dielectric Fresnel, written out independently."""
    wi, wo = merl_bin_directions()
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    ci, co, ch = wi[:, 2], wo[:, 2], h[:, 2]
    a2 = alpha ** 2
    d = a2 / (np.pi * (ch ** 2 * (a2 - 1) + 1) ** 2)
    g1 = lambda c: 2.0 / (1.0 + np.sqrt(1.0 + a2 * (1.0 - c ** 2) / c ** 2))  # noqa: E731
    cd = np.clip(np.sum(wi * h, axis=1), 0.0, 1.0)
    ct = np.sqrt(np.clip(1.0 - (1.0 - cd ** 2) / eta ** 2, 0.0, 1.0))
    fr = 0.5 * (((cd - eta * ct) / (cd + eta * ct)) ** 2 + ((eta * cd - ct) / (eta * cd + ct)) ** 2)
    ci, co = np.clip(ci, 1e-3, 1.0), np.clip(co, 1e-3, 1.0)
    return (fr * d * g1(ci) * g1(co) / (4.0 * ci * co)).astype(np.float32)


def _plane_model(tables, names, coeffs, eta=1.3):
    n = coeffs.shape[0]
    mesh = TriMesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float), np.array([[0, 1, 2], [0, 2, 3]]),
                   np.array([[0, 1], [1, 1], [1, 0], [0, 0]], float))
    normal = np.zeros((n, n, 3), np.float32)
    normal[..., 2] = 1.0
    return SkinModel(mesh=mesh, albedo=np.full((n, n, 3), 0.5, np.float32), translucency=np.ones((n, n, 3), np.float32),
                     normal=normal, coeffs=coeffs.astype(np.float32), basis=BRDFBasis(tables, names), eta=eta,
                     surface_fresnel=False)


@pytest.fixture(scope="module")
def two_lobes():
    return np.stack([_ggx_table(0.3, 1.3), _ggx_table(0.08, 1.3)], axis=1), ("ggx_0.30", "ggx_0.08")


def test_sample_directions_are_a_quadrature():
    wi, wo, m = sample_directions()
    assert np.allclose(np.linalg.norm(wi, axis=1), 1) and np.allclose(np.linalg.norm(wo, axis=1), 1)
    assert m.sum() == pytest.approx(1.0) and (m > 0).all()
    # the weights integrate: mean of cos theta_o over the cap theta < 85 deg = (1 - cos^2 85) / (2 (1 - cos 85))
    t = np.radians(85.0)
    assert np.sum(m * wo[:, 2]) == pytest.approx((1 - np.cos(t) ** 2) / (2 * (1 - np.cos(t))), rel=5e-3)


def test_fit_recovers_a_single_ggx_lobe(two_lobes):
    tables, names = two_lobes
    c = np.zeros((4, 4, 2))
    c[:2, :, 0] = 1.0      # top half: alpha 0.3, s = 1
    c[2:, :, 1] = 0.5      # bottom half: alpha 0.08, s = 0.5
    fit = fit_specular(_plane_model(tables, names, c))
    # measured: alpha 0.29997 / 0.08007, s 1.0013 / 0.5016, relative RMSE 0.23 % / 0.38 % (the tables'
    # binning and trilinear interpolation); bounds about 2x
    assert np.allclose(fit.alpha[:2], 0.3, rtol=2e-3)
    assert np.allclose(fit.scale[:2], 1.0, rtol=3e-3)
    assert np.allclose(fit.alpha[2:], 0.08, rtol=2e-3)
    assert np.allclose(fit.scale[2:], 0.5, rtol=6e-3)
    assert fit.rel_rmse.max() < 0.008 and fit.rel_rmse_cbrt.max() < 0.002


def test_fit_of_a_mixture_lies_between_its_lobes(two_lobes):
    tables, names = two_lobes
    c = np.zeros((2, 2, 2))
    c[..., 0], c[..., 1] = 0.5, 0.5
    fit = fit_specular(_plane_model(tables, names, c))
    assert (fit.alpha > 0.08).all() and (fit.alpha < 0.3).all()
    assert (fit.rel_rmse > 0.15).all()  # measured 0.31: one lobe cannot hold two; the error is reported, not hidden


def test_lobe_scale_reproduces_model_on_samples(two_lobes):
    tables, names = two_lobes
    c = np.zeros((2, 2, 2))
    c[..., 0] = 0.7
    model = _plane_model(tables, names, c)
    fit = fit_specular(model)
    wi, wo, m = sample_directions()
    f = model_surface_samples(model, wi, wo)[0]
    g = fit.scale[0, 0] * ggx_lobe(wi, wo, float(fit.alpha[0, 0]), model.eta)
    w = m * wi[:, 2] ** 2 * wo[:, 2]
    rel = np.sqrt(np.sum(w * (f - g) ** 2) / np.sum(w * f ** 2))
    assert rel == pytest.approx(fit.rel_rmse[0, 0], rel=1e-4)
    assert rel < 0.005  # measured 0.0023 (table binning of the test lobe)


def test_fit_error_on_the_synthetic_subject(subject, subject_maps):
    s = subject_maps.specular.summary(subject_maps.covered)
    # measured (ICT identity 0, 64^2, seed 0): median relative RMSE 0.277 in the cube-root space, 0.867 linear
    # (the subject's basis mixes GGX widths with a sheen lobe and Fr(eta, n.wi)); bounds 2x the measured
    assert s["rel_rmse_cbrt_median"] < 0.6
    assert s["rel_rmse_median"] < 1.7
    assert 0.05 < s["alpha_median"] < 0.6
    assert s["scale_median"] > 0
