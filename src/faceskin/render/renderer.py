"""The faceskin renderer: a ``SkinModel`` seen by calibrated cameras under lights.

One engine serves ``faceskin render`` and the virtual dome (ARCHITECTURE.md,
data flow). Radiance towards the camera (ARCHITECTURE.md "The model")::

    L = Fr(eta, wi) fs(x, wi, wo) E(wi)                                    surface
      + Ft(eta, wo) (1/pi) ∫ Rd(|xi - x|) Ft(eta, wi) E(xi) dA(xi)          subsurface

with ``E = I cos(theta_i) / d^2`` (shadowed) for each light sample. The
subsurface integral is evaluated by one of

* ``"hierarchical"`` — Jensen & Buhler 2002 point-based integration over
  texture surfels (:mod:`faceskin.render.subsurface`), the reference;
* ``"texture"`` — texture-space diffusion with a sum-of-Gaussians fit of the
  dipole (d'Eon & Luebke 2007; :mod:`faceskin.render.diffusion`), the fast
  path of the dome and of previews;
* ``"brdf"`` — the BRDF approximation ``Ft Ft Rd / pi`` (no spatial transport);
* ``"none"``.

Every render also returns the component images of the paper's Figure 12:
surface only, subsurface only, BRDF approximation only.

Shading uses the model's normal map (object space) for the surface and
subsurface terms and the triangle's normal for the horizon / self-shadow test.
Shadow rays leave the surface ``SHADOW_OFFSET_MM`` along the geometric
normal. The surface term's coefficient map is
re-expressed exactly on its numerical rank (:func:`compress_coefficients`) so
that a pixel gathers ``r <= K`` table values instead of ``K``.

Execution. Primary visibility is the caster's z-buffer rasterisation
(:meth:`~faceskin.geometry.raycast.RayCaster.camera_faces`, equal to ray
casting up to ties); shadow rays are traced by Embree 4 from inside the
kernels, 16 coherent rays per packet (:mod:`faceskin.geometry.embree`). Every
per-sample step (hit point, attributes, map lookups, shadows,
shading) runs in numba kernels built from the same per-batch functions
(:func:`_hit_samples`, :func:`_light_range`, :func:`_shade_range`):
:meth:`Renderer.view` stores the samples in a :class:`View` (the subsurface
modes need them), while :meth:`Renderer.render` in the ``"brdf"`` and ``"none"``
modes runs everything fused -- one task per thread, each rasterising bands of
``BAND`` image rows into its own buffers and shading them row by row, without
per-sample image arrays; its images equal ``shade(view(camera), lights)`` bit
for bit (``tests/render/test_renderer_fused.py``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numba
import numpy as np

from faceskin.errors import GeometryError, InputError
from faceskin.geometry import embree
from faceskin.geometry.raycast import (RayCaster, fixed_origin_constants, hit_from_constants, raster_band,
                                      sample_direction, sample_positions, sample_ray_matrix)
from faceskin.geometry.surfels import surfels_from_texture
from faceskin.model.brdf import BRDFBasis, gather_rows
from faceskin.model.calibration import Camera, Light
from faceskin.model.dipole import coefficients_from_rd_translucency
from faceskin.model.fresnel import fr_dielectric_scalar, fresnel_transmittance
from faceskin.model.skin import SkinModel, local_frame
from faceskin.model.texture import bilinear_channel, bilinear_weights, sample_bilinear
from faceskin.render.diffusion import COARSE_SIGMA_TEXELS
from faceskin.render.lights import DirectionalSamples, PointSamples, disk_samples, environment_samples
from faceskin.model.color import REC709_LUMINANCE

SUBSURFACE_MODES = ("hierarchical", "texture", "brdf", "none")
SHADOW_OFFSET_MM = 0.02
SHADOW_EPSILON_MM = 1e-4
"""A shadow ray starts ``SHADOW_OFFSET_MM`` along the triangle's normal plus ``SHADOW_EPSILON_MM``
along its direction, and stops ``SHADOW_EPSILON_MM`` short of the light's distance."""
_LUMA = np.array(REC709_LUMINANCE)
_FAR = 1e37  # Embree's "infinite" tfar
_SAFE_FASTMATH = {"nsz", "arcp", "contract", "afn", "reassoc"}  # no nnan / ninf: NaN tests stay exact
_CHUNK = 2048  # samples per parallel task of the per-sample kernels


# ------------------------------------------------------------------ options ---

