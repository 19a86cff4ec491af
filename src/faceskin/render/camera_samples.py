"""Shading inputs at the first hit of a camera's pixel-sample rays: the renderer's per-sample numba kernels.

For each camera sample that sees a triangle (its face from the z-buffer,
:meth:`~faceskin.geometry.raycast.RayCaster.camera_faces`), :func:`hit_samples`
computes what the shading needs: the ray
(:func:`~faceskin.geometry.camera_rays.sample_direction`), the hit in float64
(Moller-Trumbore from the camera centre,
:func:`~faceskin.geometry.camera_rays.hit_from_constants`), the position, the
triangle normal turned towards the camera, the shading normal from the normal
map, the Fresnel transmittance ``Ft(eta, n . wo)`` towards the camera, the
albedo ``Rd`` and, for the surface term, the coefficient weights, the local
frame and ``wo`` in it.

The same per-sample functions serve the View path (:func:`view_kernel`, called
by :meth:`faceskin.render.renderer.Renderer.view`) and the fused
direct-lighting render (:func:`faceskin.render.direct_lighting.direct_image_kernel`):
same arithmetic in the same order, so the two paths give the same images bit
for bit.
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.geometry.camera_rays import hit_from_constants, sample_direction
from faceskin.model.fresnel import fr_dielectric_scalar
from faceskin.render.mipmap import mip_channel, mip_lookup_corners, uv_footprint

__all__ = ["CHUNK", "hit_samples", "view_kernel"]

CHUNK = 2048
"""Samples per parallel task of the renderer's per-sample kernels (this module, direct lighting, splatting)."""
_SAFE_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}  # no nnan / ninf: NaN tests stay exact


@numba.njit(cache=True, nogil=True)
def hit_samples(n, fids, pxs, pys, center, mat, hit_consts, faces, vnormals, uvs, fnormals, normal_map, normal_levels,
                albedo, albedo_levels, wmap, wmap_levels, eta, step, full, position, normal, gnormal, uv, wo, ft_o, rd,
                weights, frame, wo_local, ok, footprint):
    """Everything the shading needs at the first hit of ``n`` camera samples, sample ``j`` into slot ``j``.

    Per sample (its triangle ``fids[j]``, pixel position ``(pxs[j], pys[j])``):
    the ray (:func:`~faceskin.geometry.camera_rays.sample_direction`);
    ``t`` and the barycentrics in float64 (Moller-Trumbore from the camera
    centre, :func:`~faceskin.geometry.camera_rays.hit_from_constants`); position
    ``o + t d``; the triangle normal turned towards the camera; the shading
    normal from the normal map, or the interpolated vertex normal where the
    map is empty (zero) or faces away from the triangle; ``Ft(eta, n . wo)``;
    the albedo ``Rd`` clipped to [0, 0.999]; with ``full`` also ``wo``, the uv,
    the surface coefficients, the local frame (Duff et al. 2017) and ``wo`` in
    it. ``ok[j]`` is False (nothing else written) where the ray misses the
    triangle's plane. Every map is a mip chain (:mod:`faceskin.render.mipmap`:
    the atlas and its levels) looked up trilinearly at the sample's uv
    footprint ``footprint[j]`` (:func:`~faceskin.render.mipmap.uv_footprint`,
    ray differentials ``step`` pixels apart, the sample spacing); a texel wider
    than the footprint is level 0's bilinear lookup. One call per batch: the
    per-sample work takes no array arguments (numba reference-counts those on
    every call). ``uv`` and ``wo`` must hold ``n`` rows even without ``full``
    (scratch). The work runs in passes (:func:`_hit_geometry`, the footprints,
    :func:`_hit_maps`, then the ``full`` extras): short loops with few live
    values (measured 3 % faster than one loop doing everything; LLVM does not
    vectorise these gathers either way).
    """
    bary = np.empty((n, 2))
    _hit_geometry(n, fids, pxs, pys, center, mat, hit_consts, faces, uvs, fnormals, position, gnormal, uv, wo, bary,
                  ok)
    for j in range(n):
        footprint[j] = uv_footprint(hit_consts, fids[j], faces, uvs, mat, pxs[j], pys[j], step)
    _hit_maps(n, fids, faces, vnormals, uv, bary, gnormal, wo, normal_map, normal_levels, albedo, albedo_levels,
              footprint, eta, normal, ft_o, rd)
    if full:
        for j in range(n):
            if not ok[j]:
                continue
            a, b, t = mip_lookup_corners(wmap_levels, footprint[j], uv[j, 0], uv[j, 1])
            for k in range(wmap.shape[2]):
                weights[j, k] = np.float32(mip_channel(wmap, a, b, t, k))
            # local frame (t, s, n), Duff et al. 2017, as faceskin.model.skin.local_frame
            nx, ny, nz = normal[j, 0], normal[j, 1], normal[j, 2]
            wx, wy, wz = wo[j, 0], wo[j, 1], wo[j, 2]
            sign = 1.0 if nz >= 0.0 else -1.0
            a = -1.0 / (sign + nz)
            b = nx * ny * a
            frame[j, 0, 0], frame[j, 0, 1], frame[j, 0, 2] = 1.0 + sign * nx * nx * a, sign * b, -sign * nx
            frame[j, 1, 0], frame[j, 1, 1], frame[j, 1, 2] = b, sign + ny * ny * a, -ny
            frame[j, 2, 0], frame[j, 2, 1], frame[j, 2, 2] = nx, ny, nz
            for r in range(3):
                wo_local[j, r] = frame[j, r, 0] * wx + frame[j, r, 1] * wy + frame[j, r, 2] * wz


