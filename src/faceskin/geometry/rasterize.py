"""Exact z-buffer rasterisation of a triangle mesh seen by a pinhole camera: the face behind every pixel sample.

The ray through a pixel sample (:mod:`faceskin.geometry.camera_rays`) hits a
triangle exactly when the sample lies in the triangle's projection, and the
first hit is the one with the largest ``1 / depth``. So primary visibility,
the question :meth:`faceskin.geometry.raycast.RayCaster.camera_faces` answers,
is solved in float64 without tracing:

1. :func:`camera_raster` projects the vertices (``K [R | t] p``), bounds each
   triangle in sample indices and bins the triangles into bands of
   ``BAND * m`` sample rows (CSR: :class:`CameraRaster`). It returns None
   where a triangle crosses the camera's plane (its projection is unbounded:
   the caller ray casts instead).
2. :func:`raster_band` z-buffers one band into caller-owned buffers (a numba
   kernel, also called from the renderer's fused kernel); :func:`raster_faces`
   runs every band, on a thread pool if asked.

Edge rule (watertight): the edge functions
``E(p) = (x_hi - x_lo)(p_y - y_lo) - (y_hi - y_lo)(p_x - x_lo)`` take each
edge's vertices in index order (``lo < hi``), so the two triangles of a shared
edge compute the same value; a sample with ``E = 0`` goes to the triangle on
the edge's positive side, hence to exactly one of them. Depth: ``1/w``
interpolated with the screen barycentrics ``E_k / sum E``
(perspective-correct), larger is nearer. The result equals per-sample ray
casting up to ties (a sample within ~1e-12 pixel of an edge, or two triangles
at the same depth).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.camera_rays import sample_positions
from faceskin.model.calibration import Camera

__all__ = ["BAND", "CameraRaster", "camera_raster", "raster_band", "raster_faces"]

BAND = 16
"""Pixel rows per rasterisation band (one task of :func:`raster_faces`, one unit of the renderer's fused kernel)."""


@dataclass(eq=False)
class CameraRaster:
    """Set-up of the z-buffer rasterisation of one pinhole camera (:func:`camera_raster`).

    Attributes
    ----------
    proj : (V, 3) float64 ndarray
        Vertices in pixel coordinates ``(x, y)`` and homogeneous depth ``w`` of ``K [R | t] p``.
    faces : (F, 3) int64 ndarray
    box : (F, 4) int64 ndarray
        Sample-index bounding box ``x0, x1, y0, y1`` of each triangle (empty: ``x0 > x1``).
    band_start : (n_bands + 1,) int64 ndarray
    band_tris : int64 ndarray
        Triangles overlapping band ``b``: ``band_tris[band_start[b]:band_start[b + 1]]``.
    sxs, sys_ : float64 ndarray
        Sample positions along x and y (:func:`~faceskin.geometry.camera_rays.sample_positions`).
    band : int
        Sample rows per band (``BAND * samples_per_side``).
    n_bands : int
    width, height : int
        The camera's image size, pixels.
    samples_per_side : int
        ``m``: an ``m x m`` grid of samples per pixel.
    """

    proj: np.ndarray
    faces: np.ndarray
    box: np.ndarray
    band_start: np.ndarray
    band_tris: np.ndarray
    sxs: np.ndarray
    sys_: np.ndarray
    band: int
    n_bands: int
    width: int
    height: int
    samples_per_side: int

    def arrays(self) -> tuple:
        """``proj, faces, box, band_start, band_tris, sxs, sys_``: the arrays :func:`raster_band` takes first."""
        return self.proj, self.faces, self.box, self.band_start, self.band_tris, self.sxs, self.sys_


def camera_raster(vertices: np.ndarray, faces: np.ndarray, camera: Camera, *,
                  samples_per_side: int = 1) -> CameraRaster | None:
    """Project a mesh into a camera and bin its triangles by band of sample rows.

    Parameters
    ----------
    vertices : (V, 3) array_like, mm
    faces : (F, 3) int array_like
    camera : Camera
    samples_per_side : int, keyword-only
        ``m``: an ``m x m`` grid of samples per pixel (default 1: the pixel centre).

    Returns
    -------
    CameraRaster or None
        None where a triangle crosses the camera's plane (vertices on both
        sides of it, or projections too large to represent): then the samples
        must be ray cast. Band ``b`` covers pixel rows ``b * BAND .. (b + 1) * BAND - 1``.
    """
    if not isinstance(camera, Camera):
        raise InputError(f"camera_raster needs a Camera, got {type(camera).__name__}")
    m = int(samples_per_side)
    if m < 1:
        raise InputError(f"samples_per_side must be >= 1, got {samples_per_side}")
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
        raise InputError(f"vertices and faces must have shapes (V, 3) and (F, 3), got {vertices.shape} and "
                         f"{faces.shape}")
    w, h = camera.width, camera.height
    proj_m = camera.K @ np.column_stack([camera.R, camera.t])  # (3, 4): world -> homogeneous pixel
    proj = np.empty((vertices.shape[0], 3))
    _project_kernel(vertices, proj_m, proj)
    box = np.empty((faces.shape[0], 4), dtype=np.int64)
    if _setup_kernel(proj, faces, w, h, m, box):
        return None
    n_bands = -(-h // BAND)
    band = BAND * m
    spans = np.clip(box[:, 3] // band - box[:, 2] // band + 1, 0, None)[box[:, 0] <= box[:, 1]]
    band_start = np.zeros(n_bands + 1, dtype=np.int64)
    band_tris = np.empty(int(spans.sum()), dtype=np.int64)
    _band_bins_kernel(box, band, n_bands, band_start, band_tris)
    return CameraRaster(proj, faces, box, band_start, band_tris, sample_positions(w, m), sample_positions(h, m),
                        band, n_bands, w, h, m)


def raster_faces(raster: CameraRaster, *, n_threads: int = 1) -> np.ndarray:
    """The face seen by every pixel sample of a :class:`CameraRaster`.

    Parameters
    ----------
    raster : CameraRaster
    n_threads : int, keyword-only
        Threads rasterising bands in parallel (default 1).

    Returns
    -------
    (H * W * m * m,) int32 ndarray
        Face index per sample, ``-1`` where the ray misses; ordered by pixel
        (row-major), then ``ky``, then ``kx``.
    """
    w, h, m = raster.width, raster.height, raster.samples_per_side
    out = np.empty(w * h * m * m, dtype=np.int32)

    def run(s: slice):
        _raster_kernel(*raster.arrays(), w, h, m, raster.band, s.start, s.stop, out)

    slices = [slice(i, i + 1) for i in range(raster.n_bands)]
    if n_threads > 1 and raster.n_bands > 1:
        with ThreadPoolExecutor(n_threads) as pool:
            list(pool.map(run, slices))
    else:
        run(slice(0, raster.n_bands))
    return out


@numba.njit(cache=True, nogil=True)
def _project_kernel(vertices, proj_m, proj):  # pragma: no cover - numba kernel
    """Pixel position ``(x, y)`` and homogeneous depth ``w`` (> 0 in front) of every vertex."""
    for i in range(vertices.shape[0]):
        x, y, z = vertices[i, 0], vertices[i, 1], vertices[i, 2]
        hx = proj_m[0, 0] * x + proj_m[0, 1] * y + proj_m[0, 2] * z + proj_m[0, 3]
        hy = proj_m[1, 0] * x + proj_m[1, 1] * y + proj_m[1, 2] * z + proj_m[1, 3]
        hw = proj_m[2, 0] * x + proj_m[2, 1] * y + proj_m[2, 2] * z + proj_m[2, 3]
        inv = 1.0 / hw if hw != 0.0 else np.inf  # w <= 0: not in front, the triangle setup skips or casts it
        proj[i, 0] = hx * inv
        proj[i, 1] = hy * inv
        proj[i, 2] = hw


@numba.njit(cache=True, nogil=True)
def _setup_kernel(proj, faces, width, height, m, box):  # pragma: no cover - numba kernel
    """Sample-index bounding box ``(X0, X1, Y0, Y1)`` of each triangle (``X0 > X1``: nothing to draw).

    Returns the number of triangles with vertices on both sides of the
    camera's plane (``w > 0`` and ``w <= 0``) or unrepresentable projections.
    """
    n_cross = 0
    xmax_s, ymax_s = width * m, height * m
    for f in range(faces.shape[0]):
        box[f, 0], box[f, 1], box[f, 2], box[f, 3] = 0, -1, 0, -1
        i0, i1, i2 = faces[f, 0], faces[f, 1], faces[f, 2]
        n_front = (proj[i0, 2] > 0.0) + (proj[i1, 2] > 0.0) + (proj[i2, 2] > 0.0)
        if n_front == 0:  # behind the camera: no ray (t > 0) reaches it
            continue
        if n_front < 3:
            n_cross += 1
            continue
        x0, y0, x1, y1, x2, y2 = proj[i0, 0], proj[i0, 1], proj[i1, 0], proj[i1, 1], proj[i2, 0], proj[i2, 1]
        area = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
        if not np.isfinite(area):
            n_cross += 1
            continue
        if area == 0.0:  # seen edge-on
            continue
        lo_x = min(x0, x1, x2) * m - 0.5
        hi_x = max(x0, x1, x2) * m - 0.5
        lo_y = min(y0, y1, y2) * m - 0.5
        hi_y = max(y0, y1, y2) * m - 0.5
        bx0 = max(0, int(np.floor(max(lo_x, -1.0))))
        bx1 = min(xmax_s - 1, int(np.ceil(min(hi_x, float(xmax_s)))))
        by0 = max(0, int(np.floor(max(lo_y, -1.0))))
        by1 = min(ymax_s - 1, int(np.ceil(min(hi_y, float(ymax_s)))))
        if bx0 <= bx1 and by0 <= by1:
            box[f, 0], box[f, 1], box[f, 2], box[f, 3] = bx0, bx1, by0, by1
    return n_cross


@numba.njit(cache=True, nogil=True)
def _raster_kernel(proj, faces, box, band_start, band_tris, sxs, sys_, width, height, m, band, b0, b1,
                   out):  # pragma: no cover - numba kernel
    """Z-buffer bands ``b0 .. b1 - 1`` (``band`` sample rows each) and write the face of every sample.

    Edge functions ``E(p) = (x_hi - x_lo)(p_y - y_lo) - (y_hi - y_lo)(p_x - x_lo)``
    use the edge's vertices in index order (``lo < hi``), so both triangles of
    a shared edge compute the same value; a sample with ``E = 0`` goes to the
    triangle on the edge's positive side. Depth: ``1/w`` interpolated with the
    screen barycentrics ``E_k / sum E`` (perspective-correct), larger is nearer.
    Each row of a triangle is scanned only over the span its three edge
    inequalities allow (solved for ``x``, one sample of margin each side); the
    exact test above decides every sample of the span.
    """
    mw = width * m
    spp = m * m
    zbuf = np.empty(band * mw)
    fbuf = np.empty(band * mw, dtype=np.int32)
    for b in range(b0, b1):
        ya = b * band
        yb = raster_band(proj, faces, box, band_start, band_tris, sxs, sys_, width, height, m, band, b, zbuf, fbuf)
        for y in range(ya, yb + 1):
            row = y // m
            ky = y - row * m
            src = (y - ya) * mw
            dst = row * width * spp + ky * m
            for col in range(width):
                for kx in range(m):
                    out[dst + col * spp + kx] = fbuf[src + col * m + kx]


@numba.njit(cache=True, nogil=True)
def raster_band(proj, faces, box, band_start, band_tris, sxs, sys_, width, height, m, band, b, zbuf,
                fbuf):  # pragma: no cover - numba kernel
    """Z-buffer band ``b``: sample rows ``b * band .. `` (the return value, inclusive) into ``fbuf``.

    ``fbuf[(y - b * band) * width * m + x]`` is the face seen by sample
    column ``x`` of sample row ``y`` (-1: none); ``zbuf`` is scratch of the
    same size. The edge and depth rules of the module docstring.
    """
    mw = width * m
    ya = b * band
    yb = min(ya + band, height * m) - 1
    if ya > yb:
        return yb
    zbuf[:] = 0.0
    fbuf[:] = -1
    for k in range(band_start[b], band_start[b + 1]):
        f = band_tris[k]
        bx0, bx1, by0, by1 = box[f, 0], box[f, 1], box[f, 2], box[f, 3]
        v0, v1, v2 = faces[f, 0], faces[f, 1], faces[f, 2]
        x0, y0, x1, y1, x2, y2 = proj[v0, 0], proj[v0, 1], proj[v1, 0], proj[v1, 1], proj[v2, 0], proj[v2, 1]
        s_area = 1.0 if (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0) > 0.0 else -1.0
        # edge k is opposite vertex k: (v1, v2), (v2, v0), (v0, v1), each taken in index order
        ex0, ey0, xl0, yl0, sg0 = _canonical_edge(proj, v1, v2)
        ex1, ey1, xl1, yl1, sg1 = _canonical_edge(proj, v2, v0)
        ex2, ey2, xl2, yl2, sg2 = _canonical_edge(proj, v0, v1)
        iw0, iw1, iw2 = 1.0 / proj[v0, 2], 1.0 / proj[v1, 2], 1.0 / proj[v2, 2]
        s0, s1, s2 = s_area * sg0, s_area * sg1, s_area * sg2
        for y in range(max(by0, ya), min(by1, yb) + 1):
            py = sys_[y]
            r0 = ex0 * (py - yl0)
            r1 = ex1 * (py - yl1)
            r2 = ex2 * (py - yl2)
            base = (y - ya) * mw
            lo, hi = float(bx0), float(bx1)
            lo, hi = _edge_span(s0 * r0, s0 * ey0, xl0, m, lo, hi)
            lo, hi = _edge_span(s1 * r1, s1 * ey1, xl1, m, lo, hi)
            lo, hi = _edge_span(s2 * r2, s2 * ey2, xl2, m, lo, hi)
            for x in range(int(lo), int(hi) + 1):
                px = sxs[x]
                c0 = r0 - ey0 * (px - xl0)
                c1 = r1 - ey1 * (px - xl1)
                c2 = r2 - ey2 * (px - xl2)
                if ((s0 * c0 > 0.0) or (c0 == 0.0 and s0 > 0.0)) and ((s1 * c1 > 0.0) or (c1 == 0.0 and s1 > 0.0)) \
                        and ((s2 * c2 > 0.0) or (c2 == 0.0 and s2 > 0.0)):
                    e0, e1, e2 = sg0 * c0, sg1 * c1, sg2 * c2
                    inv_w = (e0 * iw0 + e1 * iw1 + e2 * iw2) / (e0 + e1 + e2)
                    j = base + x
                    if inv_w > zbuf[j]:
                        zbuf[j] = inv_w
                        fbuf[j] = f
    return yb


@numba.njit(cache=True, nogil=True, inline="always")
def _edge_span(sr, sey, xl, m, lo, hi):
    """Narrow the sample range ``[lo, hi]`` of a row to where ``sr - sey (p_x - xl) >= 0`` (one sample of margin)."""
    if sey > 0.0:  # p_x <= xl + sr / sey
        bound = ((xl + sr / sey) * m - 0.5) + 1.0
        if bound < hi:
            hi = np.floor(bound)
    elif sey < 0.0:  # p_x >= xl + sr / sey
        bound = ((xl + sr / sey) * m - 0.5) - 1.0
        if bound > lo:
            lo = np.ceil(bound)
    elif sr < 0.0:
        hi = lo - 1.0
    return lo, hi


@numba.njit(cache=True, nogil=True)
def _band_bins_kernel(box, band, n_bands, band_start, band_tris):  # pragma: no cover - numba kernel
    """Triangles of each band of ``band`` sample rows (``band_start``: (n_bands + 1,), zeros in; CSR out)."""
    for f in range(box.shape[0]):
        if box[f, 0] <= box[f, 1]:
            for b in range(box[f, 2] // band, box[f, 3] // band + 1):
                band_start[b + 1] += 1
    for b in range(n_bands):
        band_start[b + 1] += band_start[b]
    cursor = band_start[:-1].copy()
    for f in range(box.shape[0]):
        if box[f, 0] <= box[f, 1]:
            for b in range(box[f, 2] // band, box[f, 3] // band + 1):
                band_tris[cursor[b]] = f
                cursor[b] += 1


@numba.njit(cache=True, nogil=True, inline="always")
def _canonical_edge(proj, a, c):
    """Edge ``(a, c)`` taken from its lower to its higher vertex index: ``(dx, dy, x_lo, y_lo, +-1)``."""
    if a < c:
        return proj[c, 0] - proj[a, 0], proj[c, 1] - proj[a, 1], proj[a, 0], proj[a, 1], 1.0
    return proj[a, 0] - proj[c, 0], proj[a, 1] - proj[c, 1], proj[c, 0], proj[c, 1], -1.0


