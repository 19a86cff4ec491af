"""The picture set-ups: the three-light studio and the shipped HDR environments (faceskin.render.studio)."""

import numpy as np
import pytest

from faceskin.errors import FileFormatError, InputError
from faceskin.io.exr import write_rgb
from faceskin.render.lights import environment_samples
from faceskin.render.studio import ENVIRONMENTS, read_environment, studio_lights


@pytest.mark.parametrize("name", sorted(ENVIRONMENTS))
def test_shipped_environments_read_and_sample_with_their_power(name):
    env = read_environment(name)
    assert env.shape == (512, 1024, 3) and env.min() >= 0.0 and np.isfinite(env).all()
    s = environment_samples(env, 64)
    # median cut keeps the map's integral of L dω (the environment's irradiance budget), to float precision
    from faceskin.render.lights import envmap_directions

    _, d_omega = envmap_directions(*env.shape[:2])
    total = (env * d_omega[..., None]).sum(axis=(0, 1))
    np.testing.assert_allclose(s.irradiance.sum(axis=0), total, rtol=1e-9)


def test_rotation_turns_the_map_about_y_by_whole_columns():
    env = read_environment("studio")
    turned = read_environment("studio", rotate_deg=90.0)
    np.testing.assert_array_equal(turned, np.roll(env, 256, axis=1))
    np.testing.assert_array_equal(read_environment("studio", rotate_deg=360.0), env)


def test_compression_ringing_is_clamped_and_a_broken_map_refused(tmp_path):
    env = np.full((8, 16, 3), 0.5, np.float32)
    env[2, 3, 1] = -1e-4  # a lossy codec's ringing: clamped
    ok = tmp_path / "ok.exr"
    write_rgb(ok, env)
    assert read_environment(ok)[2, 3, 1] == 0.0
    bad = env.copy()
    bad[1, 1, 0] = -0.2  # 40 % of the mean: not ringing
    write_rgb(tmp_path / "neg.exr", bad)
    with pytest.raises(FileFormatError, match="neg.exr.*negative"):
        read_environment(tmp_path / "neg.exr")
    nan = env.copy()
    nan[0, 0, 2] = np.nan
    write_rgb(tmp_path / "nan.exr", nan)
    with pytest.raises(FileFormatError, match="nan.exr.*NaN"):
        read_environment(tmp_path / "nan.exr")
    write_rgb(tmp_path / "square.exr", np.ones((8, 8, 3), np.float32))
    with pytest.raises(FileFormatError, match="square.exr.*twice as wide"):
        read_environment(tmp_path / "square.exr")


def test_studio_set_up_key_fill_rim():
    key, fill, rim = studio_lights(key=1.0, fill=0.25, rim=1.2, distance=900.0)
    for light, e in ((key, 1.0), (fill, 0.25), (rim, 1.2)):
        d = np.linalg.norm(light.position)
        assert d == pytest.approx(900.0)
        np.testing.assert_allclose(light.intensity / d ** 2, e)  # irradiance at the head centre
    # key: in front, above, on the viewer's left (-x); fill: in front, on the other side; rim: behind
    assert key.position[2] > 0 and key.position[1] > 0 and key.position[0] < 0
    assert fill.position[2] > 0 and fill.position[0] > 0
    assert rim.position[2] < 0 and rim.position[0] > 0
    mirrored = studio_lights(camera_side=-1.0)
    assert mirrored[0].position[0] == pytest.approx(-key.position[0])
    with pytest.raises(InputError, match="fill"):
        studio_lights(fill=-1.0)
    with pytest.raises(InputError, match="radius"):
        studio_lights(radius=1000.0)
