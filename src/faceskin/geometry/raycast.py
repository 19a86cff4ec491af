"""Batched ray casting against a :class:`~faceskin.model.mesh.TriMesh` with Embree.

The paper computes camera and light visibility of every surfel by splatting
(PAPER.md §2); ray casting answers the same question exactly. One
:class:`RayCaster` is built per mesh and then queried with millions of rays:

* :meth:`RayCaster.intersect` -- first hit ``(t, face, (u, v))`` per ray;
* :meth:`RayCaster.trace` -- the same plus hit position, interpolated shading
  normal and uv (a :class:`RayHits`);
* :meth:`RayCaster.occluded` -- Embree's any-hit (shadow-ray) query;
* :meth:`RayCaster.visible` -- "is this surface point seen from that eye?".

Implementation: the scene is built with Embree 4 directly
(:class:`faceskin.geometry.embree.EmbreeScene`, the library the ``embreex``
wheel ships, loaded with ctypes) and queried from numba kernels that call
``rtcIntersect1`` / ``rtcOccluded1`` per ray, convert the rays to float32 on
the fly and refine the hits in the same pass (``benchmarks/raycast.py``
compares it with embreex's ``EmbreeScene.run`` and trimesh). Rays are
processed in chunks and, with ``n_threads > 1``, the chunks run on a thread
pool (the kernels release the GIL).

:meth:`RayCaster.camera_faces` answers the primary-visibility question of a
pinhole camera (which triangle each pixel sample sees) by an exact z-buffer
rasterisation instead (:mod:`faceskin.geometry.rasterize`: the ray through a
pixel sample hits a triangle iff the sample lies in the triangle's
projection), with the same samples (:mod:`faceskin.geometry.camera_rays`), the
same float64 geometry and a watertight edge rule; it falls back to ray casting
when a triangle crosses the camera's plane.

Precision
---------
Embree stores vertices and traverses rays in float32. The caster subtracts the
centre of the mesh's bounding box (in float64) from vertices and ray origins
before the conversion, so float32 resolution is that of the mesh's own extent:
for a 300 mm head about 2e-5 mm. Which triangle is hit is decided in float32
(a ray passing within ~1e-5 mm of an edge may be given to the neighbouring
triangle); the distance ``t`` and the barycentrics of that triangle are then
recomputed in float64 (Moller-Trumbore on the hit triangle,
:func:`~faceskin.geometry.camera_rays.refine_hit`), so hit points lie on the
hit triangle's plane to ~1e-9 mm.

Epsilons
--------
Every query traces from ``tnear = 0``, so secondary rays that start on the
surface are moved off it: :meth:`occluded` moves each origin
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

from faceskin.errors import GeometryError, InputError
from faceskin.geometry import embree
from faceskin.geometry.camera_rays import refine_hit, sample_direction, sample_positions, sample_ray_matrix
from faceskin.geometry.rasterize import CameraRaster, camera_raster, raster_faces
from faceskin.geometry.topology import mesh_normals
from faceskin.model.calibration import Camera
from faceskin.model.checks import broadcast
from faceskin.model.mesh import TriMesh

__all__ = ["DEFAULT_EPSILON_MM", "RayCaster", "RayHits", "interpolate"]

DEFAULT_EPSILON_MM = 1e-2
"""Default offset (mm) of secondary-ray origins off the surface."""

_CHUNK = 1 << 16  # rays per kernel call (one task of the thread pool)
_FAR = 1e37  # Embree's "infinite" tfar (float32)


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

    Attributes
    ----------
    scene : faceskin.geometry.embree.EmbreeScene
        The committed Embree scene (vertices ``mesh.vertices - shift`` in
        float32), for numba kernels that trace rays themselves (the
        renderer); built on first use (a rasterised camera view needs none).
    vertex_normals : (V, 3) float64 ndarray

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
        face_normals, smooth = mesh_normals(mesh)
        if vertex_normals is None:
            vertex_normals = smooth
        vertex_normals = np.asarray(vertex_normals, dtype=np.float64)
        if vertex_normals.shape != mesh.vertices.shape:
            raise InputError(f"vertex_normals must have shape {mesh.vertices.shape}, got {vertex_normals.shape}")
        self.vertex_normals = vertex_normals
        self.n_threads = (os.cpu_count() or 1) if n_threads is None else max(1, int(n_threads))
        lo, hi = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
        self._shift = 0.5 * (lo + hi)  # float64 centre: float32 only sees the mesh's extent
        self._robust = bool(robust)
        self._scene = None  # built on first use (camera_faces needs none)
        self._tri = np.ascontiguousarray(mesh.vertices[mesh.faces])  # (F, 3, 3) float64 for refinement
        self.face_normals = face_normals  # (F, 3) unit geometric normals

    @property
    def scene(self) -> embree.EmbreeScene:
        """The committed Embree scene (vertices ``mesh.vertices - shift`` in float32), built on first use."""
        if self._scene is None:
            self._scene = embree.EmbreeScene(self.mesh.vertices - self._shift, self.mesh.faces, robust=self._robust)
        return self._scene

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) float64 mm: the vertices of every triangle (``mesh.vertices[mesh.faces]``), for float64 hits."""
        return self._tri

    @property
    def shift(self) -> np.ndarray:
        """(3,) float64 mm: the centre subtracted from vertices and ray origins before the float32 scene."""
        return self._shift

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
        gn[ok] = self.face_normals[face[ok]]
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
        p, n, e = broadcast(points=p, normals=n, eye_positions=e)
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

    def camera_faces(self, camera: Camera, *, samples_per_side: int = 1) -> np.ndarray:
        """Triangle seen through every pixel sample of a pinhole camera.

        Sample ``(kx, ky)`` of pixel ``(col, row)`` lies at
        ``(col + (kx + 0.5) / m, row + (ky + 0.5) / m)`` (``m = samples_per_side``;
        :func:`~faceskin.geometry.camera_rays.sample_positions`); its ray leaves
        the camera centre along :func:`~faceskin.geometry.camera_rays.sample_direction`.
        The first triangle on each ray is found by z-buffer rasterisation in
        float64: the ray hits a triangle exactly when the sample lies in the
        triangle's projection, and the nearest one has the largest
        ``1 / depth`` (perspective-correct interpolation). An edge shared by two
        triangles is evaluated once in a canonical vertex order, so a sample on
        it belongs to exactly one of them (watertight;
        :mod:`faceskin.geometry.rasterize`). Where a triangle crosses the
        camera's plane the samples are ray cast instead. The result equals
        per-sample ray casting up to ties (a sample within ~1e-12 pixel of an
        edge, or two triangles at the same depth).

        Parameters
        ----------
        camera : Camera
        samples_per_side : int, keyword-only
            ``m``: an ``m x m`` grid of samples per pixel (default 1: the pixel centre).

        Returns
        -------
        (H * W * m * m,) int32 ndarray
            Face index per sample, ``-1`` where the ray misses; ordered by pixel
            (row-major), then ``ky``, then ``kx``.
        """
        if not isinstance(camera, Camera):
            raise InputError(f"camera_faces needs a Camera, got {type(camera).__name__}")
        m = int(samples_per_side)
        if m < 1:
            raise InputError(f"samples_per_side must be >= 1, got {samples_per_side}")
        w, h = camera.width, camera.height
        if w < 1 or h < 1:
            raise InputError(f"camera '{camera.name}' has no pixels ({w} x {h})")
        raster = self.camera_raster(camera, samples_per_side=m)
        if raster is None:  # a triangle crosses the camera plane: its projection is unbounded, cast rays
            out = np.empty(w * h * m * m, dtype=np.int32)
            mat = sample_ray_matrix(camera)
            center = camera.center - self._shift
            fns, sc = self.scene.functions, self.scene.handle
            sxs, sys_ = sample_positions(w, m), sample_positions(h, m)
            self._map(lambda s: _camera_cast_kernel(fns, sc, center, mat, sxs, sys_, w, m, out, s.start, s.stop),
                      out.shape[0])
            return out
        return raster_faces(raster, n_threads=self.n_threads)

    def camera_raster(self, camera: Camera, *, samples_per_side: int = 1) -> CameraRaster | None:
        """The set-up of :meth:`camera_faces`'s rasteriser (:func:`faceskin.geometry.rasterize.camera_raster`).

        Returns None where a triangle crosses the camera's plane (then the
        samples must be ray cast). A kernel rasterises band ``b`` (pixel rows
        ``b * BAND .. (b + 1) * BAND - 1``) into its own buffers with
        :func:`~faceskin.geometry.rasterize.raster_band`.
        """
        return camera_raster(self.mesh.vertices, self.mesh.faces, camera, samples_per_side=samples_per_side)

    # ------------------------------------------------------------------ private
    def _rays(self, origins, directions) -> tuple[np.ndarray, np.ndarray]:
        o = _as_points(origins, "origins")
        d = _as_points(directions, "directions")
        o, d = broadcast(origins=o, directions=d)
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
        fns, sc = self.scene.functions, self.scene.handle
        if n:
            self._map(lambda s: _intersect_kernel(fns, sc, o, d, tmax, self._shift, self._tri, face, t, bary,
                                                  s.start, s.stop), n)
        return t, face, bary

    def _occluded(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray) -> np.ndarray:
        n = o.shape[0]
        out = np.zeros(n, dtype=bool)
        fns, sc = self.scene.functions, self.scene.handle
        if n:
            self._map(lambda s: _occluded_kernel(fns, sc, o, d, tmax, self._shift, out, s.start, s.stop), n)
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
def _intersect_kernel(fns, scene, o, d, tmax, shift, tri, face, t, bary, start, stop):  # pragma: no cover
    """Embree first hit of rays ``start .. stop - 1`` (float32, centred), then the float64 refinement."""
    n_faces = tri.shape[0]
    f32, u32, addr, _, _ = embree.workspace()
    for i in range(start, stop):
        far = np.float32(min(tmax[i], _FAR))
        prim, th, uh, vh = embree.intersect1(
            fns, scene, f32, u32, addr, np.float32(o[i, 0] - shift[0]), np.float32(o[i, 1] - shift[1]),
            np.float32(o[i, 2] - shift[2]), np.float32(d[i, 0]), np.float32(d[i, 1]), np.float32(d[i, 2]), far)
        if prim < 0 or prim >= n_faces:
            continue
        face[i] = prim
        ok, tt, u, v = refine_hit(tri, prim, o[i, 0], o[i, 1], o[i, 2], d[i, 0], d[i, 1], d[i, 2])
        if ok:
            t[i], bary[i, 0], bary[i, 1] = tt, u, v
        else:  # degenerate in float64: keep Embree's float32 answer
            t[i], bary[i, 0], bary[i, 1] = th, uh, vh


