"""Direct lighting of camera samples: shadow rays, the surface term and the BRDF approximation (numba kernels).

Per light sample (a point of intensity ``I`` or a direction of irradiance
``E_perp``) and surface sample, :func:`light_range` finds ``wi``, the distance
``d`` and ``cos_i`` (0 below either horizon or in shadow; Embree shadow
packets of 16 rays) and :func:`shade_range` accumulates (ARCHITECTURE.md
"The model")::

    surface += Fr(eta, cos_i) fs(x, wi, wo) E        the oil layer, the model's BRDF
    brdf    += Ft(eta, cos_i) E / pi                 times Ft(eta, wo) Rd afterwards

with ``E = I cos_i / d^2`` (point) or ``E_perp cos_i`` (direction). The
drivers run them over chunks of :data:`~faceskin.render.camera_samples.CHUNK`
samples: :func:`light_terms_kernel` (the light terms alone, at any points, e.g.
the texture surfels of the subsurface term), :func:`direct_view_kernel` (the
samples of a :class:`~faceskin.render.renderer.View`) and
:func:`direct_image_kernel` (the fused render of the ``"brdf"`` and ``"none"``
modes: rasterisation, hits, lights and the box filter band by band, without
per-sample image arrays, equal to the View path bit for bit).
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.geometry import embree
from faceskin.geometry.rasterize import raster_band
from faceskin.model.brdf import gather_rows
from faceskin.model.fresnel import fr_dielectric_scalar
from faceskin.model.skin import surface_brdf_scalar
from faceskin.render.camera_samples import CHUNK, hit_samples

__all__ = ["SHADOW_EPSILON_MM", "SHADOW_OFFSET_MM", "direct_image_kernel", "direct_view_kernel", "light_range",
           "light_terms_kernel", "shade_range"]

SHADOW_OFFSET_MM = 0.02
SHADOW_EPSILON_MM = 1e-4
"""A shadow ray starts ``SHADOW_OFFSET_MM`` along the triangle's normal plus ``SHADOW_EPSILON_MM``
along its direction, and stops ``SHADOW_EPSILON_MM`` short of the light's distance."""
_FAR = 1e37  # Embree's "infinite" tfar


@numba.njit(cache=True, nogil=True)
def light_range(position, normal, gnormal, light, is_point, fns, scene, shift, wi, dist, cos_i):
    """Unit ``wi`` towards one light sample, its distance and ``cos_i`` (0 below either horizon or in shadow).

    The shadow ray of a lit sample starts ``SHADOW_OFFSET_MM`` along the
    triangle normal plus ``SHADOW_EPSILON_MM`` along ``wi`` and stops
    ``SHADOW_EPSILON_MM`` short of the light's distance; Embree traces the rays
    of 16 consecutive lit samples as one packet (coherent rays), in float32
    coordinates centred by ``shift``.
    """
    f32, u32, addr, valid, valid_addr = embree.workspace()
    lanes = np.empty(embree.PACKET, dtype=np.int64)
    n_lanes = 0
    n = position.shape[0]
    for i in range(n):
        if is_point:
            dx = light[0] - position[i, 0]
            dy = light[1] - position[i, 1]
            dz = light[2] - position[i, 2]
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            inv = 1.0 / d if d > 0.0 else 0.0  # a point at the light itself: no direction, unlit
            dx *= inv
            dy *= inv
            dz *= inv
        else:
            dx, dy, dz, d = light[0], light[1], light[2], np.inf
        wi[i, 0] = dx
        wi[i, 1] = dy
        wi[i, 2] = dz
        dist[i] = d
        c = normal[i, 0] * dx + normal[i, 1] * dy + normal[i, 2] * dz
        g = gnormal[i, 0] * dx + gnormal[i, 1] * dy + gnormal[i, 2] * dz
        cos_i[i] = c if (c > 0.0 and g > 0.0) else 0.0
        tmax = d - SHADOW_EPSILON_MM
        if cos_i[i] > 0.0 and tmax > 0.0:
            sx = position[i, 0] + SHADOW_OFFSET_MM * gnormal[i, 0] + SHADOW_EPSILON_MM * dx - shift[0]
            sy = position[i, 1] + SHADOW_OFFSET_MM * gnormal[i, 1] + SHADOW_EPSILON_MM * dy - shift[1]
            sz = position[i, 2] + SHADOW_OFFSET_MM * gnormal[i, 2] + SHADOW_EPSILON_MM * dz - shift[2]
            embree.set_lane(f32, u32, valid, n_lanes, np.float32(sx), np.float32(sy), np.float32(sz),
                            np.float32(dx), np.float32(dy), np.float32(dz), np.float32(min(tmax, _FAR)))
            lanes[n_lanes] = i
            n_lanes += 1
        if n_lanes == embree.PACKET or (n_lanes > 0 and i == n - 1):
            embree.occluded16(fns, scene, valid, n_lanes, addr, valid_addr)
            for k in range(n_lanes):
                if embree.lane_occluded(f32, k):
                    cos_i[lanes[k]] = 0.0
            n_lanes = 0


