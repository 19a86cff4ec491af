"""Splatting and pull-push: exact where data exists, constants exact, ramps approximately."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.geometry.pushpull import fill_holes, push_pull, splat


def _ramp(h, w):
    r, c = np.mgrid[0:h, 0:w]
    return 0.3 + 0.01 * r - 0.02 * c  # per-texel slope 0.01 / 0.02


def test_known_texels_kept_bit_exactly():
    rng = np.random.default_rng(0)
    img = rng.normal(size=(64, 64, 3))
    weight = rng.uniform(0.0, 2.0, size=(64, 64)) * (rng.uniform(size=(64, 64)) < 0.3)
    out = push_pull(np.where(weight[:, :, None] > 0, img, np.nan), weight)  # unknown texels may be NaN
    known = weight > 0
    np.testing.assert_array_equal(out[known], img[known])
    assert np.isfinite(out).all()


@pytest.mark.parametrize("shape", [(64, 64), (37, 53), (1, 9)])
def test_constant_is_filled_exactly(shape):
    rng = np.random.default_rng(1)
    mask = rng.uniform(size=shape) < 0.05
    mask.flat[0] = True
    out = fill_holes(np.where(mask, 0.7, -5.0), mask)
    np.testing.assert_allclose(out, 0.7, rtol=0, atol=1e-14)


def test_linear_ramp_filled_approximately():
    h, w = 64, 64
    truth = _ramp(h, w)
    rng = np.random.default_rng(2)
    scattered = rng.uniform(size=(h, w)) < 0.3
    out = fill_holes(truth, scattered)
    # pull-push is not a linear interpolator: the pulled averages are off-centre by up to a
    # texel, more at the image border where nothing lies beyond (measured: max 0.022 inside a
    # 4-texel margin, 0.059 at the border, mean 0.0041; the ramp changes 0.022 per texel)
    err = np.abs(out - truth)
    assert err[4:-4, 4:-4].max() < 0.035
    assert err.max() < 0.09
    assert err.mean() < 0.006
    # a 16 x 16 hole in the middle; every filled value is a convex combination of known ones
    block = np.ones((h, w), dtype=bool)
    block[24:40, 24:40] = False
    out = fill_holes(truth, block)
    hole = ~block
    assert out.min() >= truth[block].min() - 1e-12 and out.max() <= truth[block].max() + 1e-12
    assert np.abs(out - truth)[hole].max() < 0.02  # measured 0.011


def test_splat_nearest_means_and_weights():
    size = 8
    uv = np.array([[0.5 / 8, 0.5 / 8], [0.55 / 8, 0.45 / 8], [3.5 / 8, 6.5 / 8], [1.0, 1.0]])
    vals = np.array([[1.0, 10.0], [3.0, 30.0], [5.0, 50.0], [7.0, 70.0]])
    img, wt = splat(uv, vals, size, weights=[1.0, 3.0, 2.0, 1.0])
    assert img.shape == (8, 8, 2) and wt.shape == (8, 8)
    np.testing.assert_allclose(img[0, 0], [(1 + 9) / 4, (10 + 90) / 4])  # weighted mean
    assert wt[0, 0] == 4.0
    np.testing.assert_array_equal(img[6, 3], [5.0, 50.0])  # row from v, column from u
    np.testing.assert_array_equal(img[7, 7], [7.0, 70.0])  # uv = 1 lands in the last texel
    assert wt.sum() == 7.0 and np.count_nonzero(wt) == 3


def test_splat_bilinear_then_push_pull_reconstructs_a_plane():
    size = 64
    rng = np.random.default_rng(3)
    uv = rng.uniform(size=(3000, 2))
    f = 0.2 + 0.5 * uv[:, 0] - 0.3 * uv[:, 1]
    img, wt = splat(uv, f, size, kernel="bilinear")
    np.testing.assert_allclose(wt.sum(), 3000.0)  # bilinear weights partition each sample
    out = push_pull(img, wt)[:, :, 0]
    c = (np.arange(size) + 0.5) / size
    truth = 0.2 + 0.5 * c[None, :] - 0.3 * c[:, None]
    # each texel averages samples within a texel of its centre: error ~ slope x 1 texel = 0.5 / 64
    # (measured max 0.012)
    assert np.abs(out - truth).max() < 0.02


def test_errors():
    with pytest.raises(InputError, match="at least one"):
        push_pull(np.zeros((4, 4)), np.zeros((4, 4)))
    with pytest.raises(InputError, match="share"):
        push_pull(np.zeros((4, 4)), np.ones((4, 5)))
    with pytest.raises(InputError, match=">= 0"):
        push_pull(np.zeros((4, 4)), -np.ones((4, 4)))
    with pytest.raises(InputError, match="boolean"):
        fill_holes(np.zeros((4, 4)), np.ones((4, 4)))
    with pytest.raises(InputError, match="kernel"):
        splat(np.zeros((1, 2)), np.zeros(1), 4, kernel="gauss")
    with pytest.raises(InputError, match=r"values must have shape"):
        splat(np.zeros((2, 2)), np.zeros(3), 4)
