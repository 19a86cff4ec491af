"""Loop subdivision: counts, agreement with libigl, affine invariance, sphere shrinkage, uv seams."""

import igl
import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from faceskin.errors import InputError
from faceskin.geometry.subdivision import loop_subdivide, subdivide_to
from faceskin.geometry.topology import submesh, unique_edges, weld
from faceskin.model.mesh import TriMesh

MM_PER_UNIT = 53.0  # refdata/README.md: the head's units are about 53 mm


def load_head(path) -> TriMesh:
    m = trimesh.load(path, process=False, maintain_order=False)  # split at uv seams
    uv = np.asarray(m.visual.uv, dtype=np.float64).copy()
    uv[:, 1] = 1.0 - uv[:, 1]  # OBJ (v up) -> glTF (v down)
    return TriMesh(np.asarray(m.vertices) * MM_PER_UNIT, np.asarray(m.faces), uv, name="leeperrysmith")


def _ico(sub=2, radius=1.0):
    s = trimesh.creation.icosphere(subdivisions=sub, radius=radius)
    return TriMesh(s.vertices, s.faces, name="ico")


def _cap(mesh, z0):
    return submesh(mesh, (mesh.vertices[mesh.faces][:, :, 2] > z0).all(axis=1))


def _euler(m):
    return m.n_vertices - unique_edges(m.faces)[0].shape[0] + m.n_faces


@pytest.mark.parametrize("closed", [True, False])
def test_counts_follow_v_plus_e_and_4f(closed):
    m = _ico(2) if closed else _cap(_ico(2), 0.2)
    n_e = unique_edges(m.faces)[0].shape[0]
    s = loop_subdivide(m)
    assert s.n_vertices == m.n_vertices + n_e
    assert s.n_faces == 4 * m.n_faces
    assert _euler(s) == _euler(m)  # topology unchanged (2 closed, 1 disk)
    s3 = loop_subdivide(m, iterations=3)
    assert s3.n_faces == 64 * m.n_faces


@pytest.mark.parametrize("closed", [True, False])
def test_warren_weights_match_libigl_loop(closed):
    """igl.loop (independent C++ code) uses Warren's beta; with it we agree to rounding."""
    m = _ico(2) if closed else _cap(_ico(2), 0.2)
    ours = loop_subdivide(m, vertex_weights="warren")
    nv, _ = igl.loop(m.vertices, m.faces, 1)
    assert nv.shape == ours.vertices.shape
    np.testing.assert_allclose(ours.vertices[: m.n_vertices], nv[: m.n_vertices], atol=1e-14)  # old vertices
    dist, _ = cKDTree(nv).query(ours.vertices)
    assert dist.max() < 1e-12


def test_loop_and_warren_weights_differ_only_off_valence_6():
    m = _ico(2)
    a = loop_subdivide(m, vertex_weights="loop").vertices[: m.n_vertices]
    b = loop_subdivide(m, vertex_weights="warren").vertices[: m.n_vertices]
    edges, _ = unique_edges(m.faces)
    valence = np.bincount(edges.ravel(), minlength=m.n_vertices)
    diff = np.linalg.norm(a - b, axis=1)
    assert diff[valence == 6].max() < 1e-15  # both give beta = 1/16
    assert diff[valence == 5].min() > 1e-4


def test_affine_invariance():
    rng = np.random.default_rng(0)
    m = _cap(_ico(2, 50.0), 10.0)
    a = rng.normal(size=(3, 3))
    b = rng.normal(size=3) * 100
    moved = TriMesh(m.vertices @ a.T + b, m.faces)
    np.testing.assert_allclose(
        loop_subdivide(moved, iterations=2).vertices, loop_subdivide(m, iterations=2).vertices @ a.T + b, atol=1e-9
    )


def test_limit_surface_shrinks_inside_the_sphere():
    """Loop points are convex combinations of points on the unit sphere: they move inside,
    and the shrinkage converges geometrically (about 1/4 per level)."""
    m = _ico(2)
    mean_r, max_r = [1.0], []
    for k in range(1, 5):
        r = np.linalg.norm(loop_subdivide(m, iterations=k).vertices, axis=1)
        mean_r.append(r.mean())
        max_r.append(r.max())
    assert max(max_r) < 1.0
    steps = -np.diff(mean_r)
    assert (steps > 0).all()  # monotone shrinkage
    ratios = steps[1:] / steps[:-1]
    assert np.all((ratios > 0.15) & (ratios < 0.35)), ratios
    assert mean_r[-1] > 0.97


def test_head_seams_do_not_crack_and_uvs_split_linearly(head_obj):
    head = load_head(head_obj)
    welded, _ = weld(head)
    assert head.n_vertices > welded.n_vertices  # the scan has uv seams
    sub = loop_subdivide(head)
    # geometry: identical to subdividing the welded mesh (seams invisible), no cracks
    ref = loop_subdivide(welded)
    sub_welded, _ = weld(sub)
    assert sub_welded.n_vertices == ref.n_vertices
    dist, _ = cKDTree(ref.vertices).query(sub.vertices)
    assert dist.max() < 1e-9
    # uvs: old vertices keep theirs; each child triangle's uvs are the linear split of its parent's
    np.testing.assert_array_equal(sub.uvs[: head.n_vertices], head.uvs)
    parent_uv = head.uvs[head.faces]
    mid = {0: parent_uv[:, 0], 1: parent_uv[:, 1], 2: parent_uv[:, 2]}
    e01 = 0.5 * (mid[0] + mid[1])
    e12 = 0.5 * (mid[1] + mid[2])
    e20 = 0.5 * (mid[2] + mid[0])
    f = head.n_faces
    np.testing.assert_allclose(sub.uvs[sub.faces[3 * f :]], np.stack([e01, e12, e20], axis=1), atol=1e-15)

    def uv_area(m):
        a, b = m.uvs[m.faces[:, 1]] - m.uvs[m.faces[:, 0]], m.uvs[m.faces[:, 2]] - m.uvs[m.faces[:, 0]]
        return np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum() / 2

    assert abs(uv_area(sub) - uv_area(head)) < 1e-12


def test_loop_uv_rule_keeps_seam_uvs_on_the_seam():
    """With uv_rule="loop" the split mesh's seams are boundaries: a straight uv boundary stays straight."""
    n = 6
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    v = np.column_stack([x.ravel() * 100, y.ravel() * 100, np.zeros(n * n)])
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    m = TriMesh(v, f, np.column_stack([x.ravel(), y.ravel()]))
    s = loop_subdivide(m, uv_rule="loop")
    on_left = s.vertices[:, 0] < 1e-9
    np.testing.assert_allclose(s.uvs[on_left, 0], 0.0, atol=1e-15)


def test_subdivide_to_reaches_target(head_obj):
    head = load_head(head_obj)
    out = subdivide_to(head, 30_000)
    assert out.n_vertices >= 30_000
    assert out.n_faces == 4 * head.n_faces  # one level was enough, not two
    assert subdivide_to(head, 10) is head
    with pytest.raises(InputError, match="max_iterations"):
        subdivide_to(head, 10**9, max_iterations=1)


def test_bad_options():
    m = _ico(1)
    with pytest.raises(InputError, match="uv_rule"):
        loop_subdivide(m, uv_rule="cubic")
    with pytest.raises(InputError, match="vertex_weights"):
        loop_subdivide(m, vertex_weights="catmull")
    with pytest.raises(InputError, match="iterations"):
        loop_subdivide(m, iterations=-1)
