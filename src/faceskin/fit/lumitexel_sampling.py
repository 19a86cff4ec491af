"""What a camera sees of each surfel, and the filtered pixel values a lumitexel sample is made of.

:func:`camera_status` runs the per-camera tests of
:mod:`faceskin.fit.lumitexels` ("Which samples a surfel gets", 1-4: facing,
in frame, unoccluded, clean footprint) and gives each surfel's projection and
filter width; :func:`bad_pixels` marks an image's NaN / Inf and saturated
pixels; :func:`sample_image` filters an image at the projected points
(``"bilinear"``, or ``"box"``: the exact area mean over the surfel's
footprint through a summed-area table), and :func:`bilinear_samples` is the
fused bilinear kernel that also counts the bad taps and makes ``fr_cos``.
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.raycast import RayCaster

__all__ = ["CAM_OK", "EDGE", "EDGE_FACTOR", "NOT_FACING", "OCCLUDED", "OUT_OF_FRAME", "bad_pixels",
           "bilinear_samples", "camera_status", "sample_image"]

EDGE_FACTOR = 2.0
"""Footprint test: a read pixel must see the surface within this many pixel footprints (over cos_o) of the surfel."""
_MIN_COS_EDGE = 0.1

NOT_FACING, OUT_OF_FRAME, OCCLUDED, EDGE, CAM_OK = 0, 1, 2, 3, 4
"""Camera status of a surfel (:func:`camera_status`), the first test it fails; ``CAM_OK``: a sample per lit light."""


def camera_status(cam, caster: RayCaster, pos, nrm, hn, area, *, filter: str, depth_tol: float):
    """Per surfel: the camera's status code (``NOT_FACING`` ... ``CAM_OK``), projected (x, y) and filter width (pixels).

    The tests of :mod:`faceskin.fit.lumitexels` ("Which samples a surfel gets",
    1-4) in order: facing, in frame, unoccluded, clean footprint.
    """
    n = pos.shape[0]
    status = np.full(n, NOT_FACING, dtype=np.int8)
    xy = np.full((n, 2), np.nan)
    width = np.ones(n)
    to_c = cam.center[None] - pos
    dist = np.linalg.norm(to_c, axis=1)
    wo = to_c / dist[:, None]
    cos_o = np.einsum("ij,ij->i", nrm, wo)
    facing = (cos_o > 0) & (np.einsum("ij,ij->i", hn, wo) > 0)
    idx = np.flatnonzero(facing)
    if idx.size == 0:
        return status, xy, width
    p_xy, z = cam.project(pos[idx])
    fx = float(cam.K[0, 0])
    px_mm = z / fx  # footprint of one pixel at the surfel's depth, mm
    if filter == "box":
        w = np.maximum(1.0, np.sqrt(area[idx] * np.clip(cos_o[idx], 0.0, 1.0)) / np.maximum(px_mm, 1e-12))
    else:
        w = np.ones(idx.size)
    half = 0.5 * w
    inside = ((z > 0) & (p_xy[:, 0] >= half) & (p_xy[:, 0] <= cam.width - half)
              & (p_xy[:, 1] >= half) & (p_xy[:, 1] <= cam.height - half))
    status[idx] = OUT_OF_FRAME
    xy[idx] = p_xy
    width[idx] = w
    idx_in = idx[inside]
    if idx_in.size == 0:
        return status, xy, width
    # depth test: the camera's ray towards the surfel must hit the surface first at the surfel
    t, face, _ = caster.intersect(np.broadcast_to(cam.center, (idx_in.size, 3)), -wo[idx_in])
    seen = (face >= 0) & (np.abs(t - dist[idx_in]) <= depth_tol)
    status[idx_in] = np.where(seen, EDGE, OCCLUDED)
    idx_seen = idx_in[seen]
    if idx_seen.size == 0:
        return status, xy, width
    # footprint test: every pixel the filter reads must see the same surface
    o, d = cam.pixel_rays()
    t_px, face_px, _ = caster.intersect(o, d)
    hit_px = np.where((face_px >= 0)[:, None], o + np.where(np.isfinite(t_px), t_px, 0.0)[:, None] * d, np.nan)
    hit_px = hit_px.reshape(cam.height, cam.width, 3)
    px_full = np.zeros(n)
    px_full[idx] = px_mm
    radius = (EDGE_FACTOR * px_full[idx_seen] * width[idx_seen] / np.maximum(cos_o[idx_seen], _MIN_COS_EDGE)
              + depth_tol)
    worst = _footprint_distance(hit_px, xy[idx_seen], width[idx_seen], pos[idx_seen])
    clean = worst <= radius
    status[idx_seen[clean]] = CAM_OK
    return status, xy, width


@numba.njit(cache=True)
def _footprint_distance(hit_px, xy, width, pos):  # pragma: no cover - numba kernel
    """Largest distance from each surfel to the surface points seen by the pixels its filter reads.

    Bilinear (width 1): the four taps; box: the pixels at the box's corners
    and centre. A pixel that sees nothing counts as infinitely far.
    """
    h, w = hit_px.shape[0], hit_px.shape[1]
    out = np.empty(xy.shape[0])
    for m in range(xy.shape[0]):
        half = 0.5 * width[m]
        if width[m] <= 1.0:
            c0 = min(max(int(np.floor(xy[m, 0] - 0.5)), 0), w - 1)
            r0 = min(max(int(np.floor(xy[m, 1] - 0.5)), 0), h - 1)
            c1, r1 = min(c0 + 1, w - 1), min(r0 + 1, h - 1)
        else:
            c0 = min(max(int(np.floor(xy[m, 0] - half)), 0), w - 1)
            r0 = min(max(int(np.floor(xy[m, 1] - half)), 0), h - 1)
            c1 = min(max(int(np.ceil(xy[m, 0] + half)) - 1, 0), w - 1)
            r1 = min(max(int(np.ceil(xy[m, 1] + half)) - 1, 0), h - 1)
        cc = min(max(int(np.floor(xy[m, 0])), 0), w - 1)
        rc = min(max(int(np.floor(xy[m, 1])), 0), h - 1)
        worst = 0.0
        for k in range(5):
            if k == 0:
                r, c = r0, c0
            elif k == 1:
                r, c = r0, c1
            elif k == 2:
                r, c = r1, c0
            elif k == 3:
                r, c = r1, c1
            else:
                r, c = rc, cc
            dx = hit_px[r, c, 0] - pos[m, 0]
            dy = hit_px[r, c, 1] - pos[m, 1]
            dz = hit_px[r, c, 2] - pos[m, 2]
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            if not np.isfinite(d):
                d = np.inf
            worst = max(worst, d)
        out[m] = worst
    return out


def bad_pixels(img: np.ndarray, sat_level: float, flag, cam, key) -> np.ndarray:
    """(H, W) uint8: bit 0 NaN / Inf in any channel, bit 1 saturated or flagged."""
    if img.shape != (cam.height, cam.width, 3):
        raise InputError(f"image {key} must be {(cam.height, cam.width, 3)} for camera {cam.name!r}, got {img.shape}")
    bad = (~np.isfinite(img).all(axis=2)).astype(np.uint8)
    with np.errstate(invalid="ignore"):
        sat = (img >= sat_level).any(axis=2)
    if flag is not None:
        f = np.asarray(flag)
        if f.shape != (cam.height, cam.width) or f.dtype != bool:
            raise InputError(f"flags[{key}] must be a ({cam.height}, {cam.width}) bool mask, got {f.shape} {f.dtype}")
        sat |= f
    bad |= sat.astype(np.uint8) << 1
    return bad


def sample_image(img, bad, xy, width, filter):  # noqa: A002 (the image filter)
    """The image filtered at pixel points ``xy`` (M, 2), box width ``width`` (M,) pixels.

    Returns the values (M, 3) and a status (M,): 0 good, 1 NaN, 2 saturated.
    """
    m = xy.shape[0]
    out = np.zeros((m, 3))
    status = np.zeros(m, dtype=np.int8)
    img = np.ascontiguousarray(img, dtype=np.float32)
    xy = np.ascontiguousarray(xy)
    if filter == "bilinear":
        _bilinear_kernel(img, bad, xy, out, status)
    else:
        clean = np.where(bad[:, :, None] > 0, 0.0, img.astype(np.float64))
        sat_img = np.concatenate([clean, ((bad & 1) > 0)[:, :, None], ((bad & 2) > 0)[:, :, None]], axis=2)
        sat = np.zeros((img.shape[0] + 1, img.shape[1] + 1, 5))
        sat[1:, 1:] = sat_img.cumsum(0).cumsum(1)
        _box_kernel(sat, xy, np.ascontiguousarray(width), out, status)
    return out, status


@numba.njit(cache=True)
def bilinear_samples(img, bad, ok, lit, xy, pos, lp, intensity, n_nan, n_sat, n_samples, got, out_surfel,
                      out_fr):  # pragma: no cover - numba kernel
    """One image's samples of the surfels ``ok`` that light ``lit`` reaches: bilinear, counted, ``fr_cos``.

    The fused form of :func:`sample_image` (bilinear) and the sample
    arithmetic of the extraction: per surfel, a NaN / Inf or saturated tap is counted
    (``n_nan``, ``n_sat``) and left out; otherwise ``fr_cos = L d^2 / I``
    (float64, then float32) goes to ``out_surfel`` / ``out_fr``. Returns the
    number of samples written and of NaN and saturated taps.
    """
    m = 0
    c_nan = 0
    c_sat = 0
    v = np.empty(3)
    for i in range(ok.size):
        j = ok[i]
        if not lit[j]:
            continue
        st = _bilinear_at(img, bad, xy[j, 0], xy[j, 1], v)
        if st == 1:
            n_nan[j] += 1
            c_nan += 1
            continue
        if st == 2:
            n_sat[j] += 1
            c_sat += 1
            continue
        n_samples[j] += 1
        got[j] = True
        dx, dy, dz = lp[0] - pos[j, 0], lp[1] - pos[j, 1], lp[2] - pos[j, 2]
        d2 = dx * dx + dy * dy + dz * dz
        for k in range(3):
            out_fr[m, k] = np.float32(v[k] * d2 / intensity[k])
        out_surfel[m] = j
        m += 1
    return m, c_nan, c_sat


@numba.njit(cache=True, inline="always")
def _bilinear_at(img, bad, px, py, v):  # pragma: no cover - numba kernel
    """Bilinear interpolation at pixel coordinates ``(px, py)`` (centres at integer + 0.5) into ``v`` (3,).

    Returns 0 (good), 1 (a NaN / Inf tap) or 2 (a saturated or flagged tap);
    the caller keeps the point in ``[0.5, W - 0.5] x [0.5, H - 0.5]``.
    """
    h, w = bad.shape
    x = px - 0.5
    y = py - 0.5
    c0 = min(max(int(np.floor(x)), 0), w - 1)
    r0 = min(max(int(np.floor(y)), 0), h - 1)
    c1, r1 = min(c0 + 1, w - 1), min(r0 + 1, h - 1)
    fx = min(max(x - c0, 0.0), 1.0)
    fy = min(max(y - r0, 0.0), 1.0)
    f = bad[r0, c0] | bad[r0, c1] | bad[r1, c0] | bad[r1, c1]
    if f & 1:
        return 1
    if f & 2:
        return 2
    for k in range(3):
        v[k] = ((1.0 - fy) * ((1.0 - fx) * img[r0, c0, k] + fx * img[r0, c1, k])
                + fy * ((1.0 - fx) * img[r1, c0, k] + fx * img[r1, c1, k]))
    return 0


@numba.njit(cache=True)
def _bilinear_kernel(img, bad, xy, out, status):  # pragma: no cover - numba kernel
    """:func:`_bilinear_at` at every point of ``xy``."""
    v = np.empty(3)
    for m in range(xy.shape[0]):
        st = _bilinear_at(img, bad, xy[m, 0], xy[m, 1], v)
        status[m] = st
        if st == 0:
            out[m, 0], out[m, 1], out[m, 2] = v[0], v[1], v[2]


@numba.njit(cache=True)
def _sat_at(sat, x, y, k):  # pragma: no cover - numba kernel
    """Bilinear lookup of a summed-area table at continuous (x, y): exact for piecewise-constant pixels."""
    hp, wp = sat.shape[0] - 1, sat.shape[1] - 1
    x = min(max(x, 0.0), float(wp))
    y = min(max(y, 0.0), float(hp))
    c0 = min(int(np.floor(x)), wp - 1)
    r0 = min(int(np.floor(y)), hp - 1)
    fx, fy = x - c0, y - r0
    return ((1.0 - fy) * ((1.0 - fx) * sat[r0, c0, k] + fx * sat[r0, c0 + 1, k])
            + fy * ((1.0 - fx) * sat[r0 + 1, c0, k] + fx * sat[r0 + 1, c0 + 1, k]))


@numba.njit(cache=True)
def _box_kernel(sat, xy, width, out, status):  # pragma: no cover - numba kernel
    """Mean of the image over the box ``xy +- width / 2`` (pixel units), from its summed-area table."""
    for m in range(xy.shape[0]):
        half = 0.5 * width[m]
        x0, x1 = xy[m, 0] - half, xy[m, 0] + half
        y0, y1 = xy[m, 1] - half, xy[m, 1] + half
        area = (x1 - x0) * (y1 - y0)
        vals = np.empty(5)
        for k in range(5):
            vals[k] = _sat_at(sat, x1, y1, k) - _sat_at(sat, x0, y1, k) - _sat_at(sat, x1, y0, k) + _sat_at(sat, x0, y0, k)
        if vals[3] > 1e-9 * area:
            status[m] = 1
            continue
        if vals[4] > 1e-9 * area:
            status[m] = 2
            continue
        for k in range(3):
            out[m, k] = vals[k] / area
