"""The whole fit on the small virtual capture: a valid model, recovery against the ground truth, NMF vs full basis.

The capture is small (40 lights, 8 cameras, 128^2): held out by
``holdout_split`` are lights 7, 22, 37 and camera 4. Measured figures
(``pytest -s`` prints them; the subject's surface capped at a directional
albedo of 0.9, ``synth.subject.ENERGY_CAP``, and the fit's energy bound 1):
normals median 1.03°, p95 5.4°; albedo median (0.53, 0.67, 0.81) %; sigma_tr
within 0.13 %; NMF / full residual 1.0003; relighting (NMF-3 model) held-out
lights 13.0 %, held-out camera 5.1 % (ground truth 1.5 % / 1.6 %); 21 of
11,957 lumitexels flagged by the energy bound. The bounds are about twice these. With 37 lights the held-out side
lights (rim-lit, grazing highlights) are far from any training light; the
issue's targets are for the demo's 16 x 150 capture (``faceskin demo``).
Earlier figures: docs/experiments.md.
"""

import numpy as np
import pytest

from faceskin.experiments.recovery import holdout_split, recovery, relighting_error
from faceskin.fit.pipeline import FitOptions, fit_capture, subset_capture


@pytest.fixture(scope="module")
def fitted(capture, small_basis, capture_size, ground_truth):
    hold = holdout_split(capture.rig)
    train = subset_capture(capture, cameras=hold.train_cameras, lights=hold.train_lights)
    res = fit_capture(train, small_basis, FitOptions(size=capture_size, n_nmf=3, nmf_ks=(1, 2, 3, 4), extra_ks=(1,),
                                                     extra_subsurface=(("pbd", "normalized"),)),
                      progress=False)
    rec = recovery(res, capture, ground_truth, hold)
    print({k: v for k, v in rec.items()}, res.counts["unphysical_nmf"], res.texels.shape[0])
    return res, hold, rec


def test_fit_gives_a_valid_model(fitted, capture_size):
    res, _, _ = fitted
    res.model.validate()
    assert res.model.basis.n_basis == 3
    assert res.counts["n_samples"] > 0 and res.counts["badly_conditioned"] < 0.2 * capture_size ** 2


def test_albedo_recovery_on_measured_texels(fitted, ground_truth):
    res, _, _ = fitted
    gt = ground_truth.albedo
    measured = res.model.albedo.sum(axis=2) > 0
    rel = np.abs(res.model.albedo - gt)[measured] / gt[measured]
    med = np.median(rel, axis=0)
    print("albedo median relative error per channel:", med)
    assert np.all(med < [0.020, 0.024, 0.027])  # measured (0.97, 1.16, 1.35) %


def test_nmf_refit_close_to_the_full_basis(fitted):
    res, _, _ = fitted
    print("median relative residual: full", res.residual_full, "NMF", res.residual_nmf)
    assert res.residual_nmf <= 1.008 * res.residual_full  # measured 1.0036


def test_subset_capture_maps_indices(capture):
    sub = subset_capture(capture, cameras=[2, 0], lights=[5])
    assert len(sub.rig.cameras) == 2 and len(sub.rig.lights) == 1
    np.testing.assert_array_equal(sub.images[(1, 0)], capture.images[(0, 5)])
    assert (2, 0) not in sub.images and len(sub.images) == 2


def test_recovery_figures(fitted):
    """Measured: see the printed dict (pytest -s)."""
    res, hold, rec = fitted
    assert rec["normal_median_deg"] <= 1.5 and rec["normal_p95_deg"] <= 7.0
    assert (rec["albedo_median_rel"] <= [0.010, 0.013, 0.015]).all()
    for loc, err in rec["sigma_tr_rel"].items():
        assert (err <= 0.003).all(), loc  # measured <= 0.13 %
    # the ground truth relights at the sensor-noise floor; the fit within the bounds measured on this capture
    assert rec["relight_lights_truth"] < 0.03 and rec["relight_camera_truth"] < 0.03
    assert rec["relight_lights"] < 0.26 and rec["relight_camera"] < 0.10  # measured 13.0 / 5.1 %
    # lumitexels whose NMF surface term breaks the energy bound are flagged and filled: measured 21 of 11,957
    assert res.counts["unphysical_nmf"] <= 45


def test_models_by_k(fitted, capture):
    res, hold, _ = fitted
    assert sorted(res.models_by_k) == [1, 3] and res.models_by_k[3] is res.model
    assert "NMF basis: data refit (k=1)" in res.timings  # the extra model's basis is refitted in the data space
    one = res.models_by_k[1]
    one.validate()
    assert one.basis.n_basis == 1 and one.coeffs.shape[-1] == 1
    # one basis BRDF relights measurably worse than three (Figure 7)
    e1 = relighting_error(one, capture, hold.light_pairs[:3])["rmse_rel"]
    e3 = relighting_error(res.model, capture, hold.light_pairs[:3])["rmse_rel"]
    assert e3 < e1


