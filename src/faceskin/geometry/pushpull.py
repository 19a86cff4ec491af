"""Scattered samples -> dense texture: splatting and pull-push hole filling.

The paper interpolates its per-surfel estimates (albedo, BRDF coefficients,
normals) into 2048^2 texture maps with push-pull interpolation, which also
fills texels whose lumitexels were badly conditioned (PAPER.md §2, §3).

* :func:`splat` accumulates samples at uv positions into a ``size x size``
  image and a weight image.
* :func:`push_pull` fills the texels of zero weight from a pyramid of
  coarser, averaged versions of the known texels (Gortler et al. 1996, §3.7):

  - pull (fine to coarse): with ``a_0 = [w > 0]``,
    ``a_{r+1}(i) = min(1, sum_{k in 2x2(i)} a_r(k))`` and
    ``x_{r+1}(i) = sum_k a_r(k) x_r(k) / sum_k a_r(k)``;
  - push (coarse to fine): ``x_r <- a_r x_r + (1 - a_r) up(x_{r+1})``,
    ``up`` the bilinear 2x upsampling (texel centres aligned).

  Texels with weight > 0 keep their value exactly (``a_0 = 1`` there); a
  constant image is filled with the same constant (every step is a convex
  combination); smooth data is filled smoothly.
* :func:`fill_holes` is push-pull with a boolean mask of known texels.

Uses the texel convention of :mod:`faceskin.geometry.surfels` (row 0 at v = 0).
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.errors import InputError

__all__ = ["fill_holes", "push_pull", "splat"]

_KERNELS = ("nearest", "bilinear")


def splat(
    uv: np.ndarray,
    values: np.ndarray,
    size: int,
    *,
    weights: np.ndarray | None = None,
    kernel: str = "nearest",
) -> tuple[np.ndarray, np.ndarray]:
    """Accumulate scattered samples into a texture (weighted mean per texel).

    Parameters
    ----------
    uv : (N, 2) array_like
        Sample positions, glTF convention (u to the right, v down), in [0, 1];
        samples outside are dropped.
    values : (N,) or (N, C) array_like
        Sample values.
    size : int
        Texture resolution.
    weights : (N,) array_like, optional
        Non-negative sample weights (default 1).
    kernel : {"nearest", "bilinear"}, optional
        ``"nearest"``: each sample lands in the texel containing it;
        ``"bilinear"``: it is shared among the 4 nearest texel centres with
        bilinear weights (smoother, but one sample then touches 4 texels).

    Returns
    -------
    image : (size, size, C) float64 ndarray
        ``sum w v / sum w`` per texel; 0 where the weight is 0.
    weight : (size, size) float64 ndarray
        ``sum w`` per texel.
    """
    uv = np.asarray(uv, dtype=np.float64)
    vals = np.asarray(values, dtype=np.float64)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise InputError(f"uv must have shape (N, 2), got {uv.shape}")
    if vals.ndim == 1:
        vals = vals[:, None]
    if vals.ndim != 2 or vals.shape[0] != uv.shape[0]:
        raise InputError(f"values must have shape ({uv.shape[0]},) or ({uv.shape[0]}, C), got {np.shape(values)}")
    if isinstance(size, bool) or int(size) != size or int(size) < 1:
        raise InputError(f"size must be a positive integer, got {size!r}")
    size = int(size)
    if kernel not in _KERNELS:
        raise InputError(f"kernel must be one of {_KERNELS}, got {kernel!r}")
    w = np.ones(uv.shape[0]) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    if w.shape[0] != uv.shape[0]:
        raise InputError(f"weights must have {uv.shape[0]} entries, got {w.shape[0]}")
    if not (np.isfinite(w).all() and (w >= 0).all()):
        raise InputError("weights must be finite and >= 0")
    ok = np.isfinite(uv).all(axis=1) & np.isfinite(vals).all(axis=1)
    ok &= (uv >= 0.0).all(axis=1) & (uv <= 1.0).all(axis=1)
    uv, vals, w = uv[ok], vals[ok], w[ok]
    x, y = uv[:, 0] * size, uv[:, 1] * size  # texel units
    if kernel == "nearest":
        cols = np.minimum(x.astype(np.int64), size - 1)
        rows = np.minimum(y.astype(np.int64), size - 1)
        idx, wk = (rows * size + cols)[:, None], w[:, None]
    else:
        fx, fy = x - 0.5, y - 0.5  # relative to texel centres
        c0, r0 = np.floor(fx).astype(np.int64), np.floor(fy).astype(np.int64)
        tx, ty = fx - c0, fy - r0
        idx_l, w_l = [], []
        for dr, wy in ((0, 1.0 - ty), (1, ty)):
            for dc, wx in ((0, 1.0 - tx), (1, tx)):
                r = np.clip(r0 + dr, 0, size - 1)
                c = np.clip(c0 + dc, 0, size - 1)
                idx_l.append(r * size + c)
                w_l.append(w * wy * wx)
        idx, wk = np.stack(idx_l, axis=1), np.stack(w_l, axis=1)
    n_t = size * size
    weight = np.bincount(idx.ravel(), weights=wk.ravel(), minlength=n_t)
    image = np.zeros((n_t, vals.shape[1]))
    for k in range(vals.shape[1]):
        image[:, k] = np.bincount(idx.ravel(), weights=(wk * vals[:, k : k + 1]).ravel(), minlength=n_t)
    known = weight > 0
    image[known] /= weight[known, None]
    return image.reshape(size, size, -1), weight.reshape(size, size)


def push_pull(image: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Fill the texels of zero weight by pull-push interpolation (Gortler et al. 1996).

    Parameters
    ----------
    image : (H, W) or (H, W, C) array_like
        Values; only texels with ``weight > 0`` are read (others may be NaN).
    weight : (H, W) array_like
        Non-negative confidence; ``> 0`` marks a known texel.

    Returns
    -------
    ndarray, same shape as ``image``, float64
        Known texels unchanged (bit-exact), the others interpolated.

    Raises
    ------
    InputError
        Shapes disagree, weights are negative / NaN, or no texel is known.
    """
    img = np.asarray(image, dtype=np.float64)
    w = np.asarray(weight, dtype=np.float64)
    squeeze = img.ndim == 2
    if squeeze:
        img = img[:, :, None]
    if img.ndim != 3 or w.shape != img.shape[:2]:
        raise InputError(f"image {np.shape(image)} and weight {np.shape(weight)} must share their (H, W)")
    if not (np.isfinite(w).all() and (w >= 0).all()):
        raise InputError("weight must be finite and >= 0")
    known = w > 0
    if not known.any():
        raise InputError("push_pull needs at least one texel with weight > 0")
    if not np.isfinite(img[known]).all():
        raise InputError("image has NaN / infinite values at texels of weight > 0")
    out = _push_pull(np.where(known[:, :, None], img, 0.0), known.astype(np.float64))
    out[known] = img[known]  # exact where data exists
    return out[:, :, 0] if squeeze else out


