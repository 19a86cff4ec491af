"""Rays of a pinhole camera's pixel samples and their exact (float64) triangle hits.

Sample ``(kx, ky)`` of pixel ``(col, row)`` lies at pixel position
``(col + (kx + 0.5) / m, row + (ky + 0.5) / m)`` for ``m x m`` stratified
samples per pixel (:func:`sample_positions`); its ray leaves the camera centre
along ``normalize(R^T K^-1 (x, y, 1))`` (:func:`sample_ray_matrix`,
:func:`sample_direction`). Every consumer (the ray caster's fallback, the
z-buffer rasteriser in :mod:`faceskin.geometry.rasterize`, the renderer's
per-sample kernels) takes its samples and rays from here, so the rasterised
and the ray-cast answers are about the same rays.

The hit of a ray on a known triangle is the Moller-Trumbore 1997 solution in
float64 (:func:`refine_hit`; the ray caster's refinement of Embree's float32
hits). For many rays from one origin (a camera centre) the terms that depend
only on the triangle and the origin are computed once per triangle
(:func:`fixed_origin_constants`), leaving three dot products and one division
per ray (:func:`hit_from_constants`).
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.model.calibration import Camera

__all__ = ["fixed_origin_constants", "hit_from_constants", "plane_barycentrics", "refine_hit", "sample_direction",
           "sample_positions", "sample_ray_matrix"]


def sample_positions(n_pixels: int, m: int) -> np.ndarray:
    """(n_pixels * m,) pixel coordinates ``col + (k + 0.5) / m`` of ``m`` stratified samples per pixel, in order.

    Along x, sample ``k`` of column ``col`` is entry ``col * m + k``; the same
    table serves y. Every kernel takes its sample positions from here.
    """
    i = np.arange(int(n_pixels) * int(m))
    return i // int(m) + (i % int(m) + 0.5) / int(m)


def sample_ray_matrix(camera: Camera) -> np.ndarray:
    """(3, 3) ``R^T K^-1``: maps a homogeneous pixel position ``(x, y, 1)`` to a world-space ray direction."""
    return np.ascontiguousarray(camera.R.T @ np.linalg.inv(camera.K))


@numba.njit(cache=True, nogil=True, inline="always")
def sample_direction(mat, px, py):
    """Unit world direction through pixel position ``(px, py)`` (``mat`` from :func:`sample_ray_matrix`)."""
    dx = mat[0, 0] * px + mat[0, 1] * py + mat[0, 2]
    dy = mat[1, 0] * px + mat[1, 1] * py + mat[1, 2]
    dz = mat[2, 0] * px + mat[2, 1] * py + mat[2, 2]
    inv = 1.0 / np.sqrt(dx * dx + dy * dy + dz * dz)
    return dx * inv, dy * inv, dz * inv


@numba.njit(cache=True, nogil=True, inline="always")
def refine_hit(tri, f, ox, oy, oz, dx, dy, dz):
    """Moller-Trumbore 1997 in float64 on triangle ``f`` of ``tri`` (F, 3, 3).

    Returns ``(ok, t, u, v)``: ``ok`` False where the ray is parallel to the
    triangle's plane or meets it at ``t <= 0``. A float32 edge decision can
    put the hit a hair outside the triangle: ``(u, v)`` are clamped into it.
    """
    e1x = tri[f, 1, 0] - tri[f, 0, 0]
    e1y = tri[f, 1, 1] - tri[f, 0, 1]
    e1z = tri[f, 1, 2] - tri[f, 0, 2]
    e2x = tri[f, 2, 0] - tri[f, 0, 0]
    e2y = tri[f, 2, 1] - tri[f, 0, 1]
    e2z = tri[f, 2, 2] - tri[f, 0, 2]
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return False, np.inf, np.nan, np.nan
    inv = 1.0 / det
    sx = ox - tri[f, 0, 0]
    sy = oy - tri[f, 0, 1]
    sz = oz - tri[f, 0, 2]
    u = (sx * px + sy * py + sz * pz) * inv
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    v = (dx * qx + dy * qy + dz * qz) * inv
    tt = (e2x * qx + e2y * qy + e2z * qz) * inv
    if not (np.isfinite(tt) and tt > 0.0):
        return False, np.inf, np.nan, np.nan
    u = min(max(u, 0.0), 1.0)
    v = min(max(v, 0.0), 1.0 - u)
    return True, tt, u, v


def fixed_origin_constants(triangles: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Moller-Trumbore terms that depend only on the triangle and a ray origin shared by many rays.

    With ``e1 = p1 - p0``, ``e2 = p2 - p0`` and ``s = o - p0``, Moller &
    Trumbore's ``det = e1 . (d x e2)``, ``u det = s . (d x e2)``,
    ``v det = d . (s x e1)``, ``t det = e2 . (s x e1)`` become, by the
    triple-product identities, ``det = d . (e2 x e1)``, ``u det = d . (e2 x s)``,
    ``v det = d . Q``, ``t det = e2 . Q`` with ``Q = s x e1``: per ray three dot
    products and one division (:func:`hit_from_constants`).

    Parameters
    ----------
    triangles : (F, 3, 3) float64 ndarray, mm
    origin : (3,) array_like, mm

    Returns
    -------
    (F, 10) float64 ndarray
        ``e2 x e1``, ``e2 x s``, ``Q``, ``e2 . Q`` per triangle.
    """
    out = np.empty((triangles.shape[0], 10))
    _fixed_origin_kernel(np.ascontiguousarray(triangles, dtype=np.float64), np.asarray(origin, dtype=np.float64),
                         out)
    return out


