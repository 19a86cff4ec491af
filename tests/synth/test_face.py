"""The procedural face: a disk of human size whose nose occludes; landmarks on it and on the head scan."""

import igl
import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.parameterize import check_disk, distortion
from faceskin.geometry.raycast import RayCaster
from faceskin.io.mesh import read_mesh
from faceskin.model.mesh import TriMesh
from faceskin.synth.face import LANDMARK_NAMES, FaceLandmarks, find_landmarks, procedural_face

RES = 3.0  # mm voxels: ~18k triangles, a few seconds


@pytest.fixture(scope="module")
def face():
    mesh, lm, stats = procedural_face(resolution_mm=RES, seed=0, return_distortion=True)
    return mesh, lm, stats


@pytest.fixture(scope="module")
def caster(face):
    return RayCaster(face[0])


def _profile(caster, x, ys, z0=400.0):
    """Depth z of the surface hit along -z at (x, y) for each y (nan on a miss)."""
    o = np.stack([np.full_like(ys, x), ys, np.full_like(ys, z0)], axis=1)
    t, _, _ = caster.intersect(o, np.array([0.0, 0.0, -1.0]))
    return np.where(np.isfinite(t), z0 - t, np.nan)


def test_is_a_topological_disk(face):
    mesh = face[0]
    check_disk(mesh)  # geometry's own test; and independently:
    f = mesh.faces
    e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    edges, count = np.unique(e, axis=0, return_counts=True)
    assert count.max() == 2  # edge-manifold
    assert mesh.n_vertices - len(edges) + mesh.n_faces == 1  # Euler characteristic of a disk
    boundary = edges[count == 1]
    g = sp.coo_matrix((np.ones(len(boundary)), (boundary[:, 0], boundary[:, 1])), shape=(mesh.n_vertices,) * 2)
    n_loops = sp.csgraph.connected_components(g, directed=False)[0] - (mesh.n_vertices - np.unique(boundary).size)
    assert n_loops == 1
    assert np.all(np.bincount(boundary.ravel()) [np.unique(boundary)] == 2)  # no pinched boundary vertex
    assert igl.is_vertex_manifold(f).all()
    # triangles face outwards: the nose tip's normals point forwards
    near = np.linalg.norm(mesh.vertices - face[1].nose_tip, axis=1) < 3 * RES
    assert (mesh.vertex_normals()[near, 2] > 0.5).all()


def test_human_scale_dimensions(face, caster):
    mesh, lm, _ = face
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    # the crop: in front of the ears, hairline to neck; head width at the temples ~150 mm
    assert 140.0 < hi[0] - lo[0] < 165.0
    assert 200.0 < hi[1] - lo[1] < 250.0
    eye_y = 0.5 * (lm.eye_left[1] + lm.eye_right[1])
    ys = np.arange(lo[1], hi[1], 0.5)
    prof = _profile(caster, lm.nose_tip[0], ys)
    # brow: the frontmost midline point 0-30 mm above the eyes; menton: the lowest point of the
    # front of the face (less than 45 mm behind the nose tip) below the chin
    brow = ys[(ys > eye_y) & (ys < eye_y + 30)][np.nanargmax(prof[(ys > eye_y) & (ys < eye_y + 30)])]
    front = (prof > lm.nose_tip[2] - 45.0) & (ys < lm.chin[1])
    menton = ys[front].min()
    assert 115.0 < brow - menton < 135.0  # chin to brow: 125 mm designed
    # nose protrusion: tip vs the subnasale (the deepest midline point 10-20 mm below the tip)
    below = (ys < lm.nose_tip[1] - 10) & (ys > lm.nose_tip[1] - 20)
    protrusion = lm.nose_tip[2] - np.nanmin(prof[below])
    assert 15.0 < protrusion < 28.0
    # the eyes 55-75 mm apart, the mouth 40-60 mm wide
    assert 55.0 < lm.eye_left[0] - lm.eye_right[0] < 75.0
    assert 40.0 < lm.mouth_left[0] - lm.mouth_right[0] < 60.0


def test_nose_tip_is_the_frontmost_point(face):
    mesh, lm, _ = face
    assert lm.nose_tip[2] == mesh.vertices[:, 2].max()
    assert abs(lm.nose_tip[0]) < 3.0
    np.testing.assert_allclose(np.linalg.norm(lm.normals["nose_tip"]), 1.0, atol=1e-12)


def test_nose_occludes_a_light_beside_the_face(face, caster):
    mesh, lm, _ = face
    # a point on the left cheek, 30 mm beside the nose, at the height of the nose tip
    hit = caster.trace(np.array([[30.0, lm.nose_tip[1] + 3.0, 400.0]]), np.array([[0.0, 0.0, -1.0]]))
    p, n = hit.position[0], hit.normal[0]
    for side, blocked in ((-1.0, True), (+1.0, False)):  # light far to the subject's right, then left
        d = np.array([side * 0.9, 0.0, 0.44])
        d /= np.linalg.norm(d)
        light = p + 2000.0 * d
        assert n @ d > 0.2  # the cheek faces the light: a shadow can only come from elsewhere
        visible = caster.visible(p[None], n[None], light)[0]
        assert visible == (not blocked)
    # the occluder is the nose (an independent ray caster: trimesh)
    tm = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False)
    d = np.array([-0.9, 0.0, 0.44]) / np.linalg.norm([-0.9, 0.0, 0.44])
    locs, _, _ = tm.ray.intersects_location([p + 0.05 * n], [d])
    locs = locs[np.linalg.norm(locs - p, axis=1) > 0.1]
    assert len(locs) >= 1
    assert np.linalg.norm(locs - lm.nose_tip, axis=1).min() < 30.0


