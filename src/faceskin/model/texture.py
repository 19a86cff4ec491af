"""Texture lookups in the glTF uv convention (ARCHITECTURE.md "Conventions").

A ``H x W`` map's texel ``(row, col)`` covers ``u in [col/W, (col+1)/W)`` and
``v in [row/H, (row+1)/H)``; its centre is at ``((col + 0.5)/W, (row + 0.5)/H)``.
Lookups clamp to the edge.
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.errors import InputError


@numba.njit(cache=True, nogil=True, inline="always")
def bilinear_weights(h, w, u, v):
    """Texel corners and weights of a bilinear lookup at finite ``(u, v)`` in an ``h x w`` map (edge clamped).

    Returns ``x0, x1, y0, y1, fx, fy`` for :func:`bilinear_channel`; the
    lookup of :func:`sample_bilinear`, for numba kernels that do their own.
    """
    x = u * w - 0.5
    y = v * h - 0.5
    x = min(max(x, 0.0), w - 1.0)
    y = min(max(y, 0.0), h - 1.0)
    x0 = min(int(x), w - 2) if w > 1 else 0
    y0 = min(int(y), h - 2) if h > 1 else 0
    fx = x - x0 if w > 1 else 0.0
    fy = y - y0 if h > 1 else 0.0
    x1 = x0 + 1 if w > 1 else 0
    y1 = y0 + 1 if h > 1 else 0
    return x0, x1, y0, y1, fx, fy


@numba.njit(cache=True, nogil=True, inline="always")
def bilinear_channel(tex, x0, x1, y0, y1, fx, fy, k):
    """Channel ``k`` of ``tex`` (H, W, C) interpolated with the weights of :func:`bilinear_weights`."""
    return ((1 - fy) * ((1 - fx) * tex[y0, x0, k] + fx * tex[y0, x1, k])
            + fy * ((1 - fx) * tex[y1, x0, k] + fx * tex[y1, x1, k]))


@numba.njit(cache=True)
def _bilinear_kernel(tex, uv, out):
    h, w, c = tex.shape
    for n in range(uv.shape[0]):
        if not (np.isfinite(uv[n, 0] * w - 0.5) and np.isfinite(uv[n, 1] * h - 0.5)):
            for k in range(c):
                out[n, k] = np.nan
            continue
        x0, x1, y0, y1, fx, fy = bilinear_weights(h, w, uv[n, 0], uv[n, 1])
        for k in range(c):
            out[n, k] = bilinear_channel(tex, x0, x1, y0, y1, fx, fy, k)


def sample_bilinear(texture: np.ndarray, uv: np.ndarray, *, dtype=np.float64) -> np.ndarray:
    """Bilinear lookup of a texture at uv coordinates.

    Parameters
    ----------
    texture : (H, W) or (H, W, C) array_like
    uv : (N, 2) array_like
        glTF convention (v down); NaN uvs give NaN.

    dtype : numpy dtype, keyword-only
        Of the result (default float64; float32 e.g. for coefficient maps).

    Returns
    -------
    (N,) or (N, C) ndarray of ``dtype``
    """
    tex = np.asarray(texture)
    squeeze = tex.ndim == 2
    if squeeze:
        tex = tex[..., None]
    if tex.ndim != 3:
        raise InputError(f"texture must be (H, W) or (H, W, C), got {np.shape(texture)}")
    uv = np.ascontiguousarray(np.asarray(uv, dtype=np.float64).reshape(-1, 2))
    out = np.empty((uv.shape[0], tex.shape[2]), dtype=dtype)
    _bilinear_kernel(np.ascontiguousarray(tex, dtype=np.float64 if tex.dtype == np.float64 else np.float32), uv, out)
    return out[:, 0] if squeeze else out


def texel_centers(size: int) -> np.ndarray:
    """(size*size, 2) uv of every texel centre of a square map, row-major."""
    c = (np.arange(size) + 0.5) / size
    u, v = np.meshgrid(c, c)
    return np.stack([u.ravel(), v.ravel()], axis=1)