def test_untrusted_normals_keep_the_scan_normal(lumitexels, normals, capture_size):
    """normal_fill="scan": the texel of every untrusted lumitexel holds the scan's smooth normal, the trusted ones
    their estimate; "interpolate" (the paper's) fills the untrusted ones from their neighbours instead."""
    from faceskin.errors import InputError
    from faceskin.fit.pipeline import bake_normals

    sset = lumitexels.surfel_set
    est = normals.normal
    rng = np.random.default_rng(4)
    good = rng.random(len(sset)) > 0.3
    maps_s = bake_normals(lumitexels, {"normal": est, "other": est}, good, size=capture_size, fill="scan")
    maps_i = bake_normals(lumitexels, {"normal": est, "other": est}, good, size=capture_size, fill="interpolate")
    for m in (*maps_s.values(), *maps_i.values()):  # every map unit length, gutters included
        np.testing.assert_allclose(np.linalg.norm(m, axis=2), 1.0, atol=1e-5)
    scan, interp = maps_s["normal"], maps_i["normal"]
    r, c = sset.texels[:, 0], sset.texels[:, 1]
    unit = est / np.linalg.norm(est, axis=1, keepdims=True)
    np.testing.assert_allclose(scan[r[good], c[good]], unit[good], atol=1e-6)
    np.testing.assert_allclose(scan[r[~good], c[~good]], sset.surfels.normal[~good], atol=1e-6)
    np.testing.assert_allclose(interp[r[good], c[good]], unit[good], atol=1e-6)
    # the interpolated fill differs from the scan's normal on the untrusted texels (not the same map)
    dev = np.degrees(np.arccos(np.clip(np.sum(interp[r[~good], c[~good]] * sset.surfels.normal[~good], axis=1), -1, 1)))
    assert np.median(dev) > 0.1
    with pytest.raises(InputError, match="normal_fill"):
        bake_normals(lumitexels, {"normal": est}, good, size=capture_size, fill="nearest")
    with pytest.raises(InputError, match="good"):
        bake_normals(lumitexels, {"normal": est}, good.astype(float), size=capture_size)
    with pytest.raises(InputError, match="normals"):
        bake_normals(lumitexels, {"normal": est[:-1]}, good, size=capture_size)
    with pytest.raises(InputError, match="normal_fill"):
        fit_capture(capture=None, basis=None, options=FitOptions(normal_fill="push-pull"))
    with pytest.raises(InputError, match="choose one of"):
        fit_capture(capture=None, basis=None, options=FitOptions(extra_subsurface=(("quantized", "paper"),)))
    with pytest.raises(InputError, match="weighting"):
        fit_capture(capture=None, basis=None, options=FitOptions(weighting="lambert"))


def test_models_by_subsurface(fitted):
    """The same surface fit under another subsurface option: its own translucency fit, the albedo rescaled."""
    from faceskin.model.fresnel import diffuse_fresnel_reflectance_exact

    res, _, _ = fitted
    main = res.models_by_subsurface[("dipole", "paper")]
    other = res.models_by_subsurface[("pbd", "normalized")]
    assert main is res.model and (other.subsurface, other.weighting) == ("pbd", "normalized")
    other.validate()
    np.testing.assert_array_equal(other.coeffs, main.coeffs)
    np.testing.assert_array_equal(other.normal, main.normal)
    c = 1.0 - float(diffuse_fresnel_reflectance_exact(1.3, inside=False))
    inside = (main.albedo > 1e-3) & (main.albedo < 0.9)
    np.testing.assert_allclose(other.albedo[inside], c * main.albedo[inside], rtol=1e-5)
    assert set(res.sites_by_subsurface) == {"dipole", "pbd"}
    assert not np.array_equal(other.translucency, main.translucency)


def test_gap_by_component_is_relighting_of_each_variant(fitted, capture, ground_truth):
    """The gap table's rows are relighting errors of swapped models: the fit's and the truth's reproduce them."""
    from faceskin.experiments.recovery import gap_by_component

    res, hold, _ = fitted
    pairs = hold.camera_pairs[:2]
    gap = gap_by_component(res.model, ground_truth, capture, pairs)
    assert list(gap)[0] == "fit" and list(gap)[-1] == "truth itself (noise floor)" and len(gap) == 7
    assert gap["fit"] == pytest.approx(relighting_error(res.model, capture, pairs)["rmse_rel"], rel=1e-12)
    assert gap["truth itself (noise floor)"] == pytest.approx(
        relighting_error(ground_truth, capture, pairs)["rmse_rel"], rel=1e-12)
    # the truth is the same model as the truth with its own subsurface option
    assert gap["truth, the fit's subsurface option"] == pytest.approx(gap["truth itself (noise floor)"], rel=1e-9)
    # the fit with every map but the surface term true sits between the two (this world is the fit's own)
    assert gap["truth itself (noise floor)"] < gap["fit, true normals + albedo + translucency"] < 2 * gap["fit"]