@numba.njit(cache=True, nogil=True, fastmath=_SAFE_FASTMATH)
def _hit_geometry(n, fids, pxs, pys, center, mat, hit_consts, faces, uvs, fnormals, position, gnormal, uv, wo, bary,
                  ok):
    """Pass 1 of :func:`hit_samples`: ray, hit, position, facing triangle normal, uv, ``wo``, barycentrics.

    Branch-free (a sample whose ray misses its triangle's plane gets
    ``ok = False`` and harmless finite uvs / barycentrics).
    """
    ox, oy, oz = center[0], center[1], center[2]
    for j in range(n):
        f = fids[j]
        dx, dy, dz = sample_direction(mat, pxs[j], pys[j])
        hit, t, bu, bv = hit_from_constants(hit_consts, f, dx, dy, dz)
        ok[j] = hit
        bu = bu if hit else 0.0
        bv = bv if hit else 0.0
        bw = 1.0 - bu - bv
        position[j, 0] = ox + t * dx
        position[j, 1] = oy + t * dy
        position[j, 2] = oz + t * dz
        gx, gy, gz = fnormals[f, 0], fnormals[f, 1], fnormals[f, 2]
        flip = -1.0 if gx * dx + gy * dy + gz * dz > 0.0 else 1.0  # facing wo = -d
        gnormal[j, 0], gnormal[j, 1], gnormal[j, 2] = flip * gx, flip * gy, flip * gz
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        uv[j, 0] = bw * uvs[i0, 0] + bu * uvs[i1, 0] + bv * uvs[i2, 0]
        uv[j, 1] = bw * uvs[i0, 1] + bu * uvs[i1, 1] + bv * uvs[i2, 1]
        wo[j, 0], wo[j, 1], wo[j, 2] = -dx, -dy, -dz
        bary[j, 0], bary[j, 1] = bu, bv


