"""Surface detail: value noise, Poisson points on a mesh, area-conserving spot splats."""

import math

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model.mesh import TriMesh
from faceskin.synth.noise import sample_surface, splat_spots, value_noise


def _square(side_mm=10.0):
    """A side_mm x side_mm square of two triangles with uvs covering the unit square."""
    v = np.array([[0, 0, 0], [side_mm, 0, 0], [side_mm, side_mm, 0], [0, side_mm, 0]], float)
    return TriMesh(v, np.array([[0, 1, 2], [0, 2, 3]]), uvs=v[:, :2] / side_mm)


@pytest.mark.parametrize("radius_mm", [0.02, 0.3, 1.5])
def test_spots_keep_their_area_at_every_size(radius_mm):
    """A spot adds amplitude x pi r^2 (texels), however small it is against a texel."""
    size, uv_per_mm = 64, 0.1
    r_px = radius_mm * uv_per_mm * size
    img = splat_spots(size, [[0.5, 0.5]], [uv_per_mm], [radius_mm], [2.0], cap=False)
    assert img.sum() == pytest.approx(2.0 * math.pi * r_px ** 2, rel=1e-9)
    capped = splat_spots(size, [[0.5, 0.5]], [uv_per_mm], [radius_mm], [2.0], cap=True)
    assert capped.max() <= 2.0 + 1e-12
    assert splat_spots(size, np.zeros((0, 2)), [], [], [], cap=True).sum() == 0.0


def test_surface_points_follow_the_density():
    mesh = _square()
    rng = np.random.default_rng(0)
    pts, uvs, uv_per_mm = sample_surface(mesh, np.array([2.0, 0.0]), rng)  # 2 per mm^2 on one triangle
    assert abs(pts.shape[0] - 100) < 40  # Poisson, mean 2 x 50 mm^2
    assert np.all(pts[:, 0] >= pts[:, 1] - 1e-9)  # all on the lower-right triangle
    np.testing.assert_allclose(uvs, pts[:, :2] / 10.0, atol=1e-12)
    np.testing.assert_allclose(uv_per_mm, 0.1)
    assert sample_surface(mesh, 1.0, rng, expected=7.0)[0].shape[0] < 30
    with pytest.raises(InputError, match="tri_density"):
        sample_surface(mesh, np.array([-1.0, 1.0]), rng)


def test_value_noise_is_smooth_and_seeded():
    p = np.stack([np.linspace(0, 50, 2001), np.zeros(2001), np.zeros(2001)], 1)
    a = value_noise(p, np.random.default_rng(3), scale_mm=5.0)
    assert np.array_equal(a, value_noise(p, np.random.default_rng(3), scale_mm=5.0))
    assert np.abs(a).max() <= 1.0 and a.std() > 0.05
    assert np.abs(np.diff(a)).max() < 0.05  # 0.025 mm steps against a 5 mm lattice
    with pytest.raises(InputError, match="scale_mm"):
        value_noise(p, np.random.default_rng(3), scale_mm=0.0)
