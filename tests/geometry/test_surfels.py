"""Surfels: areas partition the surface; texel rasterisation covers each texel once."""

import numpy as np
import pytest
import trimesh

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.parameterize import parameterize
from faceskin.geometry.surfels import surfels_from_mesh, surfels_from_texture
from faceskin.geometry.topology import submesh
from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.model.mesh import TriMesh

MM_PER_UNIT = 53.0  # refdata/README.md


def load_head(path) -> TriMesh:
    m = trimesh.load(path, process=False, maintain_order=False)
    uv = np.asarray(m.visual.uv, dtype=np.float64).copy()
    uv[:, 1] = 1.0 - uv[:, 1]  # OBJ -> glTF
    return TriMesh(np.asarray(m.vertices) * MM_PER_UNIT, np.asarray(m.faces), uv, name="leeperrysmith")


def _grid(n, width=120.0, height=80.0):
    """Planar n x n-quad grid in the z = 0 plane, uv = (x / width, y / height)."""
    x, y = np.meshgrid(np.linspace(0, 1, n + 1), np.linspace(0, 1, n + 1))
    v = np.column_stack([x.ravel() * width, y.ravel() * height, np.zeros(x.size)])
    idx = np.arange(x.size).reshape(n + 1, n + 1)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    f = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return TriMesh(v, f, np.column_stack([x.ravel(), y.ravel()]), name="grid")


@pytest.mark.parametrize("rule", ["barycentric", "voronoi"])
def test_vertex_surfel_areas_sum_to_mesh_area(head_obj, rule):
    head = load_head(head_obj)
    s = surfels_from_mesh(head, area=rule)
    assert len(s) == head.n_vertices
    total = head.face_areas().sum()
    assert abs(s.area.sum() - total) <= 1e-9 * total
    assert (s.area > 0).all()
    np.testing.assert_allclose(np.linalg.norm(s.normal, axis=1), 1.0, atol=1e-12)
    # the source face uses the vertex at the corner named by bary
    corner = np.where(s.bary[:, 0] == 1, 1, np.where(s.bary[:, 1] == 1, 2, 0))
    np.testing.assert_array_equal(head.faces[s.face, corner], np.arange(head.n_vertices))
    np.testing.assert_array_equal(s.uv, head.uvs)


def test_vertex_normals_continuous_across_seams(head_obj):
    head = load_head(head_obj)
    s = surfels_from_mesh(head)
    _, inv = np.unique(head.vertices, axis=0, return_inverse=True)
    inv = inv.ravel()
    # copies of a seam vertex (same position) share one normal
    first = np.zeros(inv.max() + 1, dtype=np.int64)
    first[inv[::-1]] = np.arange(inv.size)[::-1]
    np.testing.assert_array_equal(s.normal, s.normal[first[inv]])


def test_texture_rasterisation_covers_every_texel_once():
    """uv = a scaled copy of the plane: texel centres fall on many shared edges and diagonals."""
    size = 32
    m = _grid(8)  # 8 x 8 quads: every 4th texel row/column lies on a grid line, diagonals hit centres
    face, bary, n_overlap = rasterize_uv(m, size)
    assert n_overlap == 0
    assert (face >= 0).all()
    s, texels = surfels_from_texture(m, size)
    assert len(s) == size * size
    rows, cols = texels[:, 0], texels[:, 1]
    np.testing.assert_allclose(s.uv, np.column_stack([(cols + 0.5) / size, (rows + 0.5) / size]), atol=0)
    # position is the affine image of the texel centre; area is exactly one texel's share
    np.testing.assert_allclose(s.position[:, 0], s.uv[:, 0] * 120.0, atol=1e-10)
    np.testing.assert_allclose(s.position[:, 1], s.uv[:, 1] * 80.0, atol=1e-10)
    np.testing.assert_allclose(s.area, 120.0 * 80.0 / size**2, rtol=1e-12)
    np.testing.assert_allclose(s.normal, np.tile([0.0, 0.0, 1.0], (len(s), 1)), atol=1e-12)


def test_mirrored_uvs_rasterise_with_the_same_coverage():
    m = _grid(5)
    flipped = TriMesh(m.vertices, m.faces, np.column_stack([1 - m.uvs[:, 0], m.uvs[:, 1]]))
    f1, _, _ = rasterize_uv(m, 20)
    f2, b2, n2 = rasterize_uv(flipped, 20)
    assert (f1 >= 0).all() and (f2 >= 0).all() and n2 == 0
    s, _ = surfels_from_texture(flipped, 20)
    np.testing.assert_allclose(s.position[:, 0], (1 - s.uv[:, 0]) * 120.0, atol=1e-10)


@pytest.fixture(scope="module")
def hemisphere_with_uvs():
    s = trimesh.creation.icosphere(subdivisions=4, radius=80.0)
    m = TriMesh(s.vertices, s.faces)
    cap = submesh(m, (m.vertices[m.faces][:, :, 2] > -1e-9).all(axis=1))
    return parameterize(cap, method="tutte").mesh  # bijective uv map


@pytest.mark.parametrize(("size", "tol"), [(128, 5e-3), (512, 5e-4)])
def test_texture_surfel_areas_sum_to_mesh_area(hemisphere_with_uvs, size, tol):
    m = hemisphere_with_uvs
    s, texels = surfels_from_texture(m, size)
    total = m.face_areas().sum()
    # boundary texels count in or out by their centre; the errors along the boundary largely
    # cancel (measured: -1.5e-3 at 128, 6e-6 at 512; the worst case perimeter / (area size) is 0.03 / 0.008)
    assert abs(s.area.sum() / total - 1) < tol
    assert np.unique(texels[:, 0] * size + texels[:, 1]).size == len(s)  # one surfel per texel
    # positions lie on the hemisphere's triangles (inside the sphere, above the cut)
    r = np.linalg.norm(s.position, axis=1)
    assert r.max() <= 80.0 + 1e-9 and r.min() > 79.0


def test_head_texture_surfels(head_obj):
    head = load_head(head_obj)
    s, texels = surfels_from_texture(head, 256)
    total = head.face_areas().sum()
    # the scan's own uv layout has 16 zero-area uv triangles and a few overlapping texels
    assert abs(s.area.sum() / total - 1) < 0.015  # measured -0.8 %
    _, _, n_overlap = rasterize_uv(head, 256)
    assert n_overlap < 1e-3 * len(s)


def test_errors():
    m = _grid(2)
    with pytest.raises(GeometryError, match="no uvs"):
        surfels_from_texture(TriMesh(m.vertices, m.faces), 16)
    with pytest.raises(GeometryError, match="no texel centre"):
        surfels_from_texture(TriMesh(m.vertices, m.faces, m.uvs + 5.0), 16)
    with pytest.raises(InputError, match="positive integer"):
        surfels_from_texture(m, 0)
    with pytest.raises(InputError, match="area"):
        surfels_from_mesh(m, area="heron")
