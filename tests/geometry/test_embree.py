"""Embree 4 through ctypes and numba (faceskin.geometry.embree) against embreex's own queries of the same scene."""

import numba
import numpy as np
import pytest
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh as EmbreexTriangleMesh

from faceskin.errors import GeometryError
from faceskin.geometry import embree
from faceskin.geometry.raycast import RayCaster
from faceskin.model.mesh import TriMesh

MM_PER_UNIT = 53.0  # refdata/README.md


@pytest.fixture(scope="module")
def head(head_obj):
    m = trimesh.load(head_obj, process=False, maintain_order=False)
    return TriMesh(np.asarray(m.vertices) * MM_PER_UNIT, np.asarray(m.faces), name="leeperrysmith")


def _rays(mesh, n, seed):
    """Rays from a sphere around the mesh towards points scattered over its bounding box, centred coordinates."""
    rng = np.random.default_rng(seed)
    lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
    c, r = 0.5 * (lo + hi), np.linalg.norm(hi - lo)
    o = rng.normal(size=(n, 3))
    o *= r / np.linalg.norm(o, axis=1, keepdims=True)
    d = rng.uniform(lo, hi, size=(n, 3)) - c - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return (mesh.vertices - c).astype(np.float32), o.astype(np.float32), d.astype(np.float32)


def _embreex(vertices, faces):
    scene = rtcore_scene.EmbreeScene(robust=True)
    EmbreexTriangleMesh(scene=scene, vertices=vertices, indices=np.ascontiguousarray(faces, dtype=np.int32))
    return scene


def test_hits_equal_embreex_on_the_head_scan(head):
    v, o, d = _rays(head, 20000, seed=0)
    ref = _embreex(v, head.faces).run(o, d, output=True)
    scene = embree.EmbreeScene(v, head.faces)
    prim, t, bary = np.empty(len(o), np.int64), np.empty(len(o)), np.empty((len(o), 2))
    _hits(scene.functions, scene.handle, o, d, prim, t, bary)
    hit = ref["primID"] >= 0
    assert 0.3 < hit.mean() < 0.95  # both hits and misses exercised
    # the same library, scene flags and float32 rays: the same answers
    np.testing.assert_array_equal(prim, np.where(hit, ref["primID"], -1))
    np.testing.assert_allclose(t[hit], ref["tfar"][hit], rtol=1e-6)
    np.testing.assert_allclose(bary[hit, 0], ref["u"][hit], atol=1e-6)
    np.testing.assert_allclose(bary[hit, 1], ref["v"][hit], atol=1e-6)
    assert np.isinf(t[~hit]).all()


def test_occlusion_equals_embreex(head):
    v, o, d = _rays(head, 20000, seed=1)
    far = np.random.default_rng(2).uniform(300.0, 900.0, len(o)).astype(np.float32)  # hits at t = 450-740
    ref = _embreex(v, head.faces).run(o, d, dists=far.copy(), query="OCCLUDED") != -1
    scene = embree.EmbreeScene(v, head.faces)
    got = np.empty(len(o), bool)
    _occluded(scene.functions, scene.handle, o, d, far, got)
    assert 0.2 < ref.mean() < 0.9
    np.testing.assert_array_equal(got, ref)
    # the 16-wide packets answer like single rays
    got16 = np.empty(len(o), bool)
    embree.occluded_packets(scene.functions, scene.handle, o, d, far, got16)
    np.testing.assert_array_equal(got16, ref)


def test_raycaster_matches_its_embreex_predecessor(head):
    """RayCaster.intersect (now Embree from numba) equals embreex's hits, refined the same way."""
    rng = np.random.default_rng(3)
    lo, hi = head.vertices.min(axis=0), head.vertices.max(axis=0)
    o = np.tile(0.5 * (lo + hi) + np.array([0.0, 0.0, 900.0]), (5000, 1))
    d = rng.uniform(lo, hi, size=(5000, 3)) - o
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rc = RayCaster(head)
    t, face, _ = rc.intersect(o, d)
    ref = _embreex((head.vertices - rc.shift).astype(np.float32), head.faces).run(
        (o - rc.shift).astype(np.float32), d.astype(np.float32), output=True)
    np.testing.assert_array_equal(face, np.where(ref["primID"] >= 0, ref["primID"], -1))
    hit = face >= 0
    np.testing.assert_allclose(t[hit], ref["tfar"][hit], rtol=1e-5)  # float64 refinement of the float32 hit


def test_library_and_lifetime():
    path = embree.library_path()
    assert "embree4" in path
    s = trimesh.creation.icosphere(subdivisions=1)
    scene = embree.EmbreeScene(s.vertices, s.faces)
    assert scene.handle != 0 and scene.n_faces == len(s.faces)
    assert scene.functions.shape == (4,) and (scene.functions != 0).all()
    scene.close()
    scene.close()  # idempotent
    assert scene.handle == 0
    with pytest.raises(GeometryError, match="face indices"):
        embree.EmbreeScene(s.vertices, s.faces + len(s.vertices))
    with pytest.raises(GeometryError, match=r"\(V, 3\)"):
        embree.EmbreeScene(s.vertices[:, :2], s.faces)


def test_missing_library_is_a_clear_error(monkeypatch):
    monkeypatch.setattr(embree.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(embree.EmbreeUnavailable, match="embreex"):
        embree.library_path()


# ---------------------------------------------------------------- kernels ---

@numba.njit
def _hits(fns, scene, o, d, prim, t, bary):
    f, u, addr, _, _ = embree.workspace()
    for i in range(o.shape[0]):
        p, tt, uu, vv = embree.intersect1(fns, scene, f, u, addr, o[i, 0], o[i, 1], o[i, 2],
                                          d[i, 0], d[i, 1], d[i, 2], np.float32(1e37))
        prim[i], t[i], bary[i, 0], bary[i, 1] = p, tt, uu, vv


@numba.njit
def _occluded(fns, scene, o, d, far, out):
    f, u, addr, _, _ = embree.workspace()
    for i in range(o.shape[0]):
        out[i] = embree.occluded1(fns, scene, f, u, addr, o[i, 0], o[i, 1], o[i, 2], d[i, 0],
                                  d[i, 1], d[i, 2], far[i])


