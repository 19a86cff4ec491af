"""Disk parameterisation: topology checks, exactness on the plane, bijectivity, distortion."""

import igl
import numpy as np
import pytest
import trimesh

from faceskin.errors import GeometryError
from faceskin.geometry.parameterize import check_disk, distortion, parameterize
from faceskin.geometry.topology import largest_component, submesh
from faceskin.model.mesh import TriMesh

MM_PER_UNIT = 53.0  # refdata/README.md


def load_head(path) -> TriMesh:
    m = trimesh.load(path, process=False, maintain_order=False)
    uv = np.asarray(m.visual.uv, dtype=np.float64).copy()
    uv[:, 1] = 1.0 - uv[:, 1]  # OBJ -> glTF
    return TriMesh(np.asarray(m.vertices) * MM_PER_UNIT, np.asarray(m.faces), uv, name="leeperrysmith")


def _sphere(sub=3, radius=80.0):
    s = trimesh.creation.icosphere(subdivisions=sub, radius=radius)
    return TriMesh(s.vertices, s.faces, name="sphere")


def _hemisphere(sub=3):
    m = _sphere(sub)
    return submesh(m, (m.vertices[m.faces][:, :, 2] > -1e-9).all(axis=1))


def _planar_disk():
    """A flat, irregular disk: the hemisphere's triangulation projected onto z = 0 and squashed."""
    h = _hemisphere(3)
    v = h.vertices.copy()
    v[:, 2] = 0.0
    v[:, 1] *= 0.6
    return TriMesh(v, h.faces, name="flat")


def _signed_uv_areas(m):
    q = m.uvs[m.faces]
    return 0.5 * ((q[:, 1, 0] - q[:, 0, 0]) * (q[:, 2, 1] - q[:, 0, 1]) - (q[:, 2, 0] - q[:, 0, 0]) * (q[:, 1, 1] - q[:, 0, 1]))


@pytest.mark.parametrize("method", ["lscm", "slim"])
def test_planar_disk_is_mapped_isometrically(method):
    """A flat mesh has an exact isometry to the plane; LSCM and SLIM must find it (up to a similarity)."""
    flat = _planar_disk()
    # SLIM iterates from the circle-bounded Tutte map; run it to convergence (measured 2e-8 at 100)
    options = {"iterations": 100, "tol": 0.0} if method == "slim" else {}
    r = parameterize(flat, method=method, margin=0.05, **options)
    assert r.n_flipped == 0
    assert r.area_log_rms < 1e-6
    assert abs(r.stretch_l2 - 1.0) < 1e-6
    # orientation: 3D +x -> +u, 3D +y -> -v, so uv = s * (x, -y) + c
    uv, xy = r.mesh.uvs, flat.vertices[:, :2] * [1, -1]
    scale = np.std(uv[:, 0]) / np.std(xy[:, 0])
    np.testing.assert_allclose(uv - uv.mean(0), (xy - xy.mean(0)) * scale, atol=1e-6)
    # fitted into [margin, 1 - margin] with the long side touching the margins
    assert abs(uv[:, 0].min() - 0.05) < 1e-12 and abs(uv[:, 0].max() - 0.95) < 1e-12
    assert uv[:, 1].min() > 0.05 and uv[:, 1].max() < 0.95


def test_hemisphere_bijective_and_slim_preserves_area_better():
    h = _hemisphere(3)
    res = {m: parameterize(h, method=m) for m in ("slim", "lscm", "tutte")}
    for m, r in res.items():
        assert r.n_flipped == 0, m
        assert igl.flipped_triangles(r.mesh.uvs, r.mesh.faces).size in (0, r.mesh.n_faces), m
        a = _signed_uv_areas(r.mesh)
        assert (a > 0).all() or (a < 0).all(), m  # one orientation: locally injective
        assert np.isfinite([r.area_log_rms, r.area_ratio_min, r.area_ratio_max, r.stretch_l2]).all()
        assert (r.mesh.uvs >= 0.02 - 1e-12).all() and (r.mesh.uvs <= 0.98 + 1e-12).all()
    # the area-preserving option beats the conformal map on area distortion
    # (measured area_log_rms: slim 0.17, lscm 0.39, tutte 0.36; max/min ratio 1.85, 4.18, 4.06)
    assert res["slim"].area_log_rms < 0.6 * res["lscm"].area_log_rms
    assert res["slim"].area_log_rms < 0.25
    assert res["slim"].area_ratio_max / res["slim"].area_ratio_min < 2.5
    # and a conformal map of a hemisphere must distort area (a sphere is not developable)
    assert res["lscm"].area_ratio_max / res["lscm"].area_ratio_min > 3.0