def fill_holes(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Fill the texels where ``mask`` is False from those where it is True (push-pull).

    Parameters
    ----------
    image : (H, W) or (H, W, C) array_like
    mask : (H, W) bool array_like
        True where the texel is known.

    Returns
    -------
    ndarray, same shape as ``image``
    """
    m = np.asarray(mask)
    if m.dtype != bool:
        raise InputError(f"mask must be boolean, got {m.dtype}")
    return push_pull(image, m.astype(np.float64))


def _push_pull(x0: np.ndarray, a0: np.ndarray) -> np.ndarray:
    """Pull-push kernel on a (H, W, C) image with (H, W) alpha in [0, 1] (module docstring), compiled levels."""
    xs = [np.ascontiguousarray(x0, dtype=np.float64)]
    als = [np.ascontiguousarray(a0, dtype=np.float64)]
    while xs[-1].shape[0] > 1 or xs[-1].shape[1] > 1:  # pull; an odd size is padded with unknown texels
        x, a = _pull_level(xs[-1], als[-1])
        xs.append(x)
        als.append(a)
    filled = xs[-1]
    for x, a in zip(xs[-2::-1], als[-2::-1], strict=True):  # push
        filled = _push_level(x, a, filled)
    return filled


@numba.njit(cache=True)
def _pull_level(x, a):  # pragma: no cover - numba kernel
    h, w, c = x.shape
    hh, ww = (h + 1) // 2, (w + 1) // 2
    xo = np.zeros((hh, ww, c))
    ao = np.zeros((hh, ww))
    acc = np.zeros(c)
    for i in range(hh):
        for j in range(ww):
            s = 0.0
            acc[:] = 0.0
            for di in range(2):
                r = 2 * i + di
                if r >= h:
                    continue
                for dj in range(2):
                    q = 2 * j + dj
                    if q >= w:
                        continue
                    wk = a[r, q]
                    if wk != 0.0:
                        s += wk
                        for k in range(c):
                            acc[k] += wk * x[r, q, k]
            if s > 0.0:
                for k in range(c):
                    xo[i, j, k] = acc[k] / s
            ao[i, j] = min(1.0, s)
    return xo, ao


@numba.njit(cache=True)
def _push_level(x, a, coarse):  # pragma: no cover - numba kernel
    """``a x + (1 - a) up(coarse)``, cropped to ``x``'s size.

    ``up``: bilinear 2x upsampling with aligned texel centres (fine ``i`` at
    coarse ``i/2 - 1/4``: ``0.75 c[i // 2] + 0.25 c[i // 2 -+ 1]``, the
    neighbour before for an even ``i``, after for an odd one), edges clamped,
    separable.
    """
    h, w, c = x.shape
    ch, cw = coarse.shape[0], coarse.shape[1]
    out = np.empty((h, w, c))
    for i in range(h):
        ci = i // 2
        ni = max(ci - 1, 0) if i % 2 == 0 else min(ci + 1, ch - 1)
        for j in range(w):
            cj = j // 2
            nj = max(cj - 1, 0) if j % 2 == 0 else min(cj + 1, cw - 1)
            al = a[i, j]
            for k in range(c):
                r0 = 0.75 * coarse[ci, cj, k] + 0.25 * coarse[ni, cj, k]
                r1 = 0.75 * coarse[ci, nj, k] + 0.25 * coarse[ni, nj, k]
                up = 0.75 * r0 + 0.25 * r1
                out[i, j, k] = al * x[i, j, k] + (1.0 - al) * up
    return out
