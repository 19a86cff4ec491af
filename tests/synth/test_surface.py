"""The ground truth's oil-layer surface (faceskin.synth.surface): outside the fit's basis, energy-conserving."""

import dataclasses

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model.fresnel import fresnel_reflectance
from faceskin.model.halfdiff import merl_bin_directions
from faceskin.model.library import evaluate_lobe, library_specs
from faceskin.synth.subject import make_subject
from faceskin.synth.surface import OIL_ROUGHNESS, oil_basis, oil_lobe_specs, oil_weights, whole_albedo
from faceskin.synth.traits import Traits


def test_no_oil_lobe_is_in_the_default_basis():
    default = {(s.family, s.params) for s in library_specs()}
    names = {s.name for s in library_specs()}
    for spec in oil_lobe_specs():
        assert (spec.family, spec.params) not in default and spec.name not in names


def test_the_oil_subject_s_surface_term_is_the_lobe_itself():
    """``surface_fresnel=False``: the model's surface term at a texel is ``sum c_k lobe_k`` (own Fresnel, masking)."""
    m = make_subject(Traits(31, "male", "caucasian"), seed=0, size=32, resolution_mm=4.0, shape="procedural", surface="oil")
    assert m.surface_fresnel is False
    wi, wo = merl_bin_directions(0.0)
    rng = np.random.default_rng(3)
    rows = rng.choice(np.flatnonzero((wi[:, 2] > 0.05) & (wo[:, 2] > 0.05)), 2000, replace=False)
    for k, spec in enumerate(oil_lobe_specs()):  # the tables are the analytic lobes
        np.testing.assert_allclose(oil_basis().tables[rows, k], evaluate_lobe(spec, wi[rows], wo[rows]),
                                   rtol=2e-6, atol=1e-7, err_msg=spec.name)
    uv = np.array([[0.5, 0.5]])
    n = m.normal[16, 16] / np.linalg.norm(m.normal[16, 16])
    t = np.cross(n, [0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    t /= np.linalg.norm(t)
    d_i = 0.8 * n + 0.6 * t
    d_o = 0.7 * n - np.sqrt(1 - 0.49) * t
    got = m.surface_term(uv, d_i[None], d_o[None], normal=n[None])
    with_fr = dataclasses.replace(m, surface_fresnel=True).surface_term(uv, d_i[None], d_o[None], normal=n[None])
    np.testing.assert_allclose(with_fr, got * fresnel_reflectance(0.8, 1.3), rtol=1e-6)


def test_weights_split_the_coverage_between_bracketing_roughnesses():
    c = oil_weights(np.array([0.1, OIL_ROUGHNESS[1], 0.25, 0.9]), np.array([1.0, 2.0, 1.0, 0.5]))
    cover = 1.0 - np.exp(-np.array([1.0, 2.0, 1.0, 0.5]))
    np.testing.assert_allclose(c[:, :-1].sum(axis=1), cover, rtol=1e-6)
    assert c[0, 0] == pytest.approx(cover[0]) and c[3, 4] == pytest.approx(cover[3])  # clamped to the ends
    assert c[1, 1] == pytest.approx(cover[1], rel=1e-6)
    assert c[2, 1] > 0 and c[2, 2] > 0 and np.count_nonzero(c[:, :-1] > 0, axis=1).max() <= 2
    assert oil_weights(np.array([0.3]), np.array([0.0]))[0, :-1].sum() == 0.0
    with pytest.raises(InputError, match="roughness"):
        oil_weights(np.array([0.0]), np.array([1.0]))
    with pytest.raises(InputError, match="shape"):
        oil_weights(np.ones(2), np.ones(3))


def test_every_texel_conserves_energy_at_every_incidence():
    """Oil layer + subsurface of every texel of a subject: directional albedo <= 1 (measured max 0.63).

    The lobes' albedo by half-vector quadrature (64 x 128) at 40 incidences up to 89.5°; the
    subsurface term ``Ft a Rd`` with the subject's true diffuse reflectance and its weighting's
    incidence gain (the angular weighting: the light that enters at grazing re-emerges more).
    """
    m = make_subject(Traits(31, "male", "caucasian"), seed=0, size=64, resolution_mm=3.0, shape="procedural", subsurface="transport",
                     surface="oil")
    m.validate()
    assert m.basis.names == tuple(s.name for s in oil_lobe_specs()) and m.provenance["surface"] == "oil"
    skin = m.albedo[..., 0] > 0.02
    assert m.weighting == "angular"
    alpha = m.reduced_albedo(m.albedo[skin])
    a = whole_albedo(m.coeffs[skin], m.albedo[skin], np.radians(np.linspace(0.0, 89.5, 40)), alpha_prime=alpha)
    print(f"largest whole albedo {a.max():.3f} over {skin.sum()} texels")
    assert a.max() <= 1.0
    assert a.max() > 0.3  # not vacuous: bright skin and a grazing oil film