@dataclass
class RenderOptions:
    """Renderer settings.

    Attributes
    ----------
    subsurface : one of SUBSURFACE_MODES (default "hierarchical")
    surface : include the surface (oil layer) term
    interpolation : BRDF table lookup, "trilinear" or "nearest"
    spp : samples per pixel (a stratified ``sqrt(spp) x sqrt(spp)`` grid; box filter)
    eps : hierarchical solid-angle threshold (None: the module default)
    irradiance_size : resolution of the texture surfels that carry irradiance
        for the subsurface term (None: the model's map size, at most 1024)
    disk_samples : points per disk light (``Light.radius > 0``): soft shadows
    env_samples : directional samples of an environment map (median cut)
    workers : threads for the BRDF gathers (None: all cores)
    surface_fresnel : multiply the surface BRDF by ``Fr(eta, n . wi)`` as the skin
        model defines (default). ``False`` renders the tabulated BRDF itself
        (raw materials, comparisons with other renderers).
    diffusion_coarse_sigma : the "texture" mode's coarse grids
        (:data:`faceskin.render.diffusion.COARSE_SIGMA_TEXELS`, the default);
        None blurs every Gaussian on the full texture (2x slower at 1024^2).
    """

    subsurface: str = "hierarchical"
    surface: bool = True
    interpolation: str = "trilinear"
    spp: int = 1
    eps: float | None = None
    irradiance_size: int | None = None
    disk_samples: int = 1
    env_samples: int = 64
    workers: int | None = None
    surface_fresnel: bool = True
    diffusion_coarse_sigma: float | None = COARSE_SIGMA_TEXELS

    def __post_init__(self):
        if self.subsurface not in SUBSURFACE_MODES:
            raise InputError(f"subsurface must be one of {SUBSURFACE_MODES}, got {self.subsurface!r}")
        if self.interpolation not in ("trilinear", "nearest"):
            raise InputError(f"interpolation must be 'trilinear' or 'nearest', got {self.interpolation!r}")
        if int(self.spp) < 1:
            raise InputError(f"spp must be >= 1, got {self.spp}")


@dataclass(eq=False)
class RenderResult:
    """Images of one render, (H, W, 3) float32 linear radiance.

    ``radiance = surface + subsurface``; ``brdf`` is the BRDF-approximation
    diffuse term alone (Figure 12); ``coverage`` (H, W) is the fraction of
    pixel samples that hit the face.
    """

    radiance: np.ndarray
    surface: np.ndarray
    subsurface: np.ndarray
    brdf: np.ndarray
    coverage: np.ndarray


@dataclass(eq=False)
class View:
    """Camera rays traced once, with everything the shading needs per sample."""

    camera: Camera
    pixel: np.ndarray        # (N,) flat pixel index of each sample
    weight: float            # 1 / spp
    position: np.ndarray     # (N, 3) mm
    normal: np.ndarray       # (N, 3) shading normal (normal map)
    gnormal: np.ndarray      # (N, 3) triangle normal, facing the camera side of the surface
    uv: np.ndarray           # (N, 2)
    wo: np.ndarray           # (N, 3) unit, towards the camera
    ft_o: np.ndarray         # (N,) Ft(eta, n . wo)
    rd: np.ndarray           # (N, 3) albedo Rd
    weights: np.ndarray      # (N, r) compressed surface coefficients
    frame: np.ndarray        # (N, 3, 3) rows t, b, n of the local shading frame
    wo_local: np.ndarray     # (N, 3) wo in that frame
    constants: np.ndarray | None = None  # (N, 3, 4) dipole constants (hierarchical)
    extra: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.pixel.shape[0])


# ------------------------------------------------------- coefficient rank ---

def compress_coefficients(coeffs: np.ndarray, basis: BRDFBasis, *, rtol: float = 1e-6):
    """Re-express a coefficient map exactly on its numerical rank.

    With ``C`` the (texels, K) coefficient matrix and ``C = W V^T`` its
    truncated SVD (rank ``r``, relative Frobenius residual <= ``rtol``), the
    model's surface BRDF ``sum_k c_k t_k`` equals ``sum_j w_j T_j`` with
    ``T = t V`` (``[1458000, r]``); in the cube-root space the same linear
    combination is cubed afterwards. Returns ``(weights (H, W, r), T basis)``;
    ``T`` may hold negative values (it is not a BRDF, only a change of basis).
    When ``r == K`` the original coefficients and basis are returned.
    """
    h, w, k = coeffs.shape
    c = coeffs.reshape(-1, k).astype(np.float64)
    gram = c.T @ c
    evals, evecs = np.linalg.eigh(gram)
    order = np.argsort(evals)[::-1]
    evals, evecs = np.clip(evals[order], 0.0, None), evecs[:, order]
    total = evals.sum()
    if total <= 0.0:
        return coeffs.astype(np.float32), basis
    tail = total - np.cumsum(evals)  # squared residual after keeping j + 1 components
    r = int(np.argmax(tail <= (rtol ** 2) * total)) + 1
    if r >= k:
        return coeffs.astype(np.float32), basis
    v = evecs[:, :r]
    weights = (c @ v).astype(np.float32).reshape(h, w, r)
    tables = np.empty((basis.tables.shape[0], r), dtype=np.float32)
    step = 1 << 17
    for s in range(0, tables.shape[0], step):
        tables[s:s + step] = basis.tables[s:s + step].astype(np.float64) @ v
    return weights, BRDFBasis(tables, tuple(f"svd{j}" for j in range(r)), basis.space,
                              {"compressed_from": list(basis.names), "rank": r})


def shading_frames(n: np.ndarray) -> np.ndarray:
    """(N, 3, 3) orthonormal frames with rows ``t, s, n`` (:func:`faceskin.model.skin.local_frame`)."""
    return np.stack(local_frame(n), axis=1)


# ------------------------------------------------------ per-sample kernels ---
# One set of per-sample functions serves the View path (Renderer.view / shade) and the fused
# direct-lighting path (Renderer.render in the "brdf" / "none" modes): same arithmetic, same order.