def test_uv_parameterisation(face):
    mesh, _, stats = face
    assert mesh.uvs.min() >= 0.0 and mesh.uvs.max() <= 1.0
    d = distortion(mesh)
    assert d["n_flipped"] == 0
    assert d["area_log_rms"] < 0.25  # area preserving (measured 0.16 at 3 mm, 0.17 at 1 mm)
    assert stats["area_log_rms"] == pytest.approx(d["area_log_rms"])
    # upright like a photograph: u follows +x, v follows -y
    assert np.corrcoef(mesh.uvs[:, 0], mesh.vertices[:, 0])[0, 1] > 0.9
    assert np.corrcoef(mesh.uvs[:, 1], -mesh.vertices[:, 1])[0, 1] > 0.9


def test_same_seed_same_bytes_other_seed_other_face():
    a = procedural_face(resolution_mm=4.0, seed=5)[0]
    b = procedural_face(resolution_mm=4.0, seed=5)[0]
    c = procedural_face(resolution_mm=4.0, seed=6)[0]
    assert a.vertices.tobytes() == b.vertices.tobytes()
    assert a.faces.tobytes() == b.faces.tobytes()
    assert a.uvs.tobytes() == b.uvs.tobytes()
    assert a.vertices.shape != c.vertices.shape or not np.array_equal(a.vertices, c.vertices)


def test_shape_parameters_change_the_nose():
    _, short = procedural_face(resolution_mm=4.0, seed=1, shape_params={"nose_length": 0.8})
    _, long_ = procedural_face(resolution_mm=4.0, seed=1, shape_params={"nose_length": 1.3})
    assert long_.nose_tip[2] - short.nose_tip[2] > 6.0  # 20 mm x 0.5 designed


def test_found_landmarks_agree_with_the_construction(face):
    mesh, lm, _ = face
    found = find_landmarks(mesh)
    tol = {"mouth_left": 12.0, "mouth_right": 12.0, "forehead": 10.0}  # anthropometric placements
    for name in LANDMARK_NAMES:
        err = np.linalg.norm(getattr(found, name) - getattr(lm, name))
        assert err < tol.get(name, 5.0), (name, err)


def test_landmarks_on_the_head_scan(head_obj):
    head = read_mesh(head_obj, scale=53.0)
    lm = find_landmarks(head)
    # positions read off a frontal rendering of the scan (mm): nose tip (-2, 57), eyelid centres
    # (+27, 88) and (-37, 88), stomion y = 22, pogonion y = -12
    assert abs(lm.nose_tip[0] + 2.0) < 6.0 and abs(lm.nose_tip[1] - 57.0) < 6.0
    assert lm.nose_tip[2] == pytest.approx(head.vertices[:, 2].max(), abs=1.0)
    assert abs(lm.eye_left[0] - 27.0) < 8.0 and abs(lm.eye_left[1] - 88.0) < 6.0
    assert abs(lm.eye_right[0] + 37.0) < 8.0 and abs(lm.eye_right[1] - 88.0) < 6.0
    assert abs(lm.mouth_left[1] - 22.0) < 6.0
    assert abs(lm.chin[1] + 12.0) < 8.0
    assert lm.forehead[1] > lm.eye_left[1] + 20.0
    assert lm.normals["below_chin"][1] < -0.5  # under the jaw: the skin faces down
    assert lm.below_chin[1] < lm.chin[1] - 15.0


def test_landmark_record_round_trip(face):
    lm = face[1]
    back = FaceLandmarks.from_json(lm.to_json())
    for name in LANDMARK_NAMES:
        np.testing.assert_array_equal(getattr(back, name), getattr(lm, name))
        np.testing.assert_allclose(back.normals[name], lm.normals[name], atol=1e-15)


def test_bad_input_raises_typed_errors():
    with pytest.raises(InputError, match="resolution_mm"):
        procedural_face(resolution_mm=0.1)
    with pytest.raises(InputError, match="unknown shape parameter"):
        procedural_face(resolution_mm=4.0, shape_params={"ears": 2.0})
    with pytest.raises(InputError, match="nose_length"):
        procedural_face(resolution_mm=4.0, shape_params={"nose_length": 3.0})
    with pytest.raises(InputError, match="max_faces"):
        procedural_face(resolution_mm=4.0, max_faces=10)
    plane = trimesh.creation.box(extents=(200.0, 200.0, 5.0))
    with pytest.raises(GeometryError, match="no chin"):
        find_landmarks(TriMesh(plane.vertices, plane.faces))
    with pytest.raises(InputError, match="nose_tip"):
        FaceLandmarks(**{n: [0.0, 0.0, np.nan] if n == "nose_tip" else [0.0, 0.0, 0.0] for n in LANDMARK_NAMES})
