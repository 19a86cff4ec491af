"""The whole fit on the small virtual capture: a valid model, albedo recovery, NMF vs full basis.

The relighting error is measured (printed) but not yet asserted against the
issue's 5 % target: on this small capture (128^2, 39 training lights) the
fitted model relights a held-out light at ~10 % relative RMSE, the ground
truth itself at ~1.5 % (sensor noise): work in progress.
"""

import numpy as np
import pytest

from faceskin.fit.evaluate import relighting_error
from faceskin.fit.pipeline import FitOptions, fit_capture, subset_capture


@pytest.fixture(scope="module")
def fitted(capture, small_basis, capture_size):
    held_out_light = len(capture.rig.lights) - 1
    train = subset_capture(capture, lights=range(held_out_light))
    res = fit_capture(train, small_basis, FitOptions(size=capture_size, n_nmf=3, nmf_ks=(1, 2, 3, 4)),
                      progress=False)
    return res, held_out_light


def test_fit_gives_a_valid_model(fitted, capture_size):
    res, _ = fitted
    res.model.validate()
    assert res.model.basis.n_basis == 3
    assert res.counts["n_samples"] > 0 and res.counts["badly_conditioned"] < 0.2 * capture_size ** 2


def test_albedo_recovery_on_measured_texels(fitted, ground_truth):
    res, _ = fitted
    gt = ground_truth.albedo
    measured = res.model.albedo.sum(axis=2) > 0
    rel = np.abs(res.model.albedo - gt)[measured] / gt[measured]
    med = np.median(rel, axis=0)
    print("albedo median relative error per channel:", med)
    assert np.all(med < 0.05)


def test_nmf_refit_close_to_the_full_basis(fitted):
    res, _ = fitted
    print("median relative residual: full", res.residual_full, "NMF", res.residual_nmf)
    assert res.residual_nmf <= 1.10 * res.residual_full


def test_subset_capture_maps_indices(capture):
    sub = subset_capture(capture, cameras=[2, 0], lights=[5])
    assert len(sub.rig.cameras) == 2 and len(sub.rig.lights) == 1
    np.testing.assert_array_equal(sub.images[(1, 0)], capture.images[(0, 5)])
    assert (2, 0) not in sub.images and len(sub.images) == 2


def test_relighting_error_is_measured(fitted, capture):
    res, held = fitted
    err = relighting_error(res.model, capture, [(0, held), (3, held)])
    print("held-out light relighting relative RMSE:", err["rmse_rel"])
    assert np.isfinite(err["rmse_rel"]) and err["rmse_rel"] > 0