def test_distortion_of_a_known_map():
    """uv = (x, y) of a flat square whose right half is stretched 3x in u: two area ratios, 3:1."""
    v = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [0, 1, 0], [1, 1, 0], [2, 1, 0]], dtype=float)
    f = np.array([[0, 1, 4], [0, 4, 3], [1, 2, 5], [1, 5, 4]])
    uv = np.array([[0, 0], [1, 0], [4, 0], [0, 1], [1, 1], [4, 1]], dtype=float) / 4
    d = distortion(TriMesh(v, f, uv))
    # total 3D area 2 (each half 1); uv areas 1/16 and 3/16 -> ratios 0.5 and 1.5
    assert d["n_flipped"] == 0
    np.testing.assert_allclose([d["area_ratio_min"], d["area_ratio_max"]], [0.5, 1.5], rtol=1e-12)
    np.testing.assert_allclose(d["area_log_rms"], np.sqrt(0.5 * np.log(0.5) ** 2 + 0.5 * np.log(1.5) ** 2), rtol=1e-12)


def test_closed_and_non_disk_meshes_raise(head_obj):
    with pytest.raises(GeometryError, match="closed"):
        parameterize(_sphere())
    with pytest.raises(GeometryError, match="closed"):
        parameterize(load_head(head_obj))  # the scan is a closed surface
    s = _sphere()
    z = s.vertices[s.faces][:, :, 2].mean(axis=1)
    band = submesh(s, np.abs(z) < 40.0)  # an annulus: two boundary loops
    with pytest.raises(GeometryError, match="2 boundary loops"):
        check_disk(band)
    caps = submesh(s, np.abs(z) > 40.0)  # two separate caps
    with pytest.raises(GeometryError, match="2 connected components"):
        check_disk(caps)
    fin = TriMesh([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], [[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(GeometryError, match="non-manifold edges"):
        check_disk(fin)
    flat = TriMesh([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 2]])
    with pytest.raises(GeometryError, match="degenerate"):
        check_disk(flat)


def test_cropped_face_of_the_head_parameterises(head_obj):
    head = load_head(head_obj)
    front = (head.vertices[head.faces][:, :, 2] > 20.0).all(axis=1)  # the face looks towards +z
    face = largest_component(submesh(head, front))  # keeps the scan's uv seams: they are welded
    r = parameterize(face, method="slim", iterations=40)
    assert r.mesh.n_vertices < face.n_vertices  # seams welded
    np.testing.assert_array_equal(r.mesh.vertices[r.vertex_index], face.vertices)
    assert r.n_flipped == 0
    a = _signed_uv_areas(r.mesh)
    assert (a > 0).all() or (a < 0).all()
    # the deep eye sockets make some distortion unavoidable; 98 % of the area within a factor 5
    # (measured at 40 iterations: area_log_rms 0.52, p01 0.25, p99 2.0)
    assert r.area_log_rms < 0.8
    assert r.area_ratio_p01 > 0.2 and r.area_ratio_p99 < 5.0
    # the face is upright in the texture: v decreases with height y, u grows with x
    assert np.corrcoef(r.mesh.uvs[:, 1], r.mesh.vertices[:, 1])[0, 1] < -0.9
    assert np.corrcoef(r.mesh.uvs[:, 0], r.mesh.vertices[:, 0])[0, 1] > 0.9
    # the conformal map of the same crop compresses the eye sockets far more (measured 4.07)
    assert parameterize(face, method="lscm").area_log_rms > 2 * r.area_log_rms
