"""RayCaster: first hits against an analytic sphere, occlusion, visibility, interpolation."""

import numpy as np
import pytest
import trimesh

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.raycast import RayCaster, interpolate
from faceskin.model.mesh import TriMesh

R = 100.0  # mm


@pytest.fixture(scope="module")
def sphere():
    s = trimesh.creation.icosphere(subdivisions=5, radius=R)  # 20480 triangles
    v = np.asarray(s.vertices)
    uv = 0.5 + 0.4 * v[:, :2] / R  # a linear function of position, for the interpolation test
    return TriMesh(v, s.faces, uv, name="sphere")


def _inradius(mesh):
    n = mesh.face_normals()
    return float(np.min(np.abs(np.einsum("ij,ij->i", n, mesh.vertices[mesh.faces[:, 0]]))))


def _sphere_t(o, d, radius):
    """Analytic first intersection of unit rays with the sphere |x| = radius (nan on a miss)."""
    b = np.einsum("ij,ij->i", o, d)
    c = np.einsum("ij,ij->i", o, o) - radius**2
    disc = b * b - c
    with np.errstate(invalid="ignore"):
        return np.where(disc >= 0, -b - np.sqrt(disc), np.nan)


def _random_rays(rng, n, dist=400.0, spread=1.3 * R):
    o = rng.normal(size=(n, 3))
    o *= dist / np.linalg.norm(o, axis=1, keepdims=True)
    target = rng.uniform(-spread, spread, size=(n, 3))
    d = target - o
    return o, d / np.linalg.norm(d, axis=1, keepdims=True)


def test_hits_bracketed_by_circumscribed_and_inscribed_spheres(sphere):
    rng = np.random.default_rng(1)
    o, d = _random_rays(rng, 20000)
    rc = RayCaster(sphere)
    t, face, bary = rc.intersect(o, d)
    r_in = _inradius(sphere)
    # impact parameter: distance of the ray's line from the centre
    closest = np.linalg.norm(o - np.einsum("ij,ij->i", o, d)[:, None] * d, axis=1)
    sure_hit = closest < r_in - 1e-6
    sure_miss = closest > R + 1e-6
    assert sure_hit.sum() > 5000 and sure_miss.sum() > 1000
    assert (face[sure_hit] >= 0).all() and (face[sure_miss] == -1).all()
    assert np.isinf(t[sure_miss]).all() and np.isnan(bary[sure_miss]).all()
    # the polyhedron lies between the inscribed (r_in) and circumscribed (R) spheres
    t_outer, t_inner = _sphere_t(o, d, R), _sphere_t(o, d, r_in)
    assert (t[sure_hit] >= t_outer[sure_hit] - 1e-9).all()
    assert (t[sure_hit] <= t_inner[sure_hit] + 1e-9).all()
    # every hit point lies in the shell between the two spheres (R - r_in = 2.8e-4 R at 5 subdivisions)
    radius = np.linalg.norm(o[sure_hit] + t[sure_hit, None] * d[sure_hit], axis=1)
    assert radius.min() >= r_in - 1e-9 and radius.max() <= R + 1e-9
    # for rays through the middle the polyhedron is hit within R - r_in of the true sphere
    central = closest < 0.5 * R
    assert np.max(t[central] - t_outer[central]) < (R - r_in) / np.sqrt(1 - 0.25) + 1e-9


def test_hit_point_lies_on_the_hit_triangle(sphere):
    rng = np.random.default_rng(2)
    o, d = _random_rays(rng, 5000, spread=0.55 * R)  # targets within 0.96 R: every ray hits
    rc = RayCaster(sphere)
    hits = rc.trace(o, d)
    assert hits.hit.all()
    u, v = hits.bary[:, 0], hits.bary[:, 1]
    assert (u >= 0).all() and (v >= 0).all() and (u + v <= 1 + 1e-12).all()
    p_bary = interpolate(sphere.faces, hits.face, hits.bary, sphere.vertices)
    np.testing.assert_allclose(p_bary, o + hits.t[:, None] * d, atol=1e-8)  # float64 refinement
    np.testing.assert_allclose(hits.position, p_bary, atol=1e-8)
    # rays come from outside: the geometric normal faces the ray
    assert (np.einsum("ij,ij->i", hits.geometric_normal, d) < 0).all()
    # shading normal of a sphere is radial to within the tessellation angle
    radial = hits.position / np.linalg.norm(hits.position, axis=1, keepdims=True)
    assert np.min(np.einsum("ij,ij->i", hits.normal, radial)) > np.cos(np.radians(2.0))
    # uv is a linear function of position on the mesh, hence exactly of the hit point
    np.testing.assert_allclose(hits.uv, 0.5 + 0.4 * hits.position[:, :2] / R, atol=1e-10)


