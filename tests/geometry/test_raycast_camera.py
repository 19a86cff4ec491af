"""RayCaster.camera_faces (z-buffer rasterisation) against per-ray Embree casting; fixed-origin hit constants."""

import numpy as np
import pytest
import trimesh

from faceskin.errors import InputError
from faceskin.geometry.camera_rays import fixed_origin_constants, sample_positions, sample_ray_matrix
from faceskin.geometry.raycast import RayCaster
from faceskin.model.calibration import Camera
from faceskin.model.mesh import TriMesh
from faceskin.rig.dome import look_at


@pytest.fixture(scope="module")
def face():
    from faceskin.synth.face import procedural_face

    mesh, landmarks = procedural_face(resolution_mm=2.0, seed=0, max_faces=20000)
    return mesh, landmarks


def _camera(eye, target, size, fov_deg, up=(0.0, 1.0, 0.0)):
    r, t = look_at(np.asarray(eye, float), np.asarray(target, float), up=up)
    f = size / 2 / np.tan(np.radians(fov_deg / 2))
    return Camera(K=[[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], R=r, t=t, width=size, height=size)


def _sample_rays(cam, m):
    """Every sample's ray in camera_faces' order (pixel-major, then ky, kx), built with numpy."""
    xs, ys = sample_positions(cam.width, m), sample_positions(cam.height, m)
    px = xs.reshape(cam.width, m)[None, :, None, :]
    py = ys.reshape(cam.height, m)[:, None, :, None]
    px, py = np.broadcast_arrays(px, py)
    return cam.pixel_rays(np.stack([px.ravel(), py.ravel()], axis=1))


@pytest.mark.parametrize("m", [1, 2])
def test_rasterised_faces_equal_ray_casting(face, m):
    mesh, lm = face
    target = lm.nose_tip - np.array([0.0, 0.0, 40.0])
    cam = _camera(target + np.array([120.0, 60.0, 450.0]), target, 160, 30)
    rc = RayCaster(mesh)
    got = rc.camera_faces(cam, samples_per_side=m)
    o, d = _sample_rays(cam, m)
    t, ref, bary = rc.intersect(o, d)
    assert got.shape == ref.shape and got.dtype == np.int32
    assert 0.2 < (ref >= 0).mean() < 0.9  # silhouettes in view
    same = got == ref
    assert same.mean() > 0.999, same.mean()
    # differences are ties: the rasterised triangle is met by the same ray at Embree's hit point (an edge)
    diff = np.flatnonzero(~same)
    assert (got[diff] >= 0).all() and (ref[diff] >= 0).all()
    consts = fixed_origin_constants(rc.triangles, cam.center)
    for i, f in zip(diff, got[diff]):
        det = d[i] @ consts[f, :3]
        u, v = (d[i] @ consts[f, 3:6]) / det, (d[i] @ consts[f, 6:9]) / det
        assert -1e-9 <= u <= 1 + 1e-9 and -1e-9 <= v <= 1 + 1e-9 and u + v <= 1 + 1e-9
        assert abs(consts[f, 9] / det - t[i]) < 1e-6


def test_raster_is_watertight_on_shared_edges():
    """A flat grid seen head-on with samples exactly on its edges: every sample sees exactly one triangle."""
    n = 8
    x = np.arange(n + 1, dtype=float) * 4.0 - 16.0
    xx, yy = np.meshgrid(x, x)
    v = np.column_stack([xx.ravel(), yy.ravel(), np.zeros(xx.size)])
    idx = np.arange(v.shape[0]).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    mesh = TriMesh(v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)]))
    # a camera looking down -z, 1 pixel = 1 mm on the plane: pixel centre (col, row) sees (col - 24, 24 - row),
    # exactly (no rounding), so every 4th row and column of samples lies on grid lines and diagonals hit too
    dist, size = 4000.0, 48
    cam = Camera(K=[[dist, 0, size / 2 + 0.5], [0, dist, size / 2 + 0.5], [0, 0, 1]], R=np.diag([1.0, -1.0, -1.0]),
                 t=[0.0, 0.0, dist], width=size, height=size)
    faces = RayCaster(mesh).camera_faces(cam).reshape(size, size)
    xs = np.arange(size) - size / 2  # world x of each pixel centre (mm); y = -xs
    inside = (np.abs(xs) < 16.0)
    cover = faces[np.ix_(inside, inside)]
    assert (cover >= 0).all()  # no cracks along edges or diagonals (many samples lie exactly on them)
    on_edge = (np.abs(np.remainder(xs[inside], 4.0)) < 1e-12).sum()
    assert on_edge >= 7


def test_camera_plane_crossing_falls_back_to_ray_casting():
    s = trimesh.creation.icosphere(subdivisions=3, radius=50.0)
    mesh = TriMesh(s.vertices, s.faces)
    cam = _camera([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 32, 90)  # inside the sphere: triangles around the camera
    rc = RayCaster(mesh)
    got = rc.camera_faces(cam)
    o, d = _sample_rays(cam, 1)
    _, ref, _ = rc.intersect(o, d)
    np.testing.assert_array_equal(got, ref)
    assert (got >= 0).all()


def test_fixed_origin_constants_give_moller_trumbore_hits(face):
    mesh, lm = face
    rc = RayCaster(mesh)
    cam = _camera(lm.nose_tip + np.array([0.0, 0.0, 400.0]), lm.nose_tip, 64, 30)
    o, d = _sample_rays(cam, 1)
    t, f, bary = rc.intersect(o, d)
    hit = f >= 0
    consts = fixed_origin_constants(rc.triangles, cam.center)[f[hit]]
    det = np.einsum("ij,ij->i", d[hit], consts[:, :3])
    np.testing.assert_allclose(consts[:, 9] / det, t[hit], rtol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", d[hit], consts[:, 3:6]) / det, bary[hit, 0], atol=1e-9)
    np.testing.assert_allclose(np.einsum("ij,ij->i", d[hit], consts[:, 6:9]) / det, bary[hit, 1], atol=1e-9)


def test_sample_positions_and_matrix():
    np.testing.assert_allclose(sample_positions(3, 2), [0.25, 0.75, 1.25, 1.75, 2.25, 2.75])
    cam = _camera([10.0, 20.0, 300.0], [0.0, 0.0, 0.0], 40, 30)
    xy = np.array([[3.5, 7.25], [20.0, 20.0]])
    d = np.einsum("ij,nj->ni", sample_ray_matrix(cam), np.column_stack([xy, np.ones(2)]))
    _, ref = cam.pixel_rays(xy)
    np.testing.assert_allclose(d / np.linalg.norm(d, axis=1, keepdims=True), ref, atol=1e-14)
    with pytest.raises(InputError, match="samples_per_side"):
        RayCaster(TriMesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]])).camera_faces(cam, samples_per_side=0)