def test_faceskin_surface_and_angular_options(tiny_capture_path, small_basis):
    """``surface_fresnel=False`` and the angular weighting: recorded in the model, a valid albedo map."""
    from faceskin.io.capture_bundle import read_capture

    cap = read_capture(tiny_capture_path)
    res = fit_capture(cap, small_basis, FitOptions(size=64, n_nmf=2, nmf_ks=(), nmf_data_iters=0, subsurface="pbd",
                                                   weighting="angular", surface_fresnel=False,
                                                   extra_subsurface=(("dipole", "paper"),)), progress=False)
    m = res.model
    m.validate()
    assert (m.surface_fresnel, m.subsurface, m.weighting) == (False, "pbd", "angular")
    assert res.model.provenance["fit"]["surface_fresnel"] is False
    paper = res.models_by_subsurface[("dipole", "paper")]
    seen = m.albedo.sum(axis=2) > 0.01
    # the angular model's Rd returns more light per unit than the paper's: the same photographs, less Rd
    assert np.median(m.albedo[seen] / paper.albedo[seen]) < 0.97


def test_a_virtual_capture_stores_the_ground_truths_physical_maps(tiny_capture_path):
    from faceskin.io.capture_bundle import GROUND_TRUTH_MAPS, read_capture
    from faceskin.io.exr import read_exr
    from faceskin.io.model_bundle import read_model
    from faceskin.synth.subject import physical_maps

    cap = read_capture(tiny_capture_path)
    stored = read_exr(cap.ground_truth_path / GROUND_TRUTH_MAPS)
    want = physical_maps(read_model(cap.ground_truth_path))
    assert set(stored) == set(want) and "sigma_a.B" in stored
    for k, v in want.items():
        np.testing.assert_array_equal(stored[k], v)


def test_the_filtered_basis_is_kept_by_content_not_identity(monkeypatch):
    """Equal tables in a new array (a population build reads the default basis afresh per face) are not
    filtered again; other tables are."""
    import numpy as np

    from faceskin.fit import pipeline
    from faceskin.model.brdf import BRDFBasis

    calls = []
    monkeypatch.setattr(pipeline, "disk_filter", lambda b, sa: calls.append(sa) or b)
    monkeypatch.setattr(pipeline, "_FILTERED", {})
    tables = np.random.default_rng(0).uniform(0.0, 1.0, (1458000, 2)).astype(np.float32)
    first = pipeline._fit_basis(BRDFBasis(tables, ("a", "b")), "linear", 0.01)
    again = pipeline._fit_basis(BRDFBasis(tables.copy(), ("a", "b")), "linear", 0.01)
    assert again is first and len(calls) == 1
    other = tables.copy()
    other[0, 0] += 1.0
    pipeline._fit_basis(BRDFBasis(other, ("a", "b")), "linear", 0.01)
    assert len(calls) == 2


def test_recovery_takes_the_truths_relighting_from_an_earlier_one(fitted, capture, ground_truth):
    """``truth_relight``: another model of the same fit reuses the ground truth's figures, the rest its own."""
    res, hold, rec = fitted
    other = res.models_by_subsurface[("pbd", "normalized")]
    got = recovery(res, capture, ground_truth, hold, model=other, truth_relight=rec)
    want = recovery(res, capture, ground_truth, hold, model=other)
    assert got.keys() == want.keys()
    for key in want:
        assert np.all(np.asarray(got[key] if key != "sigma_tr_rel" else list(got[key].values()))
                      == np.asarray(want[key] if key != "sigma_tr_rel" else list(want[key].values()))), key


def test_fits_sharing_one_lumitexel_store_equal_fresh_fits(tiny_capture_path, small_basis):
    """``lumitexels_of``: the demo's two fits of a capture read its photographs once; each fit is as if alone."""
    from dataclasses import replace

    from faceskin.errors import InputError
    from faceskin.fit.pipeline import lumitexels_of
    from faceskin.io.capture_bundle import read_capture

    cap = read_capture(tiny_capture_path)
    size = cap.images[(0, 0)].shape[0]
    paper = FitOptions(size=size, n_nmf=2, nmf_ks=())
    other = replace(paper, subsurface="pbd", weighting="angular", surface_fresnel=False)
    with lumitexels_of(cap, paper, progress=False) as store:
        shared = [fit_capture(cap, small_basis, o, progress=False, store=store) for o in (paper, other)]
        with pytest.raises(InputError, match="size"):
            fit_capture(cap, small_basis, replace(paper, size=size // 2), progress=False, store=store)
    for got, opts in zip(shared, (paper, other)):
        want = fit_capture(cap, small_basis, opts, progress=False)
        for name in ("albedo", "normal", "translucency", "coeffs"):
            np.testing.assert_array_equal(getattr(got.model, name), getattr(want.model, name), err_msg=name)
        np.testing.assert_array_equal(got.model.basis.tables, want.model.basis.tables)