def _brute_force_first_hit(vertices, faces, o, d):
    """Reference: test every ray against every triangle (Moller-Trumbore, numpy), keep the nearest."""
    p0, p1, p2 = (vertices[faces[:, k]] for k in range(3))
    e1, e2 = p1 - p0, p2 - p0
    best_t = np.full(o.shape[0], np.inf)
    best_f = np.full(o.shape[0], -1)
    for i in range(o.shape[0]):
        pv = np.cross(d[i], e2)
        det = np.einsum("ij,ij->i", e1, pv)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = o[i] - p0
            u = np.einsum("ij,ij->i", s, pv) / det
            q = np.cross(s, e1)
            v = q @ d[i] / det
            t = np.einsum("ij,ij->i", e2, q) / det
        ok = (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        if ok.any():
            k = np.flatnonzero(ok)[np.argmin(t[ok])]
            best_t[i], best_f[i] = t[k], k
    return best_t, best_f


def test_agrees_with_brute_force_reference(sphere):
    rng = np.random.default_rng(3)
    o, d = _random_rays(rng, 300)
    t_ref, f_ref = _brute_force_first_hit(sphere.vertices, sphere.faces, o, d)
    t, face, _ = RayCaster(sphere).intersect(o, d)
    np.testing.assert_array_equal(face >= 0, f_ref >= 0)
    assert np.mean(face == f_ref) > 0.99  # may differ only for rays through a shared edge
    hit = f_ref >= 0
    np.testing.assert_allclose(t[hit], t_ref[hit], atol=1e-6)


def test_t_max_and_broadcast_directions(sphere):
    rc = RayCaster(sphere)
    o = np.array([[0.0, 0.0, -300.0], [0.0, 0.0, -300.0]])
    t, face, _ = rc.intersect(o, [0.0, 0.0, 2.0], t_max=[150.0, 250.0])
    assert face[0] == -1 and np.isinf(t[0])
    assert face[1] >= 0 and abs(t[1] - (300.0 - R)) < 1.0


def test_occluded_by_blocker():
    # a 2 x 2 mm square at z = 0
    quad = TriMesh([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], [[0, 1, 2], [0, 2, 3]])
    rc = RayCaster(quad)
    rng = np.random.default_rng(4)
    xy = rng.uniform(-2, 2, size=(4000, 2))
    o = np.column_stack([xy, np.full(4000, -5.0)])
    inside = (np.abs(xy) < 1 - 1e-6).all(axis=1)
    outside = (np.abs(xy) > 1 + 1e-6).any(axis=1)
    occ = rc.occluded(o, [0.0, 0.0, 1.0], 10.0)
    assert occ[inside].all() and not occ[outside].any()
    # a segment that stops short of the blocker is not occluded
    assert not rc.occluded(o[inside], [0.0, 0.0, 1.0], 4.9).any()
    # a ray leaving the blocker's own surface does not hit it (epsilon offset)
    start = np.column_stack([xy[inside], np.zeros(inside.sum())])
    assert not rc.occluded(start, [0.0, 0.0, 1.0], np.inf).any()
    assert not rc.occluded(start, [0.0, 0.0, -1.0], 100.0).any()


def test_far_side_of_sphere_not_visible(sphere):
    rc = RayCaster(sphere)
    eye = np.array([0.0, 0.0, 500.0])
    p, n = sphere.vertices, rc.vertex_normals
    vis = rc.visible(p, n, eye)
    facing = np.einsum("ij,ij->i", n, eye - p) / np.linalg.norm(eye - p, axis=1)
    # convex: visible exactly where the point faces the eye (grazing points excluded from the check)
    clear = np.abs(facing) > 0.05
    np.testing.assert_array_equal(vis[clear], facing[clear] > 0)
    assert not rc.visible([0.0, 0.0, -R], [0.0, 0.0, -1.0], eye)[0]
    assert rc.visible([0.0, 0.0, R], [0.0, 0.0, 1.0], eye)[0]


def test_visibility_blocked_by_another_object():
    # sphere A at the origin, sphere B between A and the eye
    a = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    b = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    b.apply_translation([0.0, 0.0, 40.0])
    both = trimesh.util.concatenate([a, b])
    rc = RayCaster(TriMesh(both.vertices, both.faces))
    eye = np.array([0.0, 0.0, 200.0])
    # A's pole facing the eye is hidden by B; a point on A's equator-ish side, off-axis, is not
    assert not rc.visible([0.0, 0.0, 10.0], [0.0, 0.0, 1.0], eye)[0]
    assert rc.visible([10.0, 0.0, 0.0], [1.0, 0.0, 0.5], [400.0, 0.0, 200.0])[0]


def test_threads_give_identical_results(sphere):
    rng = np.random.default_rng(5)
    o, d = _random_rays(rng, 300_000)  # > one chunk of 2^18 rays
    t1, f1, b1 = RayCaster(sphere, n_threads=1).intersect(o, d)
    t2, f2, b2 = RayCaster(sphere, n_threads=2).intersect(o, d)
    np.testing.assert_array_equal(f1, f2)
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(b1, b2)


def test_precision_far_from_origin(sphere):
    """Centring before the float32 conversion: a sphere 10 m away hits as precisely as at the origin."""
    shift = np.array([1e4, -2e4, 3e4])
    far = TriMesh(sphere.vertices + shift, sphere.faces)
    rng = np.random.default_rng(6)
    o, d = _random_rays(rng, 2000, spread=0.55 * R)
    t0, f0, _ = RayCaster(sphere).intersect(o, d)
    t1, f1, _ = RayCaster(far).intersect(o + shift, d)
    same = f0 == f1
    assert same.mean() > 0.99
    np.testing.assert_allclose(t1[same], t0[same], atol=1e-7)


def test_bad_input():
    with pytest.raises(GeometryError, match="no triangles"):
        RayCaster(TriMesh(np.zeros((3, 3)), np.zeros((0, 3), dtype=np.int64)))
    with pytest.raises(GeometryError, match="face indices"):
        RayCaster(TriMesh(np.zeros((3, 3)), [[0, 1, 5]]))
    rc = RayCaster(TriMesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]))
    with pytest.raises(InputError, match="broadcast"):
        rc.intersect(np.zeros((4, 3)), np.ones((3, 3)))
    with pytest.raises(InputError, match="non-zero"):
        rc.intersect(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(InputError, match=r"\(N, 3\)"):
        rc.occluded(np.zeros((2, 2)), np.ones((2, 2)), 1.0)
    with pytest.raises(InputError, match="epsilon_mm"):
        rc.occluded(np.zeros((1, 3)), np.ones((1, 3)), 1.0, epsilon_mm=-1.0)
