"""Diffuse albedo (stable minimum) and the interface reflection handed to the specular fit."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.fit.diffuse import AlbedoOptions, albedo_from_tile, estimate_albedo, interface_reflection
from faceskin.model.fresnel import fresnel_reflectance, fresnel_transmittance

RNG = np.random.default_rng(3)
RD = np.array([0.52, 0.37, 0.29])


def _normals(n, max_deg):
    theta = np.radians(RNG.uniform(0, max_deg, n))
    phi = RNG.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=1)


def _skin(rd=RD, specular=0.0, eta=1.3):
    """fr_cos = (Rd/pi) Ft Ft cos_i + Fr fs cos_i with a white Phong-like fs (exactly known)."""

    def fr_cos(wi, wo, n, *_):
        ci = np.einsum("ij,ij->i", wi, n)
        co = np.einsum("ij,ij->i", wo, n)
        diffuse = np.outer(fresnel_transmittance(ci, eta) * fresnel_transmittance(co, eta) * ci, rd) / np.pi
        r = 2 * ci[:, None] * n - wi
        fs = specular * np.clip(np.einsum("ij,ij->i", r, wo), 0, None) ** 40
        return diffuse + (fresnel_reflectance(ci, eta) * fs * ci)[:, None]

    return fr_cos


def _ratios(tile, normals, min_cos, eta=1.3):
    """Independent per-sample pi fr / (Ft Ft) and the grazing mask."""
    n = normals[tile.sample_surfel]
    ci = np.einsum("ij,ij->i", tile.wi, n)
    co = np.einsum("ij,ij->i", tile.wo, n)
    ok = (ci > min_cos) & (co > min_cos)
    with np.errstate(divide="ignore", invalid="ignore"):
        v = np.pi * np.asarray(tile.fr_cos, np.float64) / (ci * fresnel_transmittance(ci, eta)
                                                           * fresnel_transmittance(co, eta))[:, None]
    return v, ok


def test_exact_albedo_of_the_model(make_tile):
    n_true = _normals(12, 30)
    tile = make_tile(n_true, None, _skin(specular=0.0))
    r = albedo_from_tile(tile, normals=n_true)
    np.testing.assert_allclose(r.rd, np.broadcast_to(RD, r.rd.shape), rtol=2e-6)
    # a highlight only raises samples: the stable minimum still finds Rd exactly
    tile_s = make_tile(n_true, None, _skin(specular=2.0))
    assert (np.asarray(tile_s.fr_cos) > np.asarray(tile.fr_cos) * 1.05).any(axis=1).mean() > 0.01
    np.testing.assert_allclose(albedo_from_tile(tile_s, normals=n_true).rd, r.rd, rtol=2e-6)
    # a wrong normal biases it: the cosines matter
    tilted = _normals(12, 30)
    assert np.abs(albedo_from_tile(tile, normals=tilted).rd / RD - 1).max() > 0.01


@pytest.mark.parametrize("discard", [0, 3, 0.05, 0.3])
def test_discard_semantics(make_tile, discard):
    n_true = _normals(8, 20)

    def noisy(wi, wo, n, surf, cam, light):
        rng = np.random.default_rng(0)
        return _skin()(wi, wo, n) * (1 + 0.05 * rng.standard_normal((wi.shape[0], 3)))

    tile = make_tile(n_true, None, noisy)
    r = albedo_from_tile(tile, normals=n_true, discard=discard, min_cos=0.4)
    v, ok = _ratios(tile, n_true, 0.4)
    for j in range(8):
        s = slice(tile.offsets[j], tile.offsets[j + 1])
        vals = np.sort(v[s][ok[s]], axis=0)
        k = discard if isinstance(discard, int) else int(np.floor(discard * vals.shape[0]))
        assert r.n_used[j] == vals.shape[0]
        np.testing.assert_allclose(r.rd[j], vals[k], rtol=1e-12)


def test_too_few_samples_give_nan(make_tile):
    n_true = _normals(3, 10)
    tile = make_tile(n_true, None, _skin())
    r = albedo_from_tile(tile, normals=n_true, min_samples=10_000)
    assert np.isnan(r.rd).all() and not r.valid.any()


def test_interface_reflection_is_the_surface_term(make_tile):
    n_true = _normals(10, 25)
    tile = make_tile(n_true, None, _skin(specular=1.5))
    rd = albedo_from_tile(tile, normals=n_true)
    ir = interface_reflection(tile, rd)
    # the surface term of the model, Fr fs cos_i, white
    ci = ir.cos_i
    wi, wo, n = tile.wi, tile.wo, n_true[tile.sample_surfel]
    r = 2 * ci[:, None] * n - wi
    expect = fresnel_reflectance(ci) * 1.5 * np.clip(np.einsum("ij,ij->i", r, wo), 0, None) ** 40 * ci
    scale = np.abs(np.asarray(tile.fr_cos)).max()
    np.testing.assert_allclose(ir.r_cos, expect, atol=3e-6 * scale)
    np.testing.assert_allclose(ir.r_cos_rgb, np.repeat(expect[:, None], 3, 1), atol=3e-6 * scale)
    assert ir.valid.all()
    np.testing.assert_allclose(ir.wi_local[:, 2], ci, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(ir.wo_local, axis=1), 1.0, atol=1e-12)
    assert np.array_equal(interface_reflection(tile, rd, reduce="min").r_cos, ir.r_cos_rgb.min(axis=1))
    # the padded (P, n) layout of the specular fit holds the same samples, padding invalid
    pad = ir.padded()
    counts = np.diff(tile.offsets)
    assert pad["reflectance"].shape == (10, counts.max()) and pad["valid"].sum() == ir.valid.sum()
    for j in (0, 9):
        s = slice(tile.offsets[j], tile.offsets[j + 1])
        np.testing.assert_array_equal(pad["reflectance"][j, :counts[j]], ir.r_cos[s])
        np.testing.assert_array_equal(pad["wi_local"][j, :counts[j]], ir.wi_local[s])
        assert not pad["valid"][j, counts[j]:].any()
    np.testing.assert_allclose(np.linalg.norm(pad["wo_local"], axis=2), 1.0, atol=1e-12)
    assert ir.padded(5)["valid"].shape == (10, 5)


def test_albedo_on_the_virtual_capture(lumitexels, normals, gt_texels):
    """Measured (defaults, chromatic normals): median relative error (-1.7, -2.0, -2.2) %, 95th pct |error| 12.9 %.

    The subject's surface term is capped at a directional albedo of 0.9 (``synth.subject.ENERGY_CAP``);
    before the cap its stronger highlights biased the stable minimum up ((+0.3, +0.7, +1.1) %, 8 %).
    """
    seen3 = lumitexels.counts.n_cameras >= 3
    r = estimate_albedo(lumitexels, normals=normals)
    ok = seen3 & r.valid
    assert ok.sum() > 0.99 * seen3.sum()
    rel = r.rd[ok] / gt_texels["albedo"][ok] - 1.0
    med = np.median(rel, axis=0)
    assert (np.abs(med) < 0.045).all(), med
    assert (np.median(np.abs(rel), axis=0) < 0.05).all()
    assert (np.percentile(np.abs(rel), 95, axis=0) < 0.2).all()
    # the literal minimum (and a median) are measurably worse: the stable minimum is a real choice
    plain = estimate_albedo(lumitexels, normals=normals, discard=0, min_cos=0.3)
    p95_plain = np.percentile(np.abs(plain.rd[ok] / gt_texels["albedo"][ok] - 1.0), 95, axis=0)
    assert (p95_plain > 1.5 * np.percentile(np.abs(rel), 95, axis=0)).all()
    median = estimate_albedo(lumitexels, normals=normals, discard=0.5)
    assert (np.median(median.rd[ok] / gt_texels["albedo"][ok] - 1.0, axis=0) > med + 0.015).all()
    # the interface reflection of the capture: mostly small, positive where the highlight is
    tile = lumitexels.tile(0)
    ir = interface_reflection(tile, r)
    d = np.asarray(tile.fr_cos).mean(axis=1)
    frac = ir.r_cos[ir.valid] / d[ir.valid]
    assert -0.1 < np.median(frac) < 0.2 and np.percentile(frac, 99) > 0.3


def test_bad_options(make_tile, lumitexels):
    tile = make_tile(_normals(2, 10), None, _skin())
    for kw, msg in [({"discard": -1}, "discard"), ({"discard": 1.5}, "fraction"), ({"discard": True}, "discard"),
                    ({"min_cos": 1.0}, "min_cos"), ({"min_samples": 0}, "min_samples"), ({"eta": 0.0}, "eta"),
                    ({"normals": np.zeros((2, 3))}, "non-zero"), ({"normals": np.ones((3, 3))}, "normals")]:
        with pytest.raises(InputError, match=msg):
            albedo_from_tile(tile, **kw)
    with pytest.raises(InputError, match="LumitexelStore"):
        estimate_albedo(tile)
    with pytest.raises(InputError, match="no option 'k'"):
        albedo_from_tile(tile, k=2)
    opts = AlbedoOptions(discard=0, min_cos=0.3)
    assert np.array_equal(albedo_from_tile(tile, opts).rd, albedo_from_tile(tile, discard=0, min_cos=0.3).rd, equal_nan=True)
    r = albedo_from_tile(tile)
    with pytest.raises(InputError, match="reduce"):
        interface_reflection(tile, r, reduce="max")
    with pytest.raises(InputError, match="surfels"):
        interface_reflection(lumitexels.tile(0), r)


def test_refine_albedo_is_exact_with_the_true_surface_term(make_tile):
    """With the exact surface term subtracted the least-squares Rd is the true one, where the stable minimum is biased."""
    from faceskin.fit.diffuse import refine_albedo

    n_true = _normals(12, 25)
    tile = make_tile(n_true, None, _skin(specular=1.5))
    start = albedo_from_tile(tile, normals=n_true, discard=0.25)
    wi, wo, n = tile.wi, tile.wo, n_true[tile.sample_surfel]
    ci = np.einsum("ij,ij->i", wi, n)
    r = 2 * ci[:, None] * n - wi
    surface = fresnel_reflectance(ci) * 1.5 * np.clip(np.einsum("ij,ij->i", r, wo), 0, None) ** 40 * ci
    rd = refine_albedo(tile, start, surface)
    np.testing.assert_allclose(rd, np.broadcast_to(RD, rd.shape), rtol=1e-5)
    # without the surface term the high-specular samples are left out (max_surface), still close
    rough = refine_albedo(tile, start, np.zeros_like(surface))
    assert np.abs(rough / RD - 1).max() < 0.05
    with pytest.raises(InputError, match="surface_cos"):
        refine_albedo(tile, start, surface[:-1])
    with pytest.raises(InputError, match="NaN"):
        refine_albedo(tile, start, np.full_like(surface, np.nan))


def test_angular_weighting_is_fitted_in_its_own_units(make_tile):
    """Skin whose diffuse term has transport's angular shape: the factor makes the refined Rd exact.

    ``fr_cos = W_angular(wi, wo) Rd cos_i + Fr fs cos_i`` (model.bssrdf); the
    refinement with :func:`diffuse_factor` returns ``Rd`` to 1e-5, the paper's
    form misses it by the shape and the normalisation (measured 5-10 %).
    """
    from dataclasses import replace

    from faceskin.fit.diffuse import diffuse_factor, refine_albedo
    from faceskin.model import bssrdf

    alpha = bssrdf.get("pbd").reduced_albedo_from_rd(RD)

    def fr_cos(wi, wo, n, *_):
        ci = np.einsum("ij,ij->i", wi, n)
        co = np.einsum("ij,ij->i", wo, n)
        w = bssrdf.directional_weight(np.clip(ci, 0, 1)[:, None], np.clip(co, 0, 1)[:, None], 1.3, "angular",
                                      alpha_prime=alpha)
        r = 2 * ci[:, None] * n - wi
        fs = 1.5 * np.clip(np.einsum("ij,ij->i", r, wo), 0, None) ** 40
        return w * RD * ci[:, None] + (fresnel_reflectance(ci, 1.3) * fs * ci)[:, None]

    n_true = _normals(12, 25)
    tile = make_tile(n_true, None, fr_cos)
    start = replace(albedo_from_tile(tile, normals=n_true, discard=0.25), rd=np.broadcast_to(RD, (12, 3)).copy())
    wi, wo, n = tile.wi, tile.wo, n_true[tile.sample_surfel]
    ci = np.einsum("ij,ij->i", wi, n)
    r = 2 * ci[:, None] * n - wi
    surface = fresnel_reflectance(ci) * 1.5 * np.clip(np.einsum("ij,ij->i", r, wo), 0, None) ** 40 * ci
    g = diffuse_factor(tile, start, "pbd", "angular")
    rd = refine_albedo(tile, start, surface, diffuse_factor=g)
    np.testing.assert_allclose(rd, np.broadcast_to(RD, rd.shape), rtol=1e-5)
    paper = refine_albedo(tile, start, surface)
    assert np.abs(paper / RD - 1).min() > 0.03
    assert diffuse_factor(tile, start, "pbd", "paper") is None
    # the interface reflection under the same factor is the surface term alone (to the float32 data)
    ir = interface_reflection(tile, start, diffuse_factor=g)
    np.testing.assert_allclose(ir.r_cos_rgb[ir.valid], np.repeat(surface[ir.valid, None], 3, 1), atol=5e-8)
    with pytest.raises(InputError, match="diffuse_factor"):
        interface_reflection(tile, start, diffuse_factor=g[:-1])


@pytest.mark.parametrize("weighting", ["paper", "normalized", "angular"])
def test_model_and_paper_units_invert_each_other(weighting):
    from faceskin.fit.diffuse import model_units, paper_units

    rd = np.array([[0.55, 0.35, 0.25], [0.3, 0.1, 0.05], [np.nan, np.nan, np.nan]])
    back = paper_units(model_units(rd, "pbd", weighting), "pbd", weighting)
    np.testing.assert_allclose(back[:2], rd[:2], rtol=1e-5)
    assert np.isnan(back[2]).all()
    if weighting != "paper":  # the other weightings return more light per unit Rd: the same light is less Rd
        assert (model_units(rd[:2], "pbd", weighting) < rd[:2]).all()
