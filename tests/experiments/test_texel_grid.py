"""The texel-grid and quilting measures of faceskin.experiments.recovery (issue 17), on images with known content."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.experiments.recovery import map_quilting, texel_grid

SIZE = 64  # map texels
PX = 5     # pixels per texel


def _image(pattern: float, seed: int = 0):
    """A 320^2 image of smooth shading and pixel noise, plus a texel-locked pattern of relative amplitude ``pattern``."""
    n = SIZE * PX
    rng = np.random.default_rng(seed)
    c = (np.arange(n) + 0.5) / n
    u, v = np.meshgrid(c, c)
    uv = np.stack([u, v], -1)
    shade = 1.0 + 0.3 * np.sin(3 * u) * np.cos(2 * v)
    fu, fv = np.mod(u * SIZE - 0.5, 1.0), np.mod(v * SIZE - 0.5, 1.0)
    grid = pattern * (np.abs(fu - 0.5) + np.abs(fv - 0.5) - 0.5) * 2  # the kinks of a lookup, zero mean
    y = shade * (1.0 + grid) * (1.0 + 0.01 * rng.standard_normal((n, n)))
    return np.repeat(y[..., None] / 3, 3, axis=2), uv, np.ones((n, n), bool)


def test_texel_grid_finds_a_texel_locked_pattern_and_only_that():
    img, uv, mask = _image(0.01)
    g = texel_grid(img, uv, mask, SIZE)
    assert g["texel_px"] == pytest.approx(PX, rel=0.01)
    # a 1 % lookup pattern (visible): measured amplitude 0.0036 over a control of 0.00007, ratio 3.57 (the
    # control below GRID_FLOOR, 0.1 %, divides as the floor)
    assert g["ratio"] > 2.5 and 0.002 < g["amplitude"] < 0.01, g
    img, uv, mask = _image(0.0)
    g0 = texel_grid(img, uv, mask, SIZE)
    assert g0["ratio"] < 0.5 and g0["amplitude"] < 0.001, g0  # measured 0.0 / 0.0


def test_texel_grid_refuses_too_few_pixels():
    img, uv, mask = _image(0.0)
    with pytest.raises(InputError):
        texel_grid(img[:10, :10], uv[:10, :10], mask[:10, :10], SIZE)


def test_map_quilting_of_a_smooth_and_a_blocky_map():
    c = (np.arange(SIZE) + 0.5) / SIZE
    u, v = np.meshgrid(c, c)
    smooth = (0.5 + 0.1 * np.sin(6 * u) * np.cos(5 * v))[..., None]
    texels = np.argwhere(np.ones((SIZE, SIZE), bool))
    q_smooth = map_quilting(smooth, texels, SIZE)
    rng = np.random.default_rng(1)
    noisy = smooth + 0.05 * rng.standard_normal(smooth.shape)  # 10 % texel noise: RMS difference sqrt(2) x 0.05
    q_noisy = map_quilting(noisy, texels, SIZE)
    assert q_smooth < 0.01
    assert q_noisy == pytest.approx(np.sqrt(2) * 0.05 / np.sqrt(np.mean(smooth ** 2)), rel=0.1)
