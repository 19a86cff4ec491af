"""Welding and mesh normals (faceskin.geometry.topology) against independent numpy computations."""

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from faceskin.geometry.topology import mesh_normals, position_groups, smooth_vertex_normals, weld
from faceskin.io.mesh import read_mesh
from faceskin.model.mesh import TriMesh


@pytest.fixture(scope="module")
def head(head_obj):
    return read_mesh(head_obj)


def test_position_groups_match_numpy_unique(head):
    """Groups are the classes of bit-identical positions, numbered by first occurrence (as np.unique + reorder)."""
    group, first = position_groups(head.vertices)
    _, first_np, inverse = np.unique(head.vertices, axis=0, return_index=True, return_inverse=True)
    assert first.size == first_np.size < head.n_vertices  # the scan has uv seams: some positions repeat
    order = np.argsort(first_np, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    np.testing.assert_array_equal(group, rank[inverse.reshape(-1)])
    np.testing.assert_array_equal(first, np.sort(first_np))
    np.testing.assert_array_equal(group[first], np.arange(first.size))


def test_position_groups_separate_close_points():
    """Positions one ulp apart are different groups; exact copies are one (hash collisions resolved by comparison)."""
    rng = np.random.default_rng(3)
    v = rng.normal(size=(500, 3))
    v = np.concatenate([v, v[::-1], np.nextafter(v, np.inf)])
    group, first = position_groups(v)
    assert first.size == 1000
    np.testing.assert_array_equal(group[:500], group[500:1000][::-1])
    assert not np.intersect1d(group[:500], group[1000:]).size


def test_mesh_normals_match_incidence_sum_on_welded_scan(head):
    """Face normals equal trimesh's; vertex normals are the area-weighted sums over the welded mesh (sparse incidence)."""
    face_n, vertex_n = mesh_normals(head)
    tm = trimesh.Trimesh(head.vertices, head.faces, process=False)
    np.testing.assert_allclose(face_n, tm.face_normals, atol=1e-12)
    welded, index = weld(head)
    tw = trimesh.Trimesh(welded.vertices, welded.faces, process=False)
    f = tw.faces.ravel()
    incidence = sp.csr_matrix((np.ones(f.size), (f, np.repeat(np.arange(len(tw.faces)), 3))),
                              shape=(len(tw.vertices), len(tw.faces)))
    summed = incidence @ (tw.face_normals * tw.area_faces[:, None])
    expected = summed / np.linalg.norm(summed, axis=1, keepdims=True)
    np.testing.assert_allclose(vertex_n, expected[index], atol=1e-9)
    np.testing.assert_array_equal(smooth_vertex_normals(head), vertex_n)
    seam = np.bincount(index) > 1
    assert seam.sum() > 10  # the scan has seams, and their copies share one normal
    for g in np.flatnonzero(seam)[:50]:
        assert np.ptp(vertex_n[index == g], axis=0).max() == 0.0


def test_mesh_normals_degenerate_triangle_is_zero():
    mesh = TriMesh(np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2], [0, 1, 3]]))
    face_n, vertex_n = mesh_normals(mesh)
    np.testing.assert_array_equal(face_n[0], 0.0)
    np.testing.assert_allclose(face_n[1], [0, 0, 1])
    np.testing.assert_allclose(vertex_n[2], [0, 0, 0])  # only the degenerate triangle uses vertex 2
    np.testing.assert_allclose(vertex_n[3], [0, 0, 1])
