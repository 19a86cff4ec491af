"""Mip-mapped map lookups: a prefiltered chain per map, a level of detail per camera sample, trilinear filtering.

A map of ``n x n`` texels seen by a camera sample whose footprint spans
``rho`` texels (``rho > 1``: texels smaller than the sample spacing) is point
sampled by a plain bilinear lookup: detail finer than the pixels (pores, fine
wrinkles) aliases into noise and moire. As pbrt (Pharr, Jakob & Humphreys,
*Physically Based Rendering*, "Image Texture" / "MIPMap") and OpenGL's
trilinear filtering do it, the renderer looks up a prefiltered copy instead:

* the chain (Williams 1983): level 0 is the map, level ``l + 1`` the area mean
  (box prefilter) of level ``l`` on ``ceil(n_l / 2)`` texels a side, down to
  1 x 1 (:func:`build_mipmap`; exact 2 x 2 means for power-of-two sizes, area
  weights of the overlapping texels otherwise); all levels in one atlas
  (level 0 at the origin, the others stacked in a column to its right), so that
  a level's bilinear lookup is :func:`~faceskin.model.texture.bilinear_weights`
  on the level shifted to its place in the atlas;
* the footprint (:func:`uv_footprint`): pbrt's ray differentials on the hit's
  tangent plane: the rays through the neighbouring samples ``(px + s, py)`` and
  ``(px, py + s)`` (``s = 1 / sqrt(spp)`` pixels, the sample spacing) meet the
  triangle's plane at uv ``uv + du_x``, ``uv + du_y`` (the triangle's
  parametrisation extrapolated); ``rho_uv`` is the minor semi-axis of the
  footprint ellipse, the smaller singular value of the Jacobian
  ``[du_x du_y]`` (the maps are square). The major axis (OpenGL's isotropic
  ``max(|du_x|, |du_y|)``, pbrt's trilinear width) blurs a sample at a grazing
  silhouette over a square of the map as long as the ellipse: a coarse level's
  mean normal, drawn as a dark or bright pixel (measured: up to 58 % of the
  image's maximum on magnified maps, ``benchmarks/README.md``); the minor axis
  under-filters along the major one instead (no probes along it, as
  anisotropic filtering would take);
* the level of detail ``lambda = log2(rho_uv n) + LOD_BIAS`` (:func:`mip_level`);
  ``lambda <= 0`` (a texel at least as wide as the footprint, the
  magnified case) is level 0 alone -- the bilinear lookup of the map itself,
  the same arithmetic as without the chain; otherwise the bilinear lookups of
  levels ``floor(lambda)`` and ``floor(lambda) + 1`` blended linearly
  (trilinear), clamped at the 1 x 1 level.

A normal map's filtered value is not unit; its caller renormalises it (a
shorter mean normal is the Toksvig cue of a rough patch, left unused here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.camera_rays import plane_barycentrics
from faceskin.model.texture import bilinear_channel, bilinear_weights

__all__ = ["LOD_BIAS", "MipMap", "build_mipmap", "mip_channel", "mip_corners", "mip_level", "mip_lookup_corners",
           "uv_footprint"]

LOD_BIAS = 0.0
"""Added to ``log2(rho)``: 0 takes the level whose texel is as wide as the footprint's minor axis. Against a
box-filtered (8 x 8 supersampled) picture 0 measured best of -1, -0.5, 0, 0.5 (``benchmarks/README.md``,
"Mip-mapped maps"). The kernels inline it at compile time: after changing it (or anything inlined from
this module) delete the numba caches of ``faceskin/render`` (``__pycache__/*.nbi``, ``*.nbc``): numba
keys a cached kernel on its own file's contents only."""


@dataclass(eq=False)
class MipMap:
    """A map's mip chain in one atlas.

    Attributes
    ----------
    atlas : (H, W, C) ndarray, float32 (float64 for a float64 map)
        ``atlas[:n, :n]`` is the map itself.
    levels : (L, 3) int64 ndarray
        ``(row, col, size)`` of each level in the atlas, level 0 first.
    squeeze : bool
        The map was (n, n): :meth:`lookup` returns (N,).
    """

    atlas: np.ndarray
    levels: np.ndarray
    squeeze: bool = False

    @property
    def size(self) -> int:
        """Texels a side of level 0."""
        return int(self.levels[0, 2])

    def lookup(self, uv: np.ndarray, footprint: np.ndarray) -> np.ndarray:
        """Trilinear lookup at ``uv`` (N, 2) with uv footprints ``footprint`` (N,); (N, C) or (N,) float64.

        A zero footprint is the bilinear lookup of level 0
        (:func:`~faceskin.model.texture.sample_bilinear`'s values); NaN uvs give NaN.
        """
        uv = np.ascontiguousarray(np.asarray(uv, dtype=np.float64).reshape(-1, 2))
        footprint = np.ascontiguousarray(np.asarray(footprint, dtype=np.float64).reshape(-1))
        if footprint.shape[0] != uv.shape[0]:
            raise InputError(f"{uv.shape[0]} uvs but {footprint.shape[0]} footprints")
        out = np.empty((uv.shape[0], self.atlas.shape[2]))
        _lookup_kernel(self.atlas, self.levels, uv, footprint, out)
        return out[:, 0] if self.squeeze else out


def build_mipmap(texture: np.ndarray, *, levels: int | None = None) -> MipMap:
    """The mip chain of a square (n, n) or (n, n, C) map (box prefilter), in the kernels' dtype.

    float64 stays float64, anything else becomes float32 (the dtypes
    :func:`~faceskin.model.texture.sample_bilinear` reads maps in). ``levels``:
    at most this many (1: the map alone, every lookup bilinear on it; None: down to 1 x 1).
    """
    tex = np.asarray(texture)
    squeeze = tex.ndim == 2
    if squeeze:
        tex = tex[..., None]
    if tex.ndim != 3 or tex.shape[0] != tex.shape[1] or tex.shape[0] < 1:
        raise InputError(f"a mip-mapped map must be square (n, n) or (n, n, C), got {np.shape(texture)}")
    n = tex.shape[0]
    sizes = [n]
    while sizes[-1] > 1 and (levels is None or len(sizes) < levels):
        sizes.append((sizes[-1] + 1) // 2)
    places = np.zeros((len(sizes), 3), dtype=np.int64)
    places[0] = (0, 0, n)
    row = 0
    for i, s in enumerate(sizes[1:], start=1):  # levels 1, 2, ... stacked in a column right of level 0
        places[i] = (row, n, s)
        row += s
    width = n + (sizes[1] if len(sizes) > 1 else 0)
    dtype = np.float64 if tex.dtype == np.float64 else np.float32
    atlas = np.zeros((max(n, row), width, tex.shape[2]), dtype=dtype)
    atlas[:n, :n] = tex
    for i in range(1, len(sizes)):
        _downsample(atlas, places[i - 1], places[i])
    return MipMap(atlas=atlas, levels=places, squeeze=squeeze)


def _box_weights(n: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(m, 3) first-texel indices and weights of the area mean of ``n`` texels onto ``m`` (each spans ``n/m``)."""
    idx = np.zeros((m, 3), dtype=np.int64)
    wgt = np.zeros((m, 3))
    s = n / m
    for i in range(m):
        a, b = i * s, (i + 1) * s
        j0 = int(np.floor(a))
        for k in range(3):
            j = min(j0 + k, n - 1)
            idx[i, k] = j
            wgt[i, k] = max(0.0, min(b, j0 + k + 1) - max(a, j0 + k)) / s
    return idx, wgt


def _downsample(atlas: np.ndarray, src: np.ndarray, dst: np.ndarray) -> None:
    idx, wgt = _box_weights(int(src[2]), int(dst[2]))
    _downsample_kernel(atlas, src[0], src[1], src[2], dst[0], dst[1], dst[2], idx, wgt)


@numba.njit(cache=True, nogil=True)
def _downsample_kernel(atlas, r0, c0, n, r1, c1, m, idx, wgt):
    """Level ``(r1, c1, m)`` of the atlas as the area mean of level ``(r0, c0, n)``: 3 x 3 taps, float64 sums."""
    for i in range(m):
        for x in range(m):
            for c in range(atlas.shape[2]):
                acc = 0.0
                for ky in range(3):
                    row = 0.0
                    for kx in range(3):
                        row += wgt[x, kx] * atlas[r0 + idx[i, ky], c0 + idx[x, kx], c]
                    acc += wgt[i, ky] * row
                atlas[r1 + i, c1 + x, c] = acc


@numba.njit(cache=True, nogil=True, inline="always")
def uv_footprint(consts, f, faces, uvs, mat, px, py, step):
    """``rho_uv``: the minor semi-axis of the uv footprint of the sample at ``(px, py)`` on triangle ``f``.

    The rays through ``(px + step, py)`` and ``(px, py + step)`` meet ``f``'s
    plane at barycentrics :func:`~faceskin.geometry.camera_rays.plane_barycentrics`
    (unclamped); their uv differences to the sample's own are
    ``du = (u' - u)(uv1 - uv0) + (v' - v)(uv2 - uv0)``; ``rho_uv`` is the
    smaller singular value of ``J = [du_x du_y]``,
    ``|det J| / sigma_max``, ``sigma_max^2 = (|J|_F^2 + sqrt(|J|_F^4 - 4 det^2)) / 2``.
    0 (level 0, as pbrt where a differential misses the plane) when a ray is
    parallel to the plane or meets it behind the camera.
    """
    dx = mat[0, 0] * px + mat[0, 1] * py + mat[0, 2]
    dy = mat[1, 0] * px + mat[1, 1] * py + mat[1, 2]
    dz = mat[2, 0] * px + mat[2, 1] * py + mat[2, 2]
    det = dx * consts[f, 0] + dy * consts[f, 1] + dz * consts[f, 2]
    ddx = step * (mat[0, 0] * consts[f, 0] + mat[1, 0] * consts[f, 1] + mat[2, 0] * consts[f, 2])
    ddy = step * (mat[0, 1] * consts[f, 0] + mat[1, 1] * consts[f, 1] + mat[2, 1] * consts[f, 2])
    if not (det * (det + ddx) > 0.0 and det * (det + ddy) > 0.0):
        return 0.0
    u, v = plane_barycentrics(consts, f, dx, dy, dz, 1.0 / det)
    ux, vx = plane_barycentrics(consts, f, dx + step * mat[0, 0], dy + step * mat[1, 0], dz + step * mat[2, 0],
                                1.0 / (det + ddx))
    uy, vy = plane_barycentrics(consts, f, dx + step * mat[0, 1], dy + step * mat[1, 1], dz + step * mat[2, 1],
                                1.0 / (det + ddy))
    i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
    e1u, e1v = uvs[i1, 0] - uvs[i0, 0], uvs[i1, 1] - uvs[i0, 1]
    e2u, e2v = uvs[i2, 0] - uvs[i0, 0], uvs[i2, 1] - uvs[i0, 1]
    xu = (ux - u) * e1u + (vx - v) * e2u
    xv = (ux - u) * e1v + (vx - v) * e2v
    yu = (uy - u) * e1u + (vy - v) * e2u
    yv = (uy - u) * e1v + (vy - v) * e2v
    # the footprint ellipse's semi-axes: the singular values of the uv Jacobian [[xu, yu], [xv, yv]]
    frob = xu * xu + xv * xv + yu * yu + yv * yv
    det = abs(xu * yv - xv * yu)
    major = np.sqrt(0.5 * (frob + np.sqrt(max(frob * frob - 4.0 * det * det, 0.0))))
    minor = det / major if major > 0.0 else 0.0
    return minor if np.isfinite(minor) else 0.0


@numba.njit(cache=True, nogil=True, inline="always")
def mip_level(levels, footprint):
    """``(l0, t)``: the finer level and the coarser one's blend weight at a uv footprint (``t = 0``: ``l0`` alone).

    ``lambda = log2(footprint n) + LOD_BIAS``; ``lambda <= 0`` (or a zero /
    NaN footprint) gives ``(0, 0)``; beyond the last level, ``(L - 1, 0)``.
    """
    lam = np.log2(footprint * levels[0, 2]) + LOD_BIAS if footprint > 0.0 else 0.0
    if not lam > 0.0:
        return 0, 0.0
    top = levels.shape[0] - 1
    if lam >= top:
        return top, 0.0
    l0 = int(lam)
    return l0, lam - l0


@numba.njit(cache=True, nogil=True, inline="always")
def mip_corners(levels, l, u, v):
    """:func:`~faceskin.model.texture.bilinear_weights` of level ``l`` at ``(u, v)``, in atlas texels."""
    r, c, s = levels[l, 0], levels[l, 1], levels[l, 2]
    x0, x1, y0, y1, fx, fy = bilinear_weights(s, s, u, v)
    return x0 + c, x1 + c, y0 + r, y1 + r, fx, fy


@numba.njit(cache=True, nogil=True, inline="always")
def mip_channel(atlas, a, b, t, k):
    """Channel ``k`` of the trilinear lookup: level corners ``a`` (:func:`mip_corners`), blended with ``b`` by ``t``.

    ``t = 0`` is the bilinear lookup at ``a`` alone (``b`` unread).
    """
    value = bilinear_channel(atlas, a[0], a[1], a[2], a[3], a[4], a[5], k)
    if t > 0.0:
        value = (1.0 - t) * value + t * bilinear_channel(atlas, b[0], b[1], b[2], b[3], b[4], b[5], k)
    return value


@numba.njit(cache=True, nogil=True, inline="always")
def mip_lookup_corners(levels, footprint, u, v):
    """``(a, b, t)`` for :func:`mip_channel` at ``(u, v)`` and a uv footprint."""
    l0, t = mip_level(levels, footprint)
    a = mip_corners(levels, l0, u, v)
    b = mip_corners(levels, l0 + 1, u, v) if t > 0.0 else a
    return a, b, t


@numba.njit(cache=True)
def _lookup_kernel(atlas, levels, uv, footprint, out):
    n = levels[0, 2]
    for i in range(uv.shape[0]):
        if not (np.isfinite(uv[i, 0] * n - 0.5) and np.isfinite(uv[i, 1] * n - 0.5)):
            for k in range(atlas.shape[2]):
                out[i, k] = np.nan
            continue
        a, b, t = mip_lookup_corners(levels, footprint[i], uv[i, 0], uv[i, 1])
        for k in range(atlas.shape[2]):
            out[i, k] = mip_channel(atlas, a, b, t, k)
