"""Rusinkiewicz half/difference coordinates and the MERL BRDF binning.

Directions are unit vectors in the local shading frame (normal = +z, tangent
= +x), pointing away from the surface: ``wi`` towards the light, ``wo``
towards the viewer.

Half/diff coordinates (Rusinkiewicz 1998): the half vector
``h = normalize(wi + wo)`` has polar angles ``(theta_h, phi_h)``; the
"difference" vector is ``wi`` expressed in a frame where ``h`` is the pole:
``d = R_y(-theta_h) R_z(-phi_h) wi`` with polar angles ``(theta_d, phi_d)``.

MERL layout (Matusik et al. 2003, ``BRDFRead.cpp``): 90 ``theta_h`` bins with
a square-root mapping ``i = floor(90 sqrt(theta_h / (pi/2)))``, 90 ``theta_d``
bins ``j = floor(90 theta_d / (pi/2))``, 180 ``phi_d`` bins over ``[0, pi)``
(reciprocity: ``phi_d < 0 -> phi_d + pi``) ``k = floor(180 phi_d / pi)``; flat
index ``k + 180 j + 180 * 90 i`` into each colour channel of 1,458,000 samples.
The bin centre of ``(i, j, k)`` is at continuous coordinate ``(i, j, k) + 0.5``.

The kernels are numba functions (``cache=True``) so that the BRDF gather in
:mod:`faceskin.model.brdf` can fuse the index computation with the lookup.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from faceskin.errors import InputError

N_THETA_H = 90
N_THETA_D = 90
N_PHI_D = 180
N_SAMPLES = N_THETA_H * N_THETA_D * N_PHI_D  # 1,458,000
HALF_PI = 0.5 * math.pi


# ---------------------------------------------------------------- kernels ---

__all__ = [
    "N_PHI_D", "N_SAMPLES", "N_THETA_D", "N_THETA_H", "bins_from_merl_index", "continuous_bins_one",
    "directions_from_halfdiff", "half_vector_one", "halfdiff_from_directions", "halfdiff_from_merl_bins", "halfdiff_one", "index_one", "merl_bin_centers",
    "merl_bin_directions", "merl_bin_pair_one", "merl_bins_from_halfdiff", "merl_index", "merl_index_from_bins",
]
"""``*_one``: scalar kernels for other numba kernels (no validation); the rest take and return arrays."""


@numba.njit(cache=True, inline="always")
def half_vector_one(ix, iy, iz, ox, oy, oz):
    """The unit half vector ``(wi + wo) / |wi + wo|`` of one direction pair; ``+z`` where ``wi = -wo``."""
    hx = ix + ox
    hy = iy + oy
    hz = iz + oz
    norm = math.sqrt(hx * hx + hy * hy + hz * hz)
    if norm > 0.0:
        return hx / norm, hy / norm, hz / norm
    return 0.0, 0.0, 1.0  # the half vector is undefined; take the normal


@numba.njit(cache=True, inline="always")
def halfdiff_one(ix, iy, iz, ox, oy, oz):
    """(theta_h, phi_h, theta_d, phi_d) of one direction pair (Rusinkiewicz 1998)."""
    hx, hy, hz = half_vector_one(ix, iy, iz, ox, oy, oz)
    theta_h = math.acos(min(1.0, max(-1.0, hz)))
    phi_h = math.atan2(hy, hx)
    # d = R_y(-theta_h) R_z(-phi_h) wi, the rotations' sines and cosines from h itself (no trigonometry):
    # cos phi_h = hx / r, sin phi_h = hy / r, cos theta_h = hz, sin theta_h = r, r = sqrt(hx^2 + hy^2)
    r = math.sqrt(hx * hx + hy * hy)
    if r > 0.0:
        cp = hx / r
        sp = hy / r
    else:  # h along the normal: phi_h = atan2(0, 0) = 0
        cp = 1.0
        sp = 0.0
    tx = ix * cp + iy * sp
    ty = iy * cp - ix * sp
    tz = iz
    ct = hz
    st = r
    dx = tx * ct - tz * st
    dy = ty
    dz = tz * ct + tx * st
    theta_d = math.acos(min(1.0, max(-1.0, dz)))
    phi_d = math.atan2(dy, dx)
    return theta_h, phi_h, theta_d, phi_d


@numba.njit(cache=True, inline="always")
def continuous_bins_one(theta_h, theta_d, phi_d):
    """Continuous MERL bin coordinates (bin i spans [i, i+1), centre at i + 0.5).

    ``phi_d`` is folded into [0, pi) by reciprocity. Values are not clamped.
    """
    if theta_h <= 0.0:
        ch = 0.0
    else:
        ch = math.sqrt(theta_h / HALF_PI * N_THETA_H * N_THETA_H)
    cd = theta_d / HALF_PI * N_THETA_D
    if phi_d < 0.0:
        phi_d += math.pi
    cp = phi_d / math.pi * N_PHI_D
    return ch, cd, cp


@numba.njit(cache=True, inline="always")
def index_one(ch, cd, cp):
    """Flat MERL index from continuous bin coordinates (floor, then clamp as BRDFRead.cpp)."""
    i = min(max(int(ch), 0), N_THETA_H - 1)
    j = min(max(int(cd), 0), N_THETA_D - 1)
    k = min(max(int(cp), 0), N_PHI_D - 1)
    return k + N_PHI_D * j + N_PHI_D * N_THETA_D * i


@numba.njit(cache=True, inline="always")
def merl_bin_pair_one(b):
    """Local-frame ``(wi, wo)`` at the centre of flat MERL bin ``b``, ``phi_h = 0``.

    The scalar form of :func:`merl_bin_directions` (the construction of
    :func:`directions_from_halfdiff`), for kernels that visit every bin.
    """
    i = b // (N_THETA_D * N_PHI_D)
    rest = b - i * (N_THETA_D * N_PHI_D)
    j = rest // N_PHI_D
    k = rest - j * N_PHI_D
    ah = (i + 0.5) / N_THETA_H
    theta_h = ah * ah * (0.5 * math.pi)
    theta_d = (j + 0.5) / N_THETA_D * (0.5 * math.pi)
    phi_d = (k + 0.5) / N_PHI_D * math.pi
    dx = math.sin(theta_d) * math.cos(phi_d)
    dy = math.sin(theta_d) * math.sin(phi_d)
    dz = math.cos(theta_d)
    ct = math.cos(theta_h)
    st = math.sin(theta_h)
    ix = dx * ct + dz * st
    iy = dy
    iz = dz * ct - dx * st
    hx = st
    hz = ct
    dot = ix * hx + iz * hz
    ox = 2.0 * dot * hx - ix
    oy = -iy
    oz = 2.0 * dot * hz - iz
    return ix, iy, iz, ox, oy, oz


@numba.njit(cache=True)
def _merl_index_kernel(wi, wo, out):
    for n in range(wi.shape[0]):
        th, _, td, pd = halfdiff_one(wi[n, 0], wi[n, 1], wi[n, 2], wo[n, 0], wo[n, 1], wo[n, 2])
        ch, cd, cp = continuous_bins_one(th, td, pd)
        out[n] = index_one(ch, cd, cp)


@numba.njit(cache=True)
def _halfdiff_kernel(wi, wo, out):
    for n in range(wi.shape[0]):
        th, ph, td, pd = halfdiff_one(wi[n, 0], wi[n, 1], wi[n, 2], wo[n, 0], wo[n, 1], wo[n, 2])
        out[n, 0] = th
        out[n, 1] = ph
        out[n, 2] = td
        out[n, 3] = pd


# ------------------------------------------------------------ public API ---

def _pairs(wi, wo):
    wi = np.asarray(wi, dtype=np.float64)
    wo = np.asarray(wo, dtype=np.float64)
    if wi.shape[-1] != 3 or wo.shape[-1] != 3:
        raise InputError(f"directions must have a last axis of 3, got {wi.shape} and {wo.shape}")
    shape = np.broadcast_shapes(wi.shape, wo.shape)
    wi = np.ascontiguousarray(np.broadcast_to(wi, shape).reshape(-1, 3))
    wo = np.ascontiguousarray(np.broadcast_to(wo, shape).reshape(-1, 3))
    return wi, wo, shape[:-1]


def halfdiff_from_directions(wi, wo):
    """Rusinkiewicz coordinates of direction pairs.

    Parameters
    ----------
    wi, wo : (..., 3) array_like
        Unit directions in the local frame (normal +z), pointing away from the
        surface.

    Returns
    -------
    theta_h, phi_h, theta_d, phi_d : (...) ndarray, radians
        ``theta_h, theta_d`` in [0, pi]; ``phi_h, phi_d`` in (-pi, pi].
    """
    wi, wo, shape = _pairs(wi, wo)
    out = np.empty((wi.shape[0], 4))
    _halfdiff_kernel(wi, wo, out)
    return tuple(out[:, c].reshape(shape) for c in range(4))


def directions_from_halfdiff(theta_h, phi_h, theta_d, phi_d):
    """Inverse of :func:`halfdiff_from_directions`.

    ``h = (sin theta_h cos phi_h, sin theta_h sin phi_h, cos theta_h)``;
    ``wi = R_z(phi_h) R_y(theta_h) d`` with ``d`` the polar direction
    ``(theta_d, phi_d)``; ``wo = 2 (wi . h) h - wi``.

    Returns
    -------
    wi, wo : (..., 3) ndarray
    """
    th, ph, td, pd = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (theta_h, phi_h, theta_d, phi_d)))
    dx, dy, dz = np.sin(td) * np.cos(pd), np.sin(td) * np.sin(pd), np.cos(td)
    ct, st = np.cos(th), np.sin(th)
    # R_y(theta_h)
    tx, ty, tz = dx * ct + dz * st, dy, dz * ct - dx * st
    cp, sp = np.cos(ph), np.sin(ph)
    # R_z(phi_h)
    wi = np.stack([tx * cp - ty * sp, tx * sp + ty * cp, tz], axis=-1)
    h = np.stack([st * cp, st * sp, ct], axis=-1)
    wo = 2.0 * np.sum(wi * h, axis=-1, keepdims=True) * h - wi
    return wi, wo


def merl_index(wi, wo):
    """Flat MERL table index of direction pairs (FIXED public name).

    Parameters
    ----------
    wi, wo : (N, 3) array_like
        Unit local-frame directions (normal +z), away from the surface.

    Returns
    -------
    (N,) int64 ndarray
        Index into one colour channel (``[0, 1458000)``); green and blue of a
        MERL file sit at ``+1458000`` and ``+2916000``.

    Notes
    -----
    Follows ``BRDFRead.cpp`` bit for bit in its binning: square-root mapping on
    ``theta_h``, ``phi_d`` folded into ``[0, pi)`` by reciprocity, indices
    floored and clamped. Swapping ``wi`` and ``wo`` gives the same index.
    """
    wi, wo, shape = _pairs(wi, wo)
    out = np.empty(wi.shape[0], dtype=np.int64)
    _merl_index_kernel(wi, wo, out)
    return out.reshape(shape)


def merl_bins_from_halfdiff(theta_h, theta_d, phi_d):
    """Continuous MERL bin coordinates ``(c_h, c_d, c_p)`` of half/diff angles (vectorised).

    Bin ``i`` spans ``[i, i + 1)``; its centre is ``i + 0.5``. ``phi_d`` is
    folded into ``[0, pi)``. No clamping.
    """
    th, td, pd = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (theta_h, theta_d, phi_d)))
    ch = np.sqrt(np.maximum(th, 0.0) / HALF_PI * N_THETA_H * N_THETA_H)
    cd = td / HALF_PI * N_THETA_D
    cp = np.where(pd < 0.0, pd + math.pi, pd) / math.pi * N_PHI_D
    return ch, cd, cp


def halfdiff_from_merl_bins(c_h, c_d, c_p):
    """Half/diff angles ``(theta_h, theta_d, phi_d)`` at continuous MERL bin coordinates.

    Inverse of :func:`merl_bins_from_halfdiff` on its range.
    """
    c_h, c_d, c_p = (np.asarray(a, dtype=np.float64) for a in (c_h, c_d, c_p))
    theta_h = (c_h / N_THETA_H) ** 2 * HALF_PI
    theta_d = c_d / N_THETA_D * HALF_PI
    phi_d = c_p / N_PHI_D * math.pi
    return theta_h, theta_d, phi_d


def merl_index_from_bins(i_theta_h, i_theta_d, i_phi_d):
    """Flat index ``k + 180 j + 16200 i`` from integer bin indices."""
    return (np.asarray(i_phi_d, dtype=np.int64) + N_PHI_D * np.asarray(i_theta_d, dtype=np.int64)
            + N_PHI_D * N_THETA_D * np.asarray(i_theta_h, dtype=np.int64))


def bins_from_merl_index(index):
    """Integer bin indices ``(i_theta_h, i_theta_d, i_phi_d)`` of flat indices."""
    index = np.asarray(index, dtype=np.int64)
    if np.any((index < 0) | (index >= N_SAMPLES)):
        raise InputError(f"MERL index outside [0, {N_SAMPLES})")
    i_theta_h, rest = np.divmod(index, N_PHI_D * N_THETA_D)
    i_theta_d, i_phi_d = np.divmod(rest, N_PHI_D)
    return i_theta_h, i_theta_d, i_phi_d


def merl_bin_centers():
    """Half/diff angles of every MERL bin centre, in table order.

    Returns
    -------
    theta_h, theta_d, phi_d : (1458000,) float64 ndarray, radians
    """
    i, j, k = bins_from_merl_index(np.arange(N_SAMPLES))
    return halfdiff_from_merl_bins(i + 0.5, j + 0.5, k + 0.5)


def merl_bin_directions(phi_h: float = 0.0):
    """Local-frame direction pairs at every MERL bin centre, in table order.

    Parameters
    ----------
    phi_h : float, optional
        Azimuth of the half vector (the tables are isotropic; default 0).

    Returns
    -------
    wi, wo : (1458000, 3) float64 ndarray
        Some pairs lie below the horizon (``theta_h + theta_d > pi/2``); the
        MERL measurements have no data there.
    """
    theta_h, theta_d, phi_d = merl_bin_centers()
    return directions_from_halfdiff(theta_h, phi_h, theta_d, phi_d)