@numba.njit(cache=True, nogil=True, fastmath=_SAFE_FASTMATH)
def _hit_maps(n, fids, faces, vnormals, uv, bary, gnormal, wo, normal_map, normal_levels, albedo, albedo_levels,
              footprint, eta, normal, ft_o, rd):
    """Pass 2 of :func:`hit_samples`: shading normal (the filtered map, renormalised), ``Ft(eta, n . wo)``, albedo."""
    same_grid = albedo_levels[0, 2] == normal_levels[0, 2]
    for j in range(n):
        f = fids[j]
        tu, tv = uv[j, 0], uv[j, 1]
        gx, gy, gz = gnormal[j, 0], gnormal[j, 1], gnormal[j, 2]
        # shading normal: the normal map where it holds a normal facing the triangle's side
        a, b, t = mip_lookup_corners(normal_levels, footprint[j], tu, tv)
        nx = mip_channel(normal_map, a, b, t, 0)
        ny = mip_channel(normal_map, a, b, t, 1)
        nz = mip_channel(normal_map, a, b, t, 2)
        length = np.sqrt(nx * nx + ny * ny + nz * nz)
        inv = 1.0 / length if length > 0.0 else 1.0
        nx, ny, nz = nx * inv, ny * inv, nz * inv
        if not (np.isfinite(nx) and np.isfinite(ny) and np.isfinite(nz) and nx * gx + ny * gy + nz * gz > 0.0):
            # the mesh's smooth normal: barycentric interpolation of the vertex normals
            bu, bv = bary[j, 0], bary[j, 1]
            bw = 1.0 - bu - bv
            i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
            vx = bw * vnormals[i0, 0] + bu * vnormals[i1, 0] + bv * vnormals[i2, 0]
            vy = bw * vnormals[i0, 1] + bu * vnormals[i1, 1] + bv * vnormals[i2, 1]
            vz = bw * vnormals[i0, 2] + bu * vnormals[i1, 2] + bv * vnormals[i2, 2]
            vlen = np.sqrt(vx * vx + vy * vy + vz * vz)
            vinv = 1.0 / vlen if vlen > 0.0 else np.nan  # degenerate vertex normals: NaN, as numpy gives
            nx, ny, nz = vx * vinv, vy * vinv, vz * vinv
        normal[j, 0], normal[j, 1], normal[j, 2] = nx, ny, nz
        ft_o[j] = 1.0 - fr_dielectric_scalar(nx * wo[j, 0] + ny * wo[j, 1] + nz * wo[j, 2], eta)  # cosine clipped
        if not same_grid:
            a, b, t = mip_lookup_corners(albedo_levels, footprint[j], tu, tv)
        for k in range(3):
            rd[j, k] = min(max(mip_channel(albedo, a, b, t, k), 0.0), 0.999)


@numba.njit(cache=True, parallel=True)
def view_kernel(samples, face, width, m, sxs, sys_, center, mat, hit_consts, faces, vnormals, uvs, fnormals,
                normal_map, normal_levels, albedo, albedo_levels, wmap, wmap_levels, eta, position, normal, gnormal, uv,
                wo, ft_o, rd, weights, frame, wo_local, ok, footprint):
    """:func:`hit_samples` of every camera sample that sees a triangle, by chunks.

    ``samples``: flat sample indices ``(row * width + col) * m^2 + ky * m + kx``;
    ``sxs``, ``sys_``: :func:`~faceskin.geometry.camera_rays.sample_positions`.
    """
    spp = m * m
    n = samples.shape[0]
    for c in numba.prange((n + CHUNK - 1) // CHUNK):
        lo, hi = c * CHUNK, min(n, (c + 1) * CHUNK)
        fids = np.empty(hi - lo, dtype=np.int64)
        pxs = np.empty(hi - lo)
        pys = np.empty(hi - lo)
        for j in range(lo, hi):
            s_idx = samples[j]
            pixel = s_idx // spp
            sub = s_idx - pixel * spp
            row = pixel // width
            ky = sub // m
            fids[j - lo] = face[s_idx]
            pxs[j - lo] = sxs[(pixel - row * width) * m + sub - ky * m]
            pys[j - lo] = sys_[row * m + ky]
        hit_samples(hi - lo, fids, pxs, pys, center, mat, hit_consts, faces, vnormals, uvs, fnormals, normal_map,
                    normal_levels, albedo, albedo_levels, wmap, wmap_levels, eta, 1.0 / m, True, position[lo:hi],
                    normal[lo:hi], gnormal[lo:hi], uv[lo:hi], wo[lo:hi], ft_o[lo:hi], rd[lo:hi], weights[lo:hi],
                    frame[lo:hi], wo_local[lo:hi], ok[lo:hi], footprint[lo:hi])
