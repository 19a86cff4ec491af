"""Light sampling: disk lights and the median-cut environment map."""

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model.calibration import Light
from faceskin.render.lights import disk_samples, environment_samples, envmap_directions


def test_envmap_solid_angles_sum_to_sphere():
    _, d_omega = envmap_directions(64, 128)
    assert d_omega.sum() == pytest.approx(4 * np.pi, rel=1e-12)


def test_median_cut_conserves_power_and_points_at_the_bright_spot():
    h, w = 64, 128
    env = np.full((h, w, 3), 0.1)
    env[10:14, 30:34] = 500.0  # a small sun
    dirs, d_omega = envmap_directions(h, w)
    s = environment_samples(env, n=32)
    total = (env * d_omega[..., None]).sum(axis=(0, 1))
    np.testing.assert_allclose(s.irradiance.sum(axis=0), total, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(s.directions, axis=1), 1.0, atol=1e-12)
    sun = (dirs[10:14, 30:34] * d_omega[10:14, 30:34, None]).sum(axis=(0, 1))
    sun /= np.linalg.norm(sun)
    brightest = s.directions[np.argmax(s.irradiance[:, 0])]
    assert np.degrees(np.arccos(np.clip(brightest @ sun, -1, 1))) < 5.0


def test_uniform_envmap_irradiance_on_a_plane_is_pi_L():
    # E = ∫ L cos dω over the upper hemisphere = pi L for a constant map
    env = np.ones((64, 128, 3))
    s = environment_samples(env, n=256)
    n = np.array([0.0, 1.0, 0.0])
    e = (s.irradiance[:, 0] * np.clip(s.directions @ n, 0, None)).sum()
    assert e == pytest.approx(np.pi, rel=0.02)


def test_disk_samples_conserve_intensity_and_lie_on_the_disk():
    light = Light(position=[0, 0, 1000.0], intensity=[3.0, 2.0, 1.0], radius=15.0)
    s = disk_samples(light, 32)
    np.testing.assert_allclose(s.intensity.sum(axis=0), light.intensity, rtol=1e-12)
    off = s.positions - light.position
    np.testing.assert_allclose(off[:, 2], 0.0, atol=1e-9)  # the disk faces the origin
    assert np.linalg.norm(off, axis=1).max() <= 15.0 + 1e-9


def test_bad_envmap_is_refused():
    with pytest.raises(InputError):
        environment_samples(np.ones((8, 8)), n=4)
    with pytest.raises(InputError):
        environment_samples(np.full((8, 16, 3), np.nan), n=4)