@numba.njit(cache=True, nogil=True)
def shade_range(wi, cos_i, dist, e_perp, falloff_point, frame, wo_local, weights, tables, cube, interp, eta,
                fresnel_surface, do_surface, surface, brdf):
    """Accumulate the surface term ``Fr fs E`` and the BRDF-approximation irradiance ``Ft E / pi`` of one light sample.

    ``E = I cos_i / d^2`` (point) or ``E_perp cos_i`` (direction); ``fs`` is
    the model's BRDF (``sum_j w_j T_j`` over the compressed basis, cubed in
    the cube-root space), times ``Fr(eta, cos_i)`` unless ``fresnel_surface``
    is False.
    """
    idx = np.empty(8, dtype=np.int64)
    wgt = np.empty(8, dtype=np.float64)
    for i in range(cos_i.shape[0]):
        c = cos_i[i]
        if not c > 0.0:
            continue
        scale = c / (dist[i] * dist[i]) if falloff_point else c
        if do_surface:
            wl0 = frame[i, 0, 0] * wi[i, 0] + frame[i, 0, 1] * wi[i, 1] + frame[i, 0, 2] * wi[i, 2]
            wl1 = frame[i, 1, 0] * wi[i, 0] + frame[i, 1, 1] * wi[i, 1] + frame[i, 1, 2] * wi[i, 2]
            wl2 = c
            fs = gather_rows(tables, weights[i], wl0, wl1, wl2, wo_local[i, 0], wo_local[i, 1], wo_local[i, 2],
                             interp, idx, wgt)
            fs = surface_brdf_scalar(fs, c, eta, cube, fresnel_surface)
            for k in range(3):
                surface[i, k] += fs * e_perp[k] * scale
        ft = 1.0 - fr_dielectric_scalar(c, eta)
        for k in range(3):
            brdf[i, k] += ft / np.pi * e_perp[k] * scale


