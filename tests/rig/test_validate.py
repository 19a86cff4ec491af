"""check_rig: typed errors for bad calibrations and unusable scenes."""

import numpy as np
import pytest
import trimesh

from faceskin.errors import CalibrationError, FaceskinError, GeometryError
from faceskin.model.calibration import Camera, Light, Rig
from faceskin.model.mesh import TriMesh
from faceskin.rig.dome import make_dome
from faceskin.rig.validate import check_rig

MM_PER_UNIT = 53.0
HEAD_CENTRE_Y_MM = 80.0


def load_head(path) -> TriMesh:
    m = trimesh.load(path, process=False, maintain_order=False)
    v = np.asarray(m.vertices) * MM_PER_UNIT - [0.0, HEAD_CENTRE_Y_MM, 0.0]
    return TriMesh(v, np.asarray(m.faces), name="leeperrysmith")


@pytest.fixture(scope="module")
def head(head_obj):
    return load_head(head_obj)


def _small_rig():
    rig = make_dome(n_lights=10, n_cameras=3, image_size=64)
    return rig


def test_valid_rig_passes(head):
    check_rig(_small_rig())
    check_rig(_small_rig(), head)


def test_non_orthonormal_rotation(head):
    rig = _small_rig()
    rig.cameras[1].R = rig.cameras[1].R * 1.01
    with pytest.raises(CalibrationError, match=r"cam01: R is not a rotation") as info:
        check_rig(rig, path="capture/rig.json")
    assert info.value.path == "capture/rig.json"
    assert str(info.value).startswith("capture/rig.json: ")
    rig = _small_rig()
    rig.cameras[0].R = rig.cameras[0].R * [[1.0], [1.0], [-1.0]]  # a reflection: orthogonal, det -1
    with pytest.raises(CalibrationError, match="det R = -1"):
        check_rig(rig)


def test_camera_that_sees_no_face(head):
    rig = _small_rig()
    cam = rig.cameras[2]
    # turn the camera around (rotate 180 degrees about its y axis): it now looks away from the head
    flip = np.diag([-1.0, 1.0, -1.0])
    rig.cameras[2] = Camera(K=cam.K, R=flip @ cam.R, t=flip @ cam.t, width=cam.width, height=cam.height, name=cam.name)
    np.testing.assert_allclose(rig.cameras[2].center, cam.center)  # same place, other way
    with pytest.raises(GeometryError, match="cam02 sees no face"):
        check_rig(rig, head)
    with pytest.raises(GeometryError, match="cam02 sees no face: the head centre"):
        check_rig(rig)
    # a camera aimed 45 degrees off with a narrow field: the centre leaves the image, vertices too
    rig = _small_rig()
    cam = rig.cameras[0]
    ang = np.radians(45.0)
    turn = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    c = cam.center
    rot = turn @ cam.R
    rig.cameras[0] = Camera(K=cam.K, R=rot, t=-rot @ c, width=cam.width, height=cam.height, name=cam.name)
    with pytest.raises(GeometryError, match="cam00 sees no face"):
        check_rig(rig, head)


def test_light_behind_the_head(head):
    rig = _small_rig()
    rig.lights.append(Light(position=[0.0, 0.0, -1000.0], intensity=[1e6] * 3, radius=15.0, name="light_back"))
    with pytest.raises(GeometryError, match="light_back .* is behind the head"):
        check_rig(rig, head)
    with pytest.raises(GeometryError, match="light_back .* is behind the head"):
        check_rig(rig)
    # beside the head at ear level, slightly behind the face plane: it grazes the cheek, so it counts
    rig = _small_rig()
    rig.lights.append(Light(position=[1000.0, 0.0, -50.0], intensity=[1e6] * 3, name="light_side"))
    check_rig(rig, head)


def test_light_inside_the_head_and_bad_numbers():
    rig = _small_rig()
    rig.lights[3].position = np.array([0.0, 0.0, 100.0])  # head_radius is 150 mm
    with pytest.raises(CalibrationError, match="light003 .* inside the head sphere"):
        check_rig(rig)
    rig = _small_rig()
    rig.lights[0].intensity = np.array([1.0, -1.0, 1.0])
    with pytest.raises(CalibrationError, match="negative intensity"):
        check_rig(rig)
    rig = _small_rig()
    rig.cameras[0].K = rig.cameras[0].K * [[-1.0], [1.0], [1.0]]
    with pytest.raises(CalibrationError, match="fx, fy > 0"):
        check_rig(rig)
    rig = _small_rig()
    rig.cameras[0].t = np.array([np.nan, 0.0, 0.0])
    with pytest.raises(CalibrationError, match="non-finite"):
        check_rig(rig)
    rig = _small_rig()
    rig.exposures = [1.0, -0.5]
    with pytest.raises(CalibrationError, match="exposures"):
        check_rig(rig)
    with pytest.raises(CalibrationError, match="no cameras"):
        check_rig(Rig(cameras=[], lights=rig.lights))
    # every error is a FaceskinError the CLI can report
    assert issubclass(CalibrationError, FaceskinError) and issubclass(GeometryError, FaceskinError)


def test_sphere_model_of_light_behind_matches_brute_force():
    """Without a mesh, 'behind' is decided on the sphere's front cap; compare with dense cap samples."""
    from faceskin.rig.dome import geodesic_sphere
    from faceskin.rig.validate import FRONT_COS

    radius = 150.0
    n = geodesic_sphere(40)
    n = n[n[:, 2] >= FRONT_COS]  # the cap's normals; points are radius * n
    rng = np.random.default_rng(0)
    agree = 0
    for k in range(200):
        d = rng.normal(size=3)
        pos = d / np.linalg.norm(d) * rng.uniform(160.0, 1200.0)
        brute = bool((n @ pos - radius > 1.0).any())  # n . (l - p) > 0 with p = radius n (1 mm margin)
        brute_strict = bool((n @ pos - radius > -1.0).any())
        rig = _small_rig()
        rig.lights = [Light(position=pos, intensity=[1.0] * 3, name=f"l{k}")]
        try:
            check_rig(rig)
            ours = True
        except GeometryError:
            ours = False
        assert ours in (brute, brute_strict)  # only lights within 1 mm of the cap's horizon may differ
        agree += ours == brute
    assert agree >= 195
