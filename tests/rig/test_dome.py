"""The virtual dome: counts, geometry of lights and cameras, framing, determinism."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from faceskin.errors import InputError
from faceskin.model.mesh import TriMesh
from faceskin.rig.dome import dome_cameras, geodesic_lights, geodesic_sphere, look_at, make_dome
from faceskin.rig.validate import check_rig

MM_PER_UNIT = 53.0  # refdata/README.md
HEAD_CENTRE_Y_MM = 80.0  # the scan's head sits above its neck and shoulders: centre it at the origin


def load_head(path) -> TriMesh:
    m = trimesh.load(path, process=False, maintain_order=False)
    v = np.asarray(m.vertices) * MM_PER_UNIT - [0.0, HEAD_CENTRE_Y_MM, 0.0]
    return TriMesh(v, np.asarray(m.faces), name="leeperrysmith")


@pytest.fixture(scope="module")
def dome():
    return make_dome()


@pytest.mark.parametrize("nu", [1, 2, 5, 8])
def test_geodesic_sphere_vertex_count_and_spacing(nu):
    d = geodesic_sphere(nu)
    assert d.shape == (10 * nu * nu + 2, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    # nearly uniform: nearest-neighbour distances vary by less than a factor 1.4
    # (class I; measured 1.0 for nu <= 2, 1.24 at nu = 5, 1.34 at nu = 8)
    dist, _ = cKDTree(d).query(d, k=2)
    nn = dist[:, 1]
    assert nn.max() / nn.min() < 1.4


def test_150_lights_on_the_dome(dome):
    lights = dome.lights
    assert len(lights) == 150
    p = np.array([light.position for light in lights])
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), 1000.0, rtol=1e-12)
    assert np.unique(np.round(p, 6), axis=0).shape[0] == 150
    assert len({light.name for light in lights}) == 150
    # irradiance at the head centre, normal incidence: I / r^2 = 1, white
    for light in lights:
        np.testing.assert_allclose(light.intensity / 1000.0**2, [1.0, 1.0, 1.0], rtol=1e-12)
        assert light.radius == 15.0
    # the front hemisphere plus a band below the chin: nothing behind and above the head, and
    # the lights farthest behind the face plane are all below the chin
    d = p / 1000.0
    assert (d[:, 2] > -0.5).all()
    assert (d[d[:, 2] < 0, 1] < 0.25).all()
    far_behind = d[:, 2] < -0.3
    assert far_behind.sum() >= 3 and (d[far_behind, 1] < -0.5).all()
    # spacing of a frequency-5 geodesic sphere: neighbours 11-15 degrees apart
    dist, _ = cKDTree(d).query(d, k=2)
    nn_deg = np.degrees(2 * np.arcsin(dist[:, 1] / 2))
    assert 10.0 < nn_deg.min() and nn_deg.max() < 16.0
    # and the front is covered: every direction of the front hemisphere within 15 deg of a light
    probe = geodesic_sphere(12)
    probe = probe[probe[:, 2] > 0.1]
    cos_nearest = (probe @ d.T).max(axis=1)
    assert np.degrees(np.arccos(cos_nearest.min())) < 15.0


def test_lights_are_deterministic_and_scaled():
    a = geodesic_lights(150)
    b = geodesic_lights(150)
    np.testing.assert_array_equal([x.position for x in a], [x.position for x in b])
    c = geodesic_lights(40, 500.0, irradiance=2.0, color=(1.0, 0.5, 0.25), led_radius_mm=5.0)
    assert len(c) == 40
    np.testing.assert_allclose(c[0].intensity, 2.0 * 500.0**2 * np.array([1.0, 0.5, 0.25]))
    np.testing.assert_allclose(np.linalg.norm([x.position for x in c], axis=1), 500.0)
    assert c[0].radius == 5.0


def test_16_cameras_look_at_the_head_centre(dome):
    cams = dome.cameras
    assert len(cams) == 16
    for cam in cams:
        np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
        assert abs(np.linalg.det(cam.R) - 1.0) < 1e-12
        np.testing.assert_allclose(np.linalg.norm(cam.center), 900.0, rtol=1e-12)
        xy, z = cam.project(np.zeros((1, 3)))
        np.testing.assert_allclose(xy[0], [cam.width / 2, cam.height / 2], atol=1e-9)  # image centre
        assert z[0] == pytest.approx(900.0)
        # +y up in the image: a point above the head centre has a smaller row (OpenCV y down)
        xy_up, _ = cam.project(np.array([[0.0, 10.0, 0.0]]))
        assert xy_up[0, 1] < cam.height / 2 - 1
    c = np.array([cam.center for cam in cams])
    assert (c[:, 2] > 0).all()  # all in front of the face
    assert (c[:, 1] < -100).sum() >= 4  # a ring from below
    az = np.degrees(np.arctan2(c[:, 0], c[:, 2]))
    assert np.abs(az).max() <= 70.0 + 1e-9


def test_face_fills_the_frame(dome):
    """A 200 mm tall face at the head centre covers ~80 % of the image height in the front cameras."""
    cam = min(dome.cameras, key=lambda c: np.linalg.norm(c.center[:2]))
    xy, _ = cam.project(np.array([[0.0, -100.0, 0.0], [0.0, 100.0, 0.0]]))
    span = abs(xy[1, 1] - xy[0, 1]) / cam.height
    assert 0.75 < span < 0.85  # perspective: 0.8 at the centre plane


def test_fov_option_sets_focal_length():
    cams = dome_cameras(3, 900.0, width=640, height=480, fov_deg=40.0)
    assert len(cams) == 3
    np.testing.assert_allclose(cams[0].K[1, 1], 240.0 / np.tan(np.radians(20.0)))
    np.testing.assert_allclose(cams[0].K[:2, 2], [320.0, 240.0])


def test_no_light_behind_the_real_head(dome, head_obj):
    head = load_head(head_obj)
    check_rig(dome, head)  # raises if a camera sees no face or a light lights no front-facing point
    check_rig(dome)  # the same on the head sphere


def test_look_at_axes():
    rot, t = look_at([0.0, 0.0, 900.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(rot, np.diag([1.0, -1.0, -1.0]), atol=1e-15)  # x right, y down, z forward
    np.testing.assert_allclose(t, [0.0, 0.0, 900.0])
    with pytest.raises(InputError, match="parallel"):
        look_at([0.0, 900.0, 0.0], [0.0, 0.0, 0.0])


def test_bad_options():
    with pytest.raises(InputError, match="n must be"):
        geodesic_lights(0)
    with pytest.raises(InputError, match="head_radius_mm"):
        make_dome(head_radius_mm=2000.0)
    with pytest.raises(InputError, match="exposures"):
        make_dome(exposures=(1.0, 0.0))
