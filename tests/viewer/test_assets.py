"""The viewer's assets (faceskin.viewer.assets): the basis resampling, the float16 scaling, the constants."""

from __future__ import annotations

import json

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model import halfdiff
from faceskin.viewer.assets import BASIS_SHAPE, FLOAT16_LIMIT, build_assets, resample_basis


def test_resample_basis_averages_each_block():
    rng = np.random.default_rng(0)
    t = rng.uniform(0, 1, (halfdiff.N_SAMPLES, 2)).astype(np.float32)
    r = resample_basis(t, (90, 30, 30))
    assert r.shape == (90, 30, 30, 2)
    full = t.reshape(90, 90, 180, 2).astype(np.float64)
    assert np.allclose(r[7, 4, 5], full[7, 12:15, 30:36].mean(axis=(0, 1)))
    assert np.allclose(r.mean(axis=(0, 1, 2)), full.mean(axis=(0, 1, 2)))
    with pytest.raises(InputError):
        resample_basis(t, (90, 7, 30))


def test_scene_json_carries_the_models_constants(small_model, assets):
    scene = json.loads(assets.files["scene.json"])
    assert scene["eta"] == pytest.approx(small_model.eta)
    assert scene["fit_space"] == small_model.fit_space
    assert scene["surface_fresnel"] is bool(small_model.surface_fresnel)
    assert scene["basis"]["shape"] == list(BASIS_SHAPE)
    # only the basis BRDFs some texel uses travel; their coefficients are the model's
    used = [small_model.basis.names.index(n) for n in scene["basis"]["names"]]
    assert set(np.flatnonzero(small_model.coeffs.reshape(-1, small_model.basis.n_basis).max(0) > 0)) == set(used)
    s = small_model.size
    coeffs = np.frombuffer(assets.files["coeffs.bin"], np.float16).reshape(scene["basis"]["groups"], s, s, 4)
    k = used[0]
    assert np.allclose(coeffs[0, ..., 0], small_model.coeffs[..., k] * scene["basis"]["scale"][0], rtol=2e-3,
                       atol=1e-6)
    from faceskin.render.sum_of_gaussians import default_sog_table

    table = default_sog_table(small_model.eta, small_model.subsurface)
    assert scene["sog"]["variances_mm2"] == pytest.approx(table.variances_mm2.tolist())
    sog = np.frombuffer(assets.files["sog.bin"], np.float16).reshape(scene["sog"]["layers"], table.rd.size,
                                                                      table.log_translucency.size, 4)
    assert np.allclose(sog[1, 5, 7, 1], table.fractions[5, 7, 5], rtol=2e-3, atol=1e-6)
    # the texture holds the full tables to a few per cent (the page checks itself against the resampled values)
    c = scene["checks"]["surface_brdf"]
    assert np.allclose(c["value"], c["full_table"], rtol=0.05, atol=1e-6)
    # the albedo map as float16, row 0 at the top
    alb = np.frombuffer(assets.files["albedo.bin"], np.float16).reshape(s, s, 4)
    assert np.allclose(alb[..., :3], small_model.albedo, atol=1e-3)


def test_a_basis_beyond_float16_is_scaled_and_the_product_kept(small_model):
    import dataclasses

    from faceskin.model.brdf import BRDFBasis

    big = BRDFBasis(small_model.basis.tables * np.float32(1e3), small_model.basis.names, small_model.basis.space)
    model = dataclasses.replace(small_model, basis=big)
    a = build_assets(model, n_lights=1)
    scene = a.scene
    assert max(scene["basis"]["scale"]) > 1.0
    basis = np.frombuffer(a.files["basis.bin"], np.float16).astype(np.float64)
    assert np.isfinite(basis).all() and np.abs(basis).max() <= FLOAT16_LIMIT * 1.001
    # the checks' coefficients carry the scale: the product c_k b_k is the model's, 1000x the original
    ref = build_assets(small_model, n_lights=1).scene["checks"]["surface_brdf"]["value"]
    assert np.allclose(scene["checks"]["surface_brdf"]["value"], np.asarray(ref) * 1e3, rtol=1e-6)


def test_a_bad_model_is_one_clear_error(small_model):
    import dataclasses

    albedo = small_model.albedo.copy()
    albedo[3, 4, 1] = np.nan
    with pytest.raises(InputError, match="albedo"):
        build_assets(dataclasses.replace(small_model, albedo=albedo))