@numba.njit(cache=True, nogil=True)
def _fixed_origin_kernel(tri, o, out):  # pragma: no cover - numba kernel
    for f in range(tri.shape[0]):
        e1x, e1y, e1z = tri[f, 1, 0] - tri[f, 0, 0], tri[f, 1, 1] - tri[f, 0, 1], tri[f, 1, 2] - tri[f, 0, 2]
        e2x, e2y, e2z = tri[f, 2, 0] - tri[f, 0, 0], tri[f, 2, 1] - tri[f, 0, 1], tri[f, 2, 2] - tri[f, 0, 2]
        sx, sy, sz = o[0] - tri[f, 0, 0], o[1] - tri[f, 0, 1], o[2] - tri[f, 0, 2]
        out[f, 0], out[f, 1], out[f, 2] = e2y * e1z - e2z * e1y, e2z * e1x - e2x * e1z, e2x * e1y - e2y * e1x
        out[f, 3], out[f, 4], out[f, 5] = e2y * sz - e2z * sy, e2z * sx - e2x * sz, e2x * sy - e2y * sx
        qx, qy, qz = sy * e1z - sz * e1y, sz * e1x - sx * e1z, sx * e1y - sy * e1x
        out[f, 6], out[f, 7], out[f, 8] = qx, qy, qz
        out[f, 9] = e2x * qx + e2y * qy + e2z * qz


@numba.njit(cache=True, nogil=True, inline="always")
def hit_from_constants(consts, f, dx, dy, dz):
    """:func:`refine_hit` for a ray from the origin of :func:`fixed_origin_constants`: ``(ok, t, u, v)``."""
    det = dx * consts[f, 0] + dy * consts[f, 1] + dz * consts[f, 2]
    if det == 0.0:
        return False, np.inf, np.nan, np.nan
    inv = 1.0 / det
    tt = consts[f, 9] * inv
    if not (np.isfinite(tt) and tt > 0.0):
        return False, np.inf, np.nan, np.nan
    u, v = plane_barycentrics(consts, f, dx, dy, dz, inv)
    u = min(max(u, 0.0), 1.0)
    v = min(max(v, 0.0), 1.0 - u)
    return True, tt, u, v


@numba.njit(cache=True, nogil=True, inline="always")
def plane_barycentrics(consts, f, dx, dy, dz, inv):
    """Barycentrics ``(u, v)`` of the ray's meeting with triangle ``f``'s plane, not clamped into the triangle.

    ``u = d . (e2 x s) / det``, ``v = d . Q / det`` (:func:`fixed_origin_constants`),
    ``inv = 1 / det`` with ``det = d . (e2 x e1)``; ``d`` need not be unit (both
    are ratios). Outside the triangle they extrapolate its parametrisation:
    what a ray differential (pbrt's, on the hit's tangent plane) needs.
    """
    u = (dx * consts[f, 3] + dy * consts[f, 4] + dz * consts[f, 5]) * inv
    v = (dx * consts[f, 6] + dy * consts[f, 7] + dz * consts[f, 8]) * inv
    return u, v