@numba.njit(cache=True, nogil=True)
def _hit_samples(n, fids, pxs, pys, center, mat, hit_consts, faces, vnormals, uvs, fnormals, normal_map, albedo, wmap,
                 eta, full, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame, wo_local, ok):
    """Everything the shading needs at the first hit of ``n`` camera samples, sample ``j`` into slot ``j``.

    Per sample (its triangle ``fids[j]``, pixel position ``(pxs[j], pys[j])``):
    the ray (:func:`~faceskin.geometry.raycast.sample_direction`);
    ``t`` and the barycentrics in float64 (Moller-Trumbore from the camera
    centre, :func:`~faceskin.geometry.raycast.hit_from_constants`); position
    ``o + t d``; the triangle normal turned towards the camera; the shading
    normal from the normal map, or the interpolated vertex normal where the
    map is empty (zero) or faces away from the triangle; ``Ft(eta, n . wo)``;
    the albedo ``Rd`` clipped to [0, 0.999]; with ``full`` also ``wo``, the uv,
    the surface coefficients, the local frame (Duff et al. 2017) and ``wo`` in
    it. ``ok[j]`` is False (nothing else written) where the ray misses the
    triangle's plane. One call per batch: the per-sample work takes no array
    arguments (numba reference-counts those on every call). ``uv`` and ``wo``
    must hold ``n`` rows even without ``full`` (scratch). The work runs in
    passes (:func:`_hit_geometry`, :func:`_hit_maps`, then the ``full``
    extras): short loops with few live values (measured 3 % faster than one
    loop doing everything; LLVM does not vectorise these gathers either way).
    """
    bary = np.empty((n, 2))
    _hit_geometry(n, fids, pxs, pys, center, mat, hit_consts, faces, uvs, fnormals, position, gnormal, uv, wo, bary,
                  ok)
    _hit_maps(n, fids, faces, vnormals, uv, bary, gnormal, wo, normal_map, albedo, eta, normal, ft_o, rd)
    if full:
        for j in range(n):
            if not ok[j]:
                continue
            x0, x1, y0, y1, fx, fy = bilinear_weights(wmap.shape[0], wmap.shape[1], uv[j, 0], uv[j, 1])
            for k in range(wmap.shape[2]):
                weights[j, k] = np.float32(bilinear_channel(wmap, x0, x1, y0, y1, fx, fy, k))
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
    """Pass 1 of :func:`_hit_samples`: ray, hit, position, facing triangle normal, uv, ``wo``, barycentrics.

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
def _hit_maps(n, fids, faces, vnormals, uv, bary, gnormal, wo, normal_map, albedo, eta, normal, ft_o, rd):
    """Pass 2 of :func:`_hit_samples`: shading normal, ``Ft(eta, n . wo)``, clipped albedo."""
    same_grid = albedo.shape[0] == normal_map.shape[0] and albedo.shape[1] == normal_map.shape[1]
    for j in range(n):
        f = fids[j]
        tu, tv = uv[j, 0], uv[j, 1]
        gx, gy, gz = gnormal[j, 0], gnormal[j, 1], gnormal[j, 2]
        # shading normal: the normal map where it holds a normal facing the triangle's side
        x0, x1, y0, y1, fx, fy = bilinear_weights(normal_map.shape[0], normal_map.shape[1], tu, tv)
        nx = bilinear_channel(normal_map, x0, x1, y0, y1, fx, fy, 0)
        ny = bilinear_channel(normal_map, x0, x1, y0, y1, fx, fy, 1)
        nz = bilinear_channel(normal_map, x0, x1, y0, y1, fx, fy, 2)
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
            x0, x1, y0, y1, fx, fy = bilinear_weights(albedo.shape[0], albedo.shape[1], tu, tv)
        for k in range(3):
            rd[j, k] = min(max(bilinear_channel(albedo, x0, x1, y0, y1, fx, fy, k), 0.0), 0.999)


@numba.njit(cache=True, nogil=True)
def _light_range(position, normal, gnormal, light, is_point, fns, scene, shift, wi, dist, cos_i):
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
def _shade_range(wi, cos_i, dist, e_perp, falloff_point, frame, wo_local, weights, tables, cube, interp, eta,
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
            if fs < 0.0:
                fs = 0.0
            if cube:
                fs = fs * fs * fs
            if fresnel_surface:
                fs *= fr_dielectric_scalar(c, eta)
            for k in range(3):
                surface[i, k] += fs * e_perp[k] * scale
        ft = 1.0 - fr_dielectric_scalar(c, eta)
        for k in range(3):
            brdf[i, k] += ft / np.pi * e_perp[k] * scale


@numba.njit(cache=True, parallel=True)
def _view_kernel(samples, face, width, m, sxs, sys_, center, mat, hit_consts, faces, vnormals, uvs, fnormals,
                 normal_map, albedo, wmap, eta, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame, wo_local,
                 ok):
    """:func:`_hit_samples` of every camera sample that sees a triangle, by chunks.

    ``samples``: flat sample indices ``(row * width + col) * m^2 + ky * m + kx``;
    ``sxs``, ``sys_``: :func:`~faceskin.geometry.raycast.sample_positions`.
    """
    spp = m * m
    n = samples.shape[0]
    for c in numba.prange((n + _CHUNK - 1) // _CHUNK):
        lo, hi = c * _CHUNK, min(n, (c + 1) * _CHUNK)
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
        _hit_samples(hi - lo, fids, pxs, pys, center, mat, hit_consts, faces, vnormals, uvs, fnormals, normal_map,
                     albedo, wmap, eta, True, position[lo:hi], normal[lo:hi], gnormal[lo:hi], uv[lo:hi], wo[lo:hi],
                     ft_o[lo:hi], rd[lo:hi], weights[lo:hi], frame[lo:hi], wo_local[lo:hi], ok[lo:hi])


@numba.njit(cache=True, nogil=True, parallel=True)
def _light_terms_kernel(position, normal, gnormal, light, is_point, fns, scene, shift, wi, dist, cos_i):
    """:func:`_light_range` over chunks of points."""
    n = position.shape[0]
    for c in numba.prange((n + _CHUNK - 1) // _CHUNK):
        lo, hi = c * _CHUNK, min(n, (c + 1) * _CHUNK)
        _light_range(position[lo:hi], normal[lo:hi], gnormal[lo:hi], light, is_point, fns, scene, shift,
                     wi[lo:hi], dist[lo:hi], cos_i[lo:hi])


@numba.njit(cache=True, nogil=True, parallel=True)
def _direct_view_kernel(position, normal, gnormal, frame, wo_local, weights, where, value, is_point, fns, scene,
                        shift, tables, cube, interp, eta, fresnel_surface, do_surface, surface, brdf):
    """Surface and BRDF-approximation terms of every light sample at a View's samples, chunk by chunk."""
    n = position.shape[0]
    for c in numba.prange((n + _CHUNK - 1) // _CHUNK):
        lo, hi = c * _CHUNK, min(n, (c + 1) * _CHUNK)
        wi = np.empty((hi - lo, 3))
        dist = np.empty(hi - lo)
        cos_i = np.empty(hi - lo)
        for li in range(where.shape[0]):
            _light_range(position[lo:hi], normal[lo:hi], gnormal[lo:hi], where[li], is_point[li], fns, scene, shift,
                         wi, dist, cos_i)
            _shade_range(wi, cos_i, dist, value[li], is_point[li], frame[lo:hi], wo_local[lo:hi], weights[lo:hi],
                         tables, cube, interp, eta, fresnel_surface, do_surface, surface[lo:hi], brdf[lo:hi])


@numba.njit(cache=True, parallel=True)
def _direct_image_kernel(n_workers, raster_proj, raster_faces, box, band_start, band_tris, band, n_bands, width,
                         height, m, sxs, sys_, center, mat, hit_consts, faces, vnormals, uvs, fnormals, normal_map,
                         albedo, wmap, eta, where, value, is_point, fns, scene, shift, tables, cube, interp,
                         fresnel_surface, do_surface, subsurface_brdf, img_radiance, img_surface, img_subsurface,
                         img_brdf, img_coverage):
    """The whole direct-lighting render, band by band of ``BAND`` image rows: no per-sample image arrays.

    ``n_workers`` tasks (one per thread) take the bands in turn (worker ``w``:
    bands ``w, w + n_workers, ...``; neighbouring bands cost about the same),
    each with its own buffers allocated once (fresh pages cost a page fault
    and a zeroing each). Per band: the z-buffer rasterisation of the camera
    (:func:`~faceskin.geometry.raycast.raster_band`, the faces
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
                             vnormals, uvs, fnormals, normal_map, albedo, wmap, eta, where, value, is_point, fns,
                             scene, shift, tables, cube, interp, fresnel_surface, do_surface, subsurface_brdf,
                             img_radiance, img_surface, img_subsurface, img_brdf, img_coverage)


@numba.njit(cache=True, nogil=True)
def _direct_rows(row0, row1, fbuf, y0, width, m, sxs, sys_, center, mat, hit_consts, faces, vnormals, uvs, fnormals,
                normal_map, albedo, wmap, eta, where, value, is_point, fns, scene, shift, tables, cube, interp,
                fresnel_surface, do_surface, subsurface_brdf, img_radiance, img_surface, img_subsurface, img_brdf,
                img_coverage):
    """Image rows ``row0 .. row1 - 1`` of the direct render; ``fbuf`` holds the faces of sample rows ``y0 ..``.

    Per pair of rows: :func:`_hit_samples` of their samples that see a triangle, then per
    light sample :func:`_light_range` and :func:`_shade_range`, then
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
    uv = np.empty((nmax, 2))  # scratch of _hit_samples even without the surface term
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
        _hit_samples(n_hit, fids, pxs, pys, center, mat, hit_consts, faces, vnormals, uvs, fnormals, normal_map,
                     albedo, wmap, eta, full, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame, wo_local,
                     ok)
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
            _light_range(position[:nj], normal[:nj], gnormal[:nj], where[li], is_point[li], fns, scene, shift,
                         wi[:nj], dist[:nj], cos_i[:nj])
            _shade_range(wi[:nj], cos_i[:nj], dist[:nj], value[li], is_point[li], frame[:nj], wo_local[:nj],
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


@numba.njit(cache=True, nogil=True)
def _splat_kernel(pixel, values, out):
    """``out[pixel[i]] += values[i]`` in sample order (float64), as ``numpy.bincount`` with weights."""
    for i in range(pixel.shape[0]):
        p = pixel[i]
        for k in range(values.shape[1]):
            out[p, k] += values[i, k]


@numba.njit(cache=True, nogil=True, parallel=True)
def _radiance_kernel(pixel, weight, surface, ft_o, uv, m_tex, m_samples, from_texture, out):
    """``radiance = surface + Ft(wo) M`` splatted into ``out`` (npx, 3) float32, as :meth:`Renderer.to_images` does it.

    ``pixel`` is sorted (a View's samples are ordered by pixel): each run of
    one pixel's samples is summed in sample order in float64 from 0, scaled
    by ``weight`` and rounded to float32, per component, and the two float32
    images are added -- the arithmetic of ``to_images(view, surface, Ft M,
    brdf).radiance``. ``M`` is the bilinear lookup of ``m_tex`` at ``uv``
    (``from_texture``, as :func:`~faceskin.model.texture.sample_bilinear`) or
    ``m_samples`` (N, 3). Pixels without samples are left as they are.
    """
    n = pixel.shape[0]
    n_chunks = (n + _CHUNK - 1) // _CHUNK
    h, w = m_tex.shape[0], m_tex.shape[1]
    for c in numba.prange(n_chunks):
        lo = c * _CHUNK
        hi = min(n, lo + _CHUNK)
        while lo < hi and lo > 0 and pixel[lo] == pixel[lo - 1]:  # a run belongs to the chunk where it starts
            lo += 1
        while hi < n and pixel[hi] == pixel[hi - 1]:
            hi += 1
        i = lo
        while i < hi:
            p = pixel[i]
            s0 = s1 = s2 = 0.0
            t0 = t1 = t2 = 0.0
            while i < hi and pixel[i] == p:
                s0 += surface[i, 0]
                s1 += surface[i, 1]
                s2 += surface[i, 2]
                f = ft_o[i]
                if from_texture:
                    if not (np.isfinite(uv[i, 0] * w - 0.5) and np.isfinite(uv[i, 1] * h - 0.5)):
                        m0 = m1 = m2 = np.nan
                    else:
                        x0, x1, y0, y1, fx, fy = bilinear_weights(h, w, uv[i, 0], uv[i, 1])
                        m0 = bilinear_channel(m_tex, x0, x1, y0, y1, fx, fy, 0)
                        m1 = bilinear_channel(m_tex, x0, x1, y0, y1, fx, fy, 1)
                        m2 = bilinear_channel(m_tex, x0, x1, y0, y1, fx, fy, 2)
                else:
                    m0, m1, m2 = m_samples[i, 0], m_samples[i, 1], m_samples[i, 2]
                t0 += f * m0
                t1 += f * m1
                t2 += f * m2
                i += 1
            out[p, 0] = np.float32(s0 * weight) + np.float32(t0 * weight)
            out[p, 1] = np.float32(s1 * weight) + np.float32(t1 * weight)
            out[p, 2] = np.float32(s2 * weight) + np.float32(t2 * weight)


def _normalize(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return v / np.where(n > 0, n, 1.0)


def emitter_samples(lights, options: RenderOptions) -> list:
    """Normalise lights into a list of PointSamples / DirectionalSamples.

    ``lights``: a Light, a list of Lights, PointSamples, DirectionalSamples, an
    (H, W, 3) lat-long environment map, or a list mixing these.
    """
    items = lights if isinstance(lights, (list, tuple)) else [lights]
    out = []
    for item in items:
        if isinstance(item, Light):
            out.append(disk_samples(item, options.disk_samples) if item.radius > 0 and options.disk_samples > 1
                       else PointSamples(item.position[None], item.intensity[None]))
        elif isinstance(item, (PointSamples, DirectionalSamples)):
            out.append(item)
        elif isinstance(item, np.ndarray) and item.ndim == 3:
            out.append(environment_samples(item, options.env_samples))
        else:
            raise InputError(f"cannot use {type(item).__name__} as a light")
    if not out:
        raise InputError("no lights given")
    return out


# ----------------------------------------------------------------- renderer ---

class Renderer:
    """Renders a :class:`~faceskin.model.skin.SkinModel`.

    Parameters
    ----------
    model : SkinModel
    options : RenderOptions, optional
    caster : RayCaster, optional
        Reuse an Embree scene of ``model.mesh``.
    """

    def __init__(self, model: SkinModel, options: RenderOptions | None = None, *, caster: RayCaster | None = None):
        self.model = model
        self.options = options or RenderOptions()
        if model.mesh.uvs is None:
            raise GeometryError(f"mesh '{model.mesh.name}' has no uvs: the model's maps cannot be looked up")
        self.caster = caster or RayCaster(model.mesh, n_threads=None)
        self.eta = float(model.eta)
        if self.options.surface:
            self._weights, self._tables = compress_coefficients(model.coeffs, model.basis)
        else:  # no surface term: no coefficient lookups
            self._weights = np.zeros(model.coeffs.shape[:2] + (1,), np.float32)
            self._tables = BRDFBasis(np.zeros((model.basis.tables.shape[0], 1), np.float32), ("none",),
                                     model.basis.space)
        self._irr = None  # texture surfels for the subsurface term (built lazily)
        self._tex_state = None
        # contiguous inputs of the per-sample kernels, in the dtypes sample_bilinear reads them in
        mesh = model.mesh
        self._mesh_arrays = (np.ascontiguousarray(mesh.faces, dtype=np.int64),
                             np.ascontiguousarray(self.caster.vertex_normals, dtype=np.float64),
                             np.ascontiguousarray(mesh.uvs, dtype=np.float64),
                             np.ascontiguousarray(self.caster.face_normals, dtype=np.float64))
        self._map_arrays = (_texture(model.normal), _texture(model.albedo), _texture(self._weights))

    # ............................................................ views ...
    def _grid(self, spp) -> tuple[int, int]:
        spp = int(spp or self.options.spp)
        m = int(round(np.sqrt(spp)))
        if m * m != spp:
            raise InputError(f"spp must be a square number (1, 4, 9, 16, ...), got {spp}")
        return spp, m

    def _embree_args(self):
        """Embree function table, scene handle and centring shift for the kernels."""
        sc = self.caster.scene
        return sc.functions, sc.handle, np.ascontiguousarray(self.caster.shift, dtype=np.float64)

    def view(self, camera: Camera, *, spp: int | None = None) -> View:
        """Trace the camera's primary rays (stratified ``spp`` per pixel) and look up the maps.

        Sample ``(kx, ky)`` of pixel ``(col, row)`` is at ``(col + (kx + 0.5)/m, row + (ky + 0.5)/m)``,
        ``m = sqrt(spp)``; the samples of a View are ordered by pixel, then sample.
        """
        spp, m = self._grid(spp)
        face = self.caster.camera_faces(camera, samples_per_side=m)
        samples = np.flatnonzero(face >= 0)
        if samples.size == 0:
            raise GeometryError(f"camera '{camera.name}' sees no part of the face")
        n, r = samples.size, self._weights.shape[2]
        position, normal, gnormal, wo, rd = (np.empty((n, 3)) for _ in range(5))
        uv, ft_o, ok = np.empty((n, 2)), np.empty(n), np.empty(n, dtype=bool)
        weights, frame, wo_local = np.empty((n, r), np.float32), np.empty((n, 3, 3)), np.empty((n, 3))
        _view_kernel(samples, face, camera.width, m, sample_positions(camera.width, m),
                     sample_positions(camera.height, m), camera.center, sample_ray_matrix(camera),
                     fixed_origin_constants(self.caster._tri, camera.center), *self._mesh_arrays,
                     *self._map_arrays, self.eta, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame,
                     wo_local, ok)
        arrays = [samples, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame, wo_local]
        if not ok.all():  # float64 refinement found the ray parallel to the triangle: no hit
            arrays = [np.ascontiguousarray(a[ok]) for a in arrays]
        samples, position, normal, gnormal, uv, wo, ft_o, rd, weights, frame, wo_local = arrays
        view = View(camera=camera, pixel=samples // spp, weight=1.0 / spp, position=position, normal=normal,
                    gnormal=gnormal, uv=uv, wo=wo, ft_o=ft_o, rd=rd, weights=weights, frame=frame, wo_local=wo_local)
        if self.options.subsurface == "hierarchical":
            from faceskin.render.subsurface import dipole_constants

            tr = np.maximum(sample_bilinear(self.model.translucency, uv), 1e-3)
            ssp, sa = coefficients_from_rd_translucency(np.clip(rd, 1e-4, 0.999), tr, self.eta)
            view.constants = dipole_constants(ssp, sa, eta=self.eta)
        return view

    def _shading_normal(self, uv: np.ndarray, smooth: np.ndarray, gn: np.ndarray) -> np.ndarray:
        """The normal map at ``uv``; where it is empty (zero) or faces away from ``gn``, the mesh's smooth normal."""
        n = _normalize(sample_bilinear(self.model.normal, uv))
        bad = ~np.isfinite(n).all(axis=1) | (np.einsum("ij,ij->i", n, gn) <= 0.0)
        n[bad] = smooth[bad]
        return n

    # ....................................................... irradiance ...
    def irradiance_points(self):
        if self._irr is None:
            size = self.options.irradiance_size or min(self.model.size, 1024)
            surfels, texels = surfels_from_texture(self.model.mesh, int(size))
            n = self._shading_normal(surfels.uv, surfels.normal, surfels.normal)
            self._irr = {"surfels": surfels, "texels": texels, "normal": n, "size": int(size)}
        return self._irr

    def _light_terms(self, points, normals, gnormals, sample):
        """One light sample: unit ``wi`` (N, 3), distance (N,), ``cos_i`` (N,, 0 where unlit or shadowed)."""
        kind, where, _ = sample
        n = points.shape[0]
        where = np.asarray(where, dtype=np.float64)
        wi, dist, cos_i = np.empty((n, 3)), np.empty(n), np.empty(n)
        _light_terms_kernel(np.ascontiguousarray(points, dtype=np.float64),
                            np.ascontiguousarray(normals, dtype=np.float64),
                            np.ascontiguousarray(gnormals, dtype=np.float64), where, kind == "point",
                            *self._embree_args(), wi, dist, cos_i)
        return wi, dist, cos_i

    @staticmethod
    def _irradiance(sample, dist, cos_i):
        """(N, 3) irradiance ``E = I cos / d^2`` (points) or ``E_perp cos`` (directions)."""
        kind, _, value = sample
        scale = cos_i / dist ** 2 if kind == "point" else cos_i
        return value[None] * scale[:, None]

    @staticmethod
    def _samples(emitters):
        for em in emitters:
            if isinstance(em, PointSamples):
                for p, i in zip(em.positions, em.intensity):
                    yield ("point", np.asarray(p, float), np.asarray(i, float))
            else:
                for d, e in zip(em.directions, em.irradiance):
                    yield ("dir", _normalize(np.asarray(d, float)), np.asarray(e, float))

    @classmethod
    def _light_arrays(cls, emitters):
        """Every light sample as arrays: position or direction (L, 3), intensity or irradiance (L, 3), is_point (L,)."""
        samples = list(cls._samples(emitters))
        where = np.array([s[1] for s in samples], dtype=np.float64).reshape(-1, 3)
        value = np.array([s[2] for s in samples], dtype=np.float64).reshape(-1, 3)
        return where, value, np.array([s[0] == "point" for s in samples], dtype=bool)

    def transmitted_irradiance(self, emitters) -> np.ndarray:
        """``E_t = sum_l Ft(eta, cos_i) E_l`` (RGB) at the texture surfels, shadowed."""
        irr = self.irradiance_points()
        s = irr["surfels"]
        e_t = np.zeros((len(s), 3))
        for sample in self._samples(emitters):
            _, dist, cos_i = self._light_terms(s.position, irr["normal"], s.normal, sample)
            e_t += fresnel_transmittance(cos_i, self.eta)[:, None] * self._irradiance(sample, dist, cos_i)
        return e_t

    # ........................................................ subsurface ...
    def subsurface_exitance(self, views: list[View], emitters) -> list[np.ndarray]:
        """``M = (1/pi) ∫ Rd E_t dA`` at every sample of each view, (N, 3) per view."""
        mode = self.options.subsurface
        if mode in ("brdf", "none"):
            raise InputError("subsurface_exitance needs the 'hierarchical' or 'texture' mode")
        e_t = self.transmitted_irradiance(emitters)
        irr = self.irradiance_points()
        if mode == "hierarchical":
            from faceskin.render import subsurface as hs

            tree = hs.build_tree(irr["surfels"].position, irr["surfels"].area, e_t)
            kw = {} if self.options.eps is None else {"eps": self.options.eps}
            return [hs.integrate(tree, v.position, constants=v.constants, **kw) for v in views]
        m_tex = self._texture_diffusion(e_t)
        return [sample_bilinear(m_tex, v.uv) for v in views]

    def _texture_diffusion(self, e_t: np.ndarray) -> np.ndarray:
        """d'Eon & Luebke texture-space diffusion of ``E_t`` over the chart: ``M`` per texel."""
        from faceskin.render import diffusion

        irr = self.irradiance_points()
        size = irr["size"]
        rows, cols = irr["texels"][:, 0], irr["texels"][:, 1]
        if self._tex_state is None:
            stretch, covered = diffusion.stretch_map(self.model.mesh, size)
            uv = irr["surfels"].uv
            rd = np.full((size, size, 3), 0.5)
            tr = np.ones((size, size, 3))
            rd[rows, cols] = np.clip(sample_bilinear(self.model.albedo, uv), 1e-3, 0.99)
            tr[rows, cols] = np.maximum(sample_bilinear(self.model.translucency, uv), 1e-2)
            coverage = np.zeros((size, size))
            coverage[rows, cols] = 1.0
            table = diffusion.default_sog_table(self.eta)
            weights = diffusion.sog_weights(rd, tr, table=table)  # per texel, computed once for all lights
            # checks, kernel widths and recurrence constants prepared once for all lights
            self._tex_state = diffusion.TextureDiffusion(weights, stretch, coverage,
                                                         variances_mm2=table.variances_mm2,
                                                         coarse_sigma_texels=self.options.diffusion_coarse_sigma)
        e_tex = np.zeros((size, size, 3))
        e_tex[rows, cols] = e_t
        return self._tex_state(e_tex)

    # .......................................................... shading ...
    def shade(self, view: View, lights) -> RenderResult:
        """All components of one view under ``lights`` (see :func:`emitter_samples`)."""
        return self.shade_views([view], lights)[0]

    def shade_views(self, views: list[View], lights) -> list[RenderResult]:
        """All components of several views under the same lights.

        The subsurface term is view independent up to ``Ft(eta, wo)``: its
        irradiance and integral are computed once for all views.
        """
        emitters = emitter_samples(lights, self.options)
        mode = self.options.subsurface
        m = self.subsurface_exitance(views, emitters) if mode in ("hierarchical", "texture") else None
        out = []
        for k, view in enumerate(views):
            surface, brdf = self._direct(view, emitters)
            if m is not None:
                sss = view.ft_o[:, None] * m[k]
            elif mode == "brdf":
                sss = brdf
            else:
                sss = np.zeros_like(brdf)
            out.append(self.to_images(view, surface, sss, brdf))
        return out

    def shade_radiance(self, views: list[View], lights) -> list[np.ndarray]:
        """The radiance images alone, (H, W, 3) float32 per view: ``shade_views(views, lights)[k].radiance``.

        Equal to it bit for bit; in the ``"texture"`` mode the subsurface
        lookup, the ``Ft(wo)`` factor and the splat are one kernel and no
        component images are made (the virtual dome's path).
        """
        mode = self.options.subsurface
        if mode not in ("hierarchical", "texture"):
            return [r.radiance for r in self.shade_views(views, lights)]
        emitters = emitter_samples(lights, self.options)
        if mode == "texture":
            m_tex = np.ascontiguousarray(self._texture_diffusion(self.transmitted_irradiance(emitters)))
            m_list = [None] * len(views)
        else:
            m_tex = np.zeros((1, 1, 3))
            m_list = self.subsurface_exitance(views, emitters)
        out = []
        for view, m in zip(views, m_list):
            surface, _ = self._direct(view, emitters, brdf_factor=False)
            cam = view.camera
            img = np.zeros((cam.height * cam.width, 3), dtype=np.float32)
            _radiance_kernel(np.ascontiguousarray(view.pixel, dtype=np.int64), float(view.weight), surface,
                             np.ascontiguousarray(view.ft_o, dtype=np.float64),
                             np.ascontiguousarray(view.uv, dtype=np.float64), m_tex,
                             np.zeros((0, 3)) if m is None else np.ascontiguousarray(m, dtype=np.float64),
                             m is None, img)
            out.append(img.reshape(cam.height, cam.width, 3))
        return out

    def _shading_args(self):
        opts = self.options
        return (self._tables.tables, self._tables.space == "cube-root", opts.interpolation == "trilinear", self.eta,
                bool(opts.surface_fresnel), bool(opts.surface))

    def _direct(self, view: View, emitters, *, brdf_factor: bool = True):
        """Surface term and BRDF-approximation term at the view's samples, (N, 3) each.

        Without ``brdf_factor`` the second is the irradiance sum ``sum Ft(wi) E / pi``, not yet times ``Ft(wo) Rd``.
        """
        n = view.n
        surface = np.zeros((n, 3))
        brdf = np.zeros((n, 3))
        where, value, is_point = self._light_arrays(emitters)
        tables, cube, interp, eta, fresnel_surface, do_surface = self._shading_args()
        _direct_view_kernel(view.position, view.normal, view.gnormal, view.frame, view.wo_local,
                            np.ascontiguousarray(view.weights, dtype=np.float32), where, value, is_point,
                            *self._embree_args(), tables, cube, interp, eta, fresnel_surface, do_surface, surface,
                            brdf)
        if brdf_factor:
            brdf *= view.ft_o[:, None] * view.rd
        return surface, brdf

    def to_images(self, view: View, surface, subsurface, brdf) -> RenderResult:
        """Splat per-sample components into (H, W, 3) images (box filter over the pixel's samples)."""
        cam = view.camera
        npx = cam.width * cam.height
        pixel = np.ascontiguousarray(view.pixel, dtype=np.int64)

        def img(values):
            out = np.zeros((npx, 3), dtype=np.float64)
            _splat_kernel(pixel, np.ascontiguousarray(values, dtype=np.float64), out)
            return (out * view.weight).reshape(cam.height, cam.width, 3).astype(np.float32)

        s, ss, b = img(surface), img(subsurface), img(brdf)
        cov = (np.bincount(pixel, minlength=npx) * view.weight).reshape(cam.height, cam.width).astype(np.float32)
        return RenderResult(radiance=s + ss, surface=s, subsurface=ss, brdf=b, coverage=cov)

    def render(self, camera: Camera, lights) -> RenderResult:
        """Render one image: trace, shade, splat.

        In the ``"brdf"`` and ``"none"`` subsurface modes the whole render is
        one fused kernel (:func:`_direct_image_kernel`); its images equal
        ``shade(view(camera), lights)``.
        """
        if self.options.subsurface not in ("brdf", "none"):
            return self.shade(self.view(camera), lights)
        where, value, is_point = self._light_arrays(emitter_samples(lights, self.options))
        spp, m = self._grid(None)
        raster = self.caster.camera_raster(camera, samples_per_side=m)
        if raster is None:  # a triangle crosses the camera's plane: the View path ray casts
            return self.shade(self.view(camera), lights)
        w, h = camera.width, camera.height
        radiance, surface, subsurface, brdf = (np.zeros((h, w, 3), np.float32) for _ in range(4))
        coverage = np.zeros((h, w), np.float32)
        tables, cube, interp, eta, fresnel_surface, do_surface = self._shading_args()
        args = (max(1, min(numba.get_num_threads(), raster.n_bands)), *raster.arrays()[:5], raster.band, raster.n_bands, w, h, m, raster.sxs, raster.sys_, camera.center,
                sample_ray_matrix(camera), fixed_origin_constants(self.caster._tri, camera.center), *self._mesh_arrays,
                *self._map_arrays, eta, where, value, is_point, *self._embree_args(), tables, cube, interp,
                fresnel_surface, do_surface, self.options.subsurface == "brdf", radiance, surface, subsurface, brdf,
                coverage)
        with numba.parallel_chunksize(1):  # the face fills some bands more than others: deal bands out one by one
            _direct_image_kernel(*args)
        if not coverage.any():
            raise GeometryError(f"camera '{camera.name}' sees no part of the face")
        return RenderResult(radiance=radiance, surface=surface, subsurface=subsurface, brdf=brdf, coverage=coverage)


def _texture(a: np.ndarray) -> np.ndarray:
    """A map as the kernels read it: C-contiguous (H, W, C), float64 if it is float64, else float32."""
    a = np.asarray(a)
    if a.ndim == 2:
        a = a[..., None]
    return np.ascontiguousarray(a, dtype=np.float64 if a.dtype == np.float64 else np.float32)