@numba.njit(cache=True, nogil=True, parallel=True)
def light_terms_kernel(position, normal, gnormal, light, is_point, fns, scene, shift, wi, dist, cos_i):
    """:func:`light_range` over chunks of points."""
    n = position.shape[0]
    for c in numba.prange((n + CHUNK - 1) // CHUNK):
        lo, hi = c * CHUNK, min(n, (c + 1) * CHUNK)
        light_range(position[lo:hi], normal[lo:hi], gnormal[lo:hi], light, is_point, fns, scene, shift,
                    wi[lo:hi], dist[lo:hi], cos_i[lo:hi])


@numba.njit(cache=True, nogil=True, parallel=True)
def direct_view_kernel(position, normal, gnormal, frame, wo_local, weights, where, value, is_point, fns, scene,
                       shift, tables, cube, interp, eta, fresnel_surface, do_surface, surface, brdf):
    """Surface and BRDF-approximation terms of every light sample at a View's samples, chunk by chunk."""
    n = position.shape[0]
    for c in numba.prange((n + CHUNK - 1) // CHUNK):
        lo, hi = c * CHUNK, min(n, (c + 1) * CHUNK)
        wi = np.empty((hi - lo, 3))
        dist = np.empty(hi - lo)
        cos_i = np.empty(hi - lo)
        for li in range(where.shape[0]):
            light_range(position[lo:hi], normal[lo:hi], gnormal[lo:hi], where[li], is_point[li], fns, scene, shift,
                        wi, dist, cos_i)
            shade_range(wi, cos_i, dist, value[li], is_point[li], frame[lo:hi], wo_local[lo:hi], weights[lo:hi],
                        tables, cube, interp, eta, fresnel_surface, do_surface, surface[lo:hi], brdf[lo:hi])


@numba.njit(cache=True, parallel=True)
def direct_image_kernel(n_workers, raster_proj, raster_faces, box, band_start, band_tris, band, n_bands, width,
                        height, m, sxs, sys_, center, mat, hit_consts, faces, vnormals, uvs, fnormals, normal_map,
                        normal_levels, albedo, albedo_levels, wmap, wmap_levels, eta, where, value, is_point, fns,
                        scene, shift, tables, cube, interp, fresnel_surface, do_surface, subsurface_brdf, img_radiance,
                        img_surface, img_subsurface, img_brdf, img_coverage):
    """The whole direct-lighting render, band by band of ``BAND`` image rows: no per-sample image arrays.

    ``BAND`` is :data:`faceskin.geometry.rasterize.BAND`; ``n_workers`` tasks (one per thread) take the bands in turn (worker ``w``:
    bands ``w, w + n_workers, ...``; neighbouring bands cost about the same),
    each with its own buffers allocated once (fresh pages cost a page fault
    and a zeroing each). Per band: the z-buffer rasterisation of the camera
    (:func:`~faceskin.geometry.rasterize.raster_band`, the faces
    :meth:`~faceskin.geometry.raycast.RayCaster.camera_faces` gives), then
    :func:`_direct_rows`.
    """
    mw = width * m
    for w in numba.prange(n_workers):  # one task per thread, bands dealt out in turn: buffers allocated once
        zbuf = np.empty(band * mw)
        fbuf = np.empty(band * mw, dtype=np.int32)
        for b in range(w, n_bands, n_workers):
            yb = raster_band(raster_proj, raster_faces, box, band_start, band_tris, sxs, sys_, width, height, m, band,
                             b, zbuf, fbuf)
            y0 = b * band
            if yb >= y0:
                _direct_rows(y0 // m, yb // m + 1, fbuf, y0, width, m, sxs, sys_, center, mat, hit_consts, faces,
                             vnormals, uvs, fnormals, normal_map, normal_levels, albedo, albedo_levels, wmap,
                             wmap_levels, eta, where, value, is_point, fns, scene, shift, tables, cube, interp,
                             fresnel_surface, do_surface, subsurface_brdf, img_radiance, img_surface,
                             img_subsurface, img_brdf, img_coverage)


@numba.njit(cache=True, nogil=True)
def _direct_rows(row0, row1, fbuf, y0, width, m, sxs, sys_, center, mat, hit_consts, faces, vnormals, uvs, fnormals,
                normal_map, normal_levels, albedo, albedo_levels, wmap, wmap_levels, eta, where, value, is_point, fns, scene, shift, tables, cube, interp,
                fresnel_surface, do_surface, subsurface_brdf, img_radiance, img_surface, img_subsurface, img_brdf,
                img_coverage):
    """Image rows ``row0 .. row1 - 1`` of the direct render; ``fbuf`` holds the faces of sample rows ``y0 ..``.

    Per pair of rows: :func:`hit_samples` of their samples that see a triangle, then per
    light sample :func:`light_range` and :func:`shade_range`, then
    ``brdf *= Ft(wo) Rd`` and the box filter over each pixel's samples
    (float64 sums, scaled by ``1 / spp``, then float32; ``radiance = surface +
    subsurface`` in float32) -- the steps and order of
    ``Renderer.shade(Renderer.view(camera), lights)``. Pixels that see no
    triangle are left as they are (zeros).
    """
    spp = m * m
    mw = width * m
    weight = 1.0 / spp
    nmax = 2 * width * spp  # two image rows at a time
    nr = wmap.shape[2]
    full = do_surface
    nf = nmax if full else 1
    position = np.empty((nmax, 3))
    normal = np.empty((nmax, 3))
    gnormal = np.empty((nmax, 3))
    uv = np.empty((nmax, 2))  # scratch of hit_samples even without the surface term
    wo = np.empty((nmax, 3))
    ft_o = np.empty(nmax)
    rd = np.empty((nmax, 3))
    weights = np.empty((nf, nr), dtype=np.float32)
    frame = np.empty((nf, 3, 3))
    wo_local = np.empty((nf, 3))
    col_of = np.empty(nmax, dtype=np.int64)
    fids = np.empty(nmax, dtype=np.int64)
    pxs = np.empty(nmax)
    pys = np.empty(nmax)
    ok = np.empty(nmax, dtype=np.bool_)
    footprint = np.empty(nmax)
    surface_buf = np.empty((nmax, 3))
    brdf_buf = np.empty((nmax, 3))
    wi = np.empty((nmax, 3))
    dist = np.empty(nmax)
    cos_i = np.empty(nmax)
    for row in range(row0, row1, 2):
        # the samples of rows row, row + 1 in blocks of 2 x 2 pixels (a shadow packet of 16 rays is one block
        # at spp 4: a compact footprint traverses Embree's BVH faster than 4 pixels of one row)
        n_rows = min(2, row1 - row)
        n_hit = 0
        for c0 in range(0, width, 2):
            for dr in range(n_rows):
                for col in range(c0, min(c0 + 2, width)):
                    for ky in range(m):
                        for kx in range(m):
                            f = fbuf[((row + dr) * m + ky - y0) * mw + col * m + kx]
                            if f >= 0:
                                fids[n_hit] = f
                                pxs[n_hit] = sxs[col * m + kx]
                                pys[n_hit] = sys_[(row + dr) * m + ky]
                                col_of[n_hit] = dr * width + col  # the pixel within the row pair
                                n_hit += 1
        hit_samples(n_hit, fids, pxs, pys, center, mat, hit_consts, faces, vnormals, uvs, fnormals, normal_map,
                    normal_levels, albedo, albedo_levels, wmap, wmap_levels, eta, 1.0 / m, full, position, normal,
                    gnormal, uv, wo, ft_o, rd, weights, frame, wo_local, ok, footprint)
        nj = 0
        for j in range(n_hit):  # keep the samples whose ray met the plane (all but measure-zero cases), in order
            if ok[j]:
                if nj != j:
                    _move_slot(j, nj, full, position, normal, gnormal, ft_o, rd, weights, frame, wo_local)
                    col_of[nj] = col_of[j]
                nj += 1
        if nj == 0:
            continue
        surface = surface_buf[:nj]
        brdf = brdf_buf[:nj]
        surface[:] = 0.0
        brdf[:] = 0.0
        for li in range(where.shape[0]):
            light_range(position[:nj], normal[:nj], gnormal[:nj], where[li], is_point[li], fns, scene, shift,
                        wi[:nj], dist[:nj], cos_i[:nj])
            shade_range(wi[:nj], cos_i[:nj], dist[:nj], value[li], is_point[li], frame[:nj], wo_local[:nj],
                        weights[:nj], tables, cube, interp, eta, fresnel_surface, do_surface, surface, brdf)
        j = 0
        while j < nj:
            pix = col_of[j]
            r, col = row + pix // width, pix % width
            acc_s0 = acc_s1 = acc_s2 = 0.0
            acc_b0 = acc_b1 = acc_b2 = 0.0
            count = 0
            while j < nj and col_of[j] == pix:
                acc_s0 += surface[j, 0]
                acc_s1 += surface[j, 1]
                acc_s2 += surface[j, 2]
                acc_b0 += brdf[j, 0] * (ft_o[j] * rd[j, 0])
                acc_b1 += brdf[j, 1] * (ft_o[j] * rd[j, 1])
                acc_b2 += brdf[j, 2] * (ft_o[j] * rd[j, 2])
                count += 1
                j += 1
            if do_surface:  # else the zeros np.zeros gave, pages untouched
                img_surface[r, col, 0] = np.float32(acc_s0 * weight)
                img_surface[r, col, 1] = np.float32(acc_s1 * weight)
                img_surface[r, col, 2] = np.float32(acc_s2 * weight)
            img_brdf[r, col, 0] = np.float32(acc_b0 * weight)
            img_brdf[r, col, 1] = np.float32(acc_b1 * weight)
            img_brdf[r, col, 2] = np.float32(acc_b2 * weight)
            for k in range(3):
                ss = img_brdf[r, col, k] if subsurface_brdf else np.float32(0.0)
                if subsurface_brdf:
                    img_subsurface[r, col, k] = ss
                img_radiance[r, col, k] = img_surface[r, col, k] + ss
            img_coverage[r, col] = np.float32(count * weight)


@numba.njit(cache=True, nogil=True)
def _move_slot(j, k, full, position, normal, gnormal, ft_o, rd, weights, frame, wo_local):
    """Copy the per-sample values of slot ``j`` to slot ``k`` (compaction of a row)."""
    position[k] = position[j]
    normal[k] = normal[j]
    gnormal[k] = gnormal[j]
    ft_o[k] = ft_o[j]
    rd[k] = rd[j]
    if full:
        weights[k] = weights[j]
        frame[k] = frame[j]
        wo_local[k] = wo_local[j]
