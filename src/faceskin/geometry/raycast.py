"""Batched ray casting against a :class:`~faceskin.model.mesh.TriMesh` with Embree.

The paper computes camera and light visibility of every surfel by splatting
(PAPER.md §2); ray casting answers the same question exactly. One
:class:`RayCaster` is built per mesh and then queried with millions of rays:

* :meth:`RayCaster.intersect` -- first hit ``(t, face, (u, v))`` per ray;
* :meth:`RayCaster.trace` -- the same plus hit position, interpolated shading
  normal and uv (a :class:`RayHits`);
* :meth:`RayCaster.occluded` -- Embree's any-hit (shadow-ray) query;
* :meth:`RayCaster.visible` -- "is this surface point seen from that eye?".

Implementation: the scene is an ``embreex`` ``EmbreeScene`` built directly
(``embreex.mesh_construction.TriangleMesh``), queried with
``EmbreeScene.run(..., output=True)`` which returns ``tfar``, ``primID`` and the
barycentrics in one pass over the rays (``benchmarks/raycast.py`` compares it
with trimesh's ``RayMeshIntersector``). Rays are processed in chunks (bounded
temporary memory) and, with ``n_threads > 1``, the chunks run on a thread pool
(``EmbreeScene.run`` releases the GIL while tracing).

Precision
---------
Embree stores vertices and traverses rays in float32. The caster subtracts the
centre of the mesh's bounding box (in float64) from vertices and ray origins
before the conversion, so float32 resolution is that of the mesh's own extent:
for a 300 mm head about 2e-5 mm. Which triangle is hit is decided in float32
(a ray passing within ~1e-5 mm of an edge may be given to the neighbouring
triangle); the distance ``t`` and the barycentrics of that triangle are then
recomputed in float64 (Moller-Trumbore on the hit triangle), so hit points lie
on the hit triangle's plane to ~1e-9 mm.

Epsilons
--------
Embree's ``tnear`` is fixed at 0 by embreex, so secondary rays that start on
the surface are moved off it: :meth:`occluded` moves each origin
``epsilon_mm`` along its direction, :meth:`visible` moves each point
``epsilon_mm`` along its (eye-facing) normal. The default
``DEFAULT_EPSILON_MM = 1e-2`` mm (10 micrometres) is ~500 float32 ulps at the
scale of a head and far below the ~1 mm features of a face scan. Points that
do not lie exactly on the cast mesh (e.g. surfels of a finer subdivision) need
an epsilon of the order of their distance to it.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh as _EmbreeTriangleMesh

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.topology import smooth_vertex_normals
from faceskin.model.mesh import TriMesh

__all__ = ["DEFAULT_EPSILON_MM", "RayCaster", "RayHits", "interpolate"]

DEFAULT_EPSILON_MM = 1e-2
"""Default offset (mm) of secondary-ray origins off the surface."""

_CHUNK = 1 << 18  # rays per Embree call: 2^18 rays ~ 12 MB of temporaries
_FAR = np.float32(1e37)  # Embree's "infinite" tfar


@dataclass(eq=False)
class RayHits:
    """First hits of a batch of rays.

    Attributes
    ----------
    t : (N,) float64 ndarray, mm
        Distance along the unit ray direction; ``inf`` on a miss.
    face : (N,) int64 ndarray
        Index of the hit triangle; ``-1`` on a miss.
    bary : (N, 2) float64 ndarray
        Embree barycentrics ``(u, v)``: the hit point is
        ``(1 - u - v) p0 + u p1 + v p2`` of the triangle ``(p0, p1, p2)``; NaN on a miss.
    position : (N, 3) float64 ndarray, mm
        Hit point (NaN on a miss).
    normal : (N, 3) float64 ndarray
        Unit shading normal, the barycentric interpolation of the vertex
        normals (NaN on a miss).
    geometric_normal : (N, 3) float64 ndarray
        Unit normal of the hit triangle, right-hand rule (NaN on a miss).
    uv : (N, 2) float64 ndarray or None
        Interpolated texture coordinates (glTF convention), None when the mesh has no uvs.
    """

    t: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    geometric_normal: np.ndarray
    uv: np.ndarray | None

    @property
    def hit(self) -> np.ndarray:
        """(N,) bool: the ray hit the mesh."""
        return self.face >= 0


def interpolate(faces: np.ndarray, face: np.ndarray, bary: np.ndarray, attr: np.ndarray) -> np.ndarray:
    """Interpolate a per-vertex attribute at points given by face and barycentrics.

    Parameters
    ----------
    faces : (F, 3) int ndarray
        Triangles of the mesh.
    face : (N,) int ndarray
        Triangle of each point; ``-1`` marks "no point" (result NaN).
    bary : (N, 2) float ndarray
        Embree barycentrics ``(u, v)`` (weights ``1 - u - v``, ``u``, ``v`` of
        the triangle's vertices 0, 1, 2).
    attr : (V,) or (V, C) ndarray
        Per-vertex values.

    Returns
    -------
    (N,) or (N, C) float64 ndarray
    """
    faces = np.asarray(faces)
    face = np.asarray(face, dtype=np.int64).reshape(-1)
    bary = np.asarray(bary, dtype=np.float64).reshape(-1, 2)
    attr = np.asarray(attr, dtype=np.float64)
    if bary.shape[0] != face.shape[0]:
        raise InputError(f"face has {face.shape[0]} entries but bary has {bary.shape[0]} rows")
    if faces.size and (face.max(initial=-1) >= faces.shape[0] or face.min(initial=0) < -1):
        raise InputError(f"face indices must lie in [-1, {faces.shape[0] - 1}]")
    scalar = attr.ndim == 1
    a = np.ascontiguousarray(attr[:, None] if scalar else attr.reshape(attr.shape[0], -1))
    out = np.empty((face.shape[0], a.shape[1]))
    _interpolate_kernel(np.ascontiguousarray(faces, dtype=np.int64), face, np.ascontiguousarray(bary), a, out)
    return out[:, 0] if scalar else out.reshape((face.shape[0],) + attr.shape[1:])


@numba.njit(cache=True, nogil=True)
def _interpolate_kernel(faces, face, bary, attr, out):  # pragma: no cover - numba kernel
    """out[i] = (1 - u - v) attr[f0] + u attr[f1] + v attr[f2]; NaN where face[i] < 0."""
    for i in range(face.shape[0]):
        f = face[i]
        if f < 0:
            for k in range(attr.shape[1]):
                out[i, k] = np.nan
            continue
        u, v = bary[i, 0], bary[i, 1]
        w = 1.0 - u - v
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        for k in range(attr.shape[1]):
            out[i, k] = w * attr[i0, k] + u * attr[i1, k] + v * attr[i2, k]


class RayCaster:
    """Embree scene of one mesh, queried with batches of rays.

    Parameters
    ----------
    mesh : TriMesh
        Geometry (mm). Kept by reference: do not modify it while the caster lives.
    vertex_normals : (V, 3) ndarray, optional
        Shading normals; default: area-weighted vertex normals averaged across
        uv seams (:func:`faceskin.geometry.topology.smooth_vertex_normals`).
    n_threads : int, optional
        Threads tracing chunks of rays in parallel (default 1: the caller owns
        the parallelism); ``None`` uses ``os.cpu_count()``.
    robust : bool, optional
        Embree's robust (watertight) traversal, default True: rays cannot slip
        between two triangles that share an edge.

    Examples
    --------
    >>> import trimesh
    >>> s = trimesh.creation.icosphere(subdivisions=3, radius=10.0)
    >>> rc = RayCaster(TriMesh(s.vertices, s.faces))
    >>> t, face, bary = rc.intersect([[0.0, 0.0, -50.0]], [[0.0, 0.0, 1.0]])
    >>> bool(39.9 < t[0] < 40.1)
    True
    """

    def __init__(
        self,
        mesh: TriMesh,
        *,
        vertex_normals: np.ndarray | None = None,
        n_threads: int | None = 1,
        robust: bool = True,
    ):
        if not isinstance(mesh, TriMesh):
            raise InputError(f"RayCaster needs a TriMesh, got {type(mesh).__name__}")
        if mesh.n_faces == 0:
            raise GeometryError(f"mesh '{mesh.name}' has no triangles to cast rays against")
        if not np.isfinite(mesh.vertices).all():
            raise GeometryError(f"mesh '{mesh.name}' has NaN or infinite vertex coordinates")
        if mesh.faces.min() < 0 or mesh.faces.max() >= mesh.n_vertices:
            raise GeometryError(f"mesh '{mesh.name}' has face indices outside [0, {mesh.n_vertices - 1}]")
        self.mesh = mesh
        if vertex_normals is None:
            vertex_normals = smooth_vertex_normals(mesh)
        vertex_normals = np.asarray(vertex_normals, dtype=np.float64)
        if vertex_normals.shape != mesh.vertices.shape:
            raise InputError(f"vertex_normals must have shape {mesh.vertices.shape}, got {vertex_normals.shape}")
        self.vertex_normals = vertex_normals
        self.n_threads = (os.cpu_count() or 1) if n_threads is None else max(1, int(n_threads))
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        self._shift = 0.5 * (lo + hi)  # float64 centre: float32 only sees the mesh's extent
        self._scene = rtcore_scene.EmbreeScene(robust=bool(robust))
        _EmbreeTriangleMesh(
            scene=self._scene,
            vertices=np.ascontiguousarray(mesh.vertices - self._shift, dtype=np.float32),
            indices=np.ascontiguousarray(mesh.faces, dtype=np.int32),
        )
        self._tri = np.ascontiguousarray(mesh.vertices[mesh.faces])  # (F, 3, 3) float64 for refinement
        self._face_normals = mesh.face_normals()
        # the first query commits (builds the BVH): do it now, not racing in worker threads
        self._scene.run(np.zeros((1, 3), np.float32), np.ones((1, 3), np.float32))

    # ------------------------------------------------------------------ queries
    def intersect(
        self, origins: np.ndarray, directions: np.ndarray, *, t_max: float | np.ndarray = np.inf
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First hit of every ray.

        Parameters
        ----------
        origins : (N, 3) or (3,) array_like, mm
        directions : (N, 3) or (3,) array_like
            Need not be unit length (they are normalised); broadcast against ``origins``.
        t_max : float or (N,) array_like, mm, optional
            Hits farther than this are ignored (default: none).

        Returns
        -------
        t : (N,) float64, mm, ``inf`` on a miss
        face : (N,) int64, ``-1`` on a miss
        bary : (N, 2) float64 Embree barycentrics ``(u, v)``, NaN on a miss
        """
        o, d = self._rays(origins, directions)
        tmax = self._tmax(t_max, o.shape[0])
        return self._intersect(o, d, tmax)

    def trace(self, origins: np.ndarray, directions: np.ndarray, *, t_max: float | np.ndarray = np.inf) -> RayHits:
        """First hits with position, shading normal, geometric normal and uv.

        Same parameters as :meth:`intersect`; returns a :class:`RayHits`.
        """
        o, d = self._rays(origins, directions)
        t, face, bary = self._intersect(o, d, self._tmax(t_max, o.shape[0]))
        position = o + t[:, None] * d
        position[face < 0] = np.nan
        normal = self.interpolate(face, bary, self.vertex_normals)
        normal /= np.sqrt(np.einsum("ij,ij->i", normal, normal))[:, None]
        gn = np.full_like(position, np.nan)
        ok = face >= 0
        gn[ok] = self._face_normals[face[ok]]
        uv = None if self.mesh.uvs is None else self.interpolate(face, bary, self.mesh.uvs)
        return RayHits(t=t, face=face, bary=bary, position=position, normal=normal, geometric_normal=gn, uv=uv)

    def occluded(
        self,
        origins: np.ndarray,
        directions: np.ndarray,
        t_max: float | np.ndarray,
        *,
        epsilon_mm: float = DEFAULT_EPSILON_MM,
    ) -> np.ndarray:
        """Shadow rays: is any triangle hit within ``(epsilon_mm, t_max)``?

        Parameters
        ----------
        origins : (N, 3) or (3,) array_like, mm
        directions : (N, 3) or (3,) array_like (normalised here)
        t_max : float or (N,) array_like, mm
            Length of each segment (e.g. the distance to the light); ``inf`` allowed.
        epsilon_mm : float, optional
            Each origin is moved this far along its direction before tracing
            (and ``t_max`` shortened by as much) so a ray leaving the surface
            does not hit its own triangle. Default ``DEFAULT_EPSILON_MM``.

        Returns
        -------
        (N,) bool ndarray
            True where the segment is blocked.
        """
        o, d = self._rays(origins, directions)
        eps = _check_epsilon(epsilon_mm)
        tmax = self._tmax(t_max, o.shape[0]) - eps
        return self._occluded(o + eps * d, d, tmax)

    def visible(
        self,
        points: np.ndarray,
        normals: np.ndarray,
        eye_positions: np.ndarray,
        *,
        epsilon_mm: float = DEFAULT_EPSILON_MM,
    ) -> np.ndarray:
        """Is each surface point seen from (or lit by) a point eye / light?

        A point is visible when it faces the eye (``dot(n, e - p) > 0``) and the
        segment from ``p + epsilon_mm * n`` to the eye hits no triangle.

        Parameters
        ----------
        points : (N, 3) array_like, mm
            Points on (or within ``epsilon_mm`` of) the mesh.
        normals : (N, 3) array_like
            Outward normals at the points (normalised here).
        eye_positions : (3,) or (N, 3) array_like, mm
            A camera centre or light position, or one per point.
        epsilon_mm : float, optional
            Offset of the ray origin along the normal, default ``DEFAULT_EPSILON_MM``.

        Returns
        -------
        (N,) bool ndarray
        """
        p = _as_points(points, "points")
        n = _as_points(normals, "normals")
        e = _as_points(eye_positions, "eye_positions")
        try:
            p, n, e = np.broadcast_arrays(p, n, e)
        except ValueError:
            raise InputError(
                f"points {p.shape}, normals {n.shape} and eye_positions {e.shape} do not broadcast"
            ) from None
        eps = _check_epsilon(epsilon_mm)
        n = n / np.linalg.norm(n, axis=1, keepdims=True)
        to_eye = e - p
        facing = np.einsum("ij,ij->i", n, to_eye) > 0.0
        o = p + eps * n
        d = e - o
        dist = np.linalg.norm(d, axis=1)
        good = facing & (dist > 0)
        out = np.zeros(p.shape[0], dtype=bool)
        if good.any():
            dg = d[good] / dist[good, None]
            out[good] = ~self._occluded(o[good], dg, dist[good])
        return out

    def interpolate(self, face: np.ndarray, bary: np.ndarray, per_vertex_attr: np.ndarray) -> np.ndarray:
        """Barycentric interpolation of a per-vertex attribute at hits (see :func:`interpolate`)."""
        return interpolate(self.mesh.faces, face, bary, per_vertex_attr)

    # ------------------------------------------------------------------ private
    def _rays(self, origins, directions) -> tuple[np.ndarray, np.ndarray]:
        o = _as_points(origins, "origins")
        d = _as_points(directions, "directions")
        try:
            o, d = np.broadcast_arrays(o, d)
        except ValueError:
            raise InputError(f"origins {o.shape} and directions {d.shape} do not broadcast") from None
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        if not (length > 0).all():
            raise InputError("ray directions must be non-zero")
        return np.ascontiguousarray(o), d / length[:, None]

    @staticmethod
    def _tmax(t_max, n: int) -> np.ndarray:
        tmax = np.broadcast_to(np.asarray(t_max, dtype=np.float64), (n,)).astype(np.float64)
        if np.isnan(tmax).any():
            raise InputError("t_max contains NaN")
        return tmax

    def _map(self, fn, n: int):
        """Run ``fn(slice)`` over chunks of ``n`` rays, on the thread pool if any."""
        slices = [slice(i, min(i + _CHUNK, n)) for i in range(0, n, _CHUNK)]
        if self.n_threads > 1 and len(slices) > 1:
            with ThreadPoolExecutor(self.n_threads) as pool:
                return list(pool.map(fn, slices))
        return [fn(s) for s in slices]

    def _intersect(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray):
        n = o.shape[0]
        t = np.full(n, np.inf)
        face = np.full(n, -1, dtype=np.int64)
        bary = np.full((n, 2), np.nan)
        o32 = (o - self._shift).astype(np.float32)
        d32 = d.astype(np.float32)
        far = np.minimum(tmax, float(_FAR)).astype(np.float32)

        def run(s: slice):
            res = self._scene.run(o32[s], d32[s], dists=far[s].copy(), output=True)
            prim = res["primID"].astype(np.int64)
            hit = (prim >= 0) & (prim < self.mesh.n_faces)
            idx = np.flatnonzero(hit) + s.start
            face[idx] = prim[hit]
            t[idx] = res["tfar"][hit]
            bary[idx, 0] = res["u"][hit]
            bary[idx, 1] = res["v"][hit]

        if n:
            self._map(run, n)
            _refine_hits(self._tri, o, d, face, t, bary)
        return t, face, bary

    def _occluded(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray) -> np.ndarray:
        n = o.shape[0]
        out = np.zeros(n, dtype=bool)
        live = tmax > 0
        o32 = (o - self._shift).astype(np.float32)
        d32 = d.astype(np.float32)
        far = np.where(live, np.minimum(tmax, float(_FAR)), 0.0).astype(np.float32)

        def run(s: slice):
            res = self._scene.run(o32[s], d32[s], dists=far[s].copy(), query="OCCLUDED")
            out[s] = (res != -1) & live[s]

        if n:
            self._map(run, n)
        return out


def _as_points(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=np.float64)
    if a.ndim == 1:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != 3:
        raise InputError(f"{name} must have shape (N, 3) or (3,), got {np.shape(x)}")
    if not np.isfinite(a).all():
        raise InputError(f"{name} contains NaN or infinite values")
    return a


def _check_epsilon(eps) -> float:
    eps = float(eps)
    if not (eps >= 0.0 and np.isfinite(eps)):
        raise InputError(f"epsilon_mm must be finite and >= 0, got {eps}")
    return eps


@numba.njit(cache=True, nogil=True)
def _refine_hits(tri, o, d, face, t, bary):  # pragma: no cover - numba kernel
    """Recompute t and (u, v) in float64 on the triangle Embree reported (Moller-Trumbore 1997)."""
    for i in range(face.shape[0]):
        f = face[i]
        if f < 0:
            continue
        e1x = tri[f, 1, 0] - tri[f, 0, 0]
        e1y = tri[f, 1, 1] - tri[f, 0, 1]
        e1z = tri[f, 1, 2] - tri[f, 0, 2]
        e2x = tri[f, 2, 0] - tri[f, 0, 0]
        e2y = tri[f, 2, 1] - tri[f, 0, 1]
        e2z = tri[f, 2, 2] - tri[f, 0, 2]
        px = d[i, 1] * e2z - d[i, 2] * e2y
        py = d[i, 2] * e2x - d[i, 0] * e2z
        pz = d[i, 0] * e2y - d[i, 1] * e2x
        det = e1x * px + e1y * py + e1z * pz
        if det == 0.0:
            continue
        inv = 1.0 / det
        sx = o[i, 0] - tri[f, 0, 0]
        sy = o[i, 1] - tri[f, 0, 1]
        sz = o[i, 2] - tri[f, 0, 2]
        u = (sx * px + sy * py + sz * pz) * inv
        qx = sy * e1z - sz * e1y
        qy = sz * e1x - sx * e1z
        qz = sx * e1y - sy * e1x
        v = (d[i, 0] * qx + d[i, 1] * qy + d[i, 2] * qz) * inv
        tt = (e2x * qx + e2y * qy + e2z * qz) * inv
        if not (np.isfinite(tt) and tt > 0.0):
            continue
        # a float32 edge decision can put the hit a hair outside [0, 1]: clamp into the triangle
        u = min(max(u, 0.0), 1.0)
        v = min(max(v, 0.0), 1.0 - u)
        t[i] = tt
        bary[i, 0] = u
        bary[i, 1] = v