@numba.njit(cache=True, nogil=True)
def _occluded_kernel(fns, scene, o, d, tmax, shift, out, start, stop):  # pragma: no cover
    """Embree any-hit of the segments ``[0, tmax]`` of rays ``start .. stop - 1`` (none where ``tmax <= 0``)."""
    f32, u32, addr, _, _ = embree.workspace()
    for i in range(start, stop):
        if not tmax[i] > 0.0:
            continue
        far = np.float32(min(tmax[i], _FAR))
        out[i] = embree.occluded1(
            fns, scene, f32, u32, addr, np.float32(o[i, 0] - shift[0]), np.float32(o[i, 1] - shift[1]),
            np.float32(o[i, 2] - shift[2]), np.float32(d[i, 0]), np.float32(d[i, 1]), np.float32(d[i, 2]), far)


@numba.njit(cache=True, nogil=True)
def _camera_cast_kernel(fns, scene, center, mat, sxs, sys_, width, m, out, start, stop):  # pragma: no cover
    """Ray-cast fallback of :meth:`RayCaster.camera_faces` for samples ``start .. stop - 1``."""
    spp = m * m
    f32, u32, addr, _, _ = embree.workspace()
    ox, oy, oz = np.float32(center[0]), np.float32(center[1]), np.float32(center[2])
    for i in range(start, stop):
        pixel = i // spp
        s = i - pixel * spp
        row = pixel // width
        col = pixel - row * width
        ky = s // m
        dx, dy, dz = sample_direction(mat, sxs[col * m + s - ky * m], sys_[row * m + ky])
        prim, _, _, _ = embree.intersect1(fns, scene, f32, u32, addr, ox, oy, oz, np.float32(dx), np.float32(dy),
                                          np.float32(dz), np.float32(_FAR))
        out[i] = prim
