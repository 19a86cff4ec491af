"""8-bit sRGB PNG previews of linear HDR images (for looking at, never for data).

ARCHITECTURE.md: data lives in OpenEXR (linear float); PNG (sRGB, 8-bit) is
only for looking at. :func:`write_png` scales by an exposure, clips to
[0, 1], applies the sRGB opto-electronic transfer function
(:func:`faceskin.model.color.srgb_encode`, IEC 61966-2-1) and rounds ``255 V`` to the nearest integer.
"""

from __future__ import annotations

import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from faceskin.errors import InputError
from faceskin.io.atomic import atomic_file
from faceskin.model.color import srgb_decode, srgb_encode

__all__ = ["srgb_encode", "srgb_decode", "write_png"]  # the transfer functions are faceskin.model.color's

def write_png(path: str | os.PathLike, linear_rgb: np.ndarray, *, exposure: float = 1.0) -> None:
    """Tone-map a linear image to 8-bit sRGB and write it as PNG, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Output ``.png`` file.
    linear_rgb : (H, W, 3) or (H, W) array_like
        Linear radiance (any real dtype); (H, W) is written as grey.
    exposure : float
        Multiplier applied before clipping (> 0, finite).

    Raises
    ------
    InputError
        Wrong shape, empty image, NaN pixels, bad exposure.

    Notes
    -----
    ``+Inf`` clips to white and negative values to black; NaN has no
    colour and is rejected.
    """
    path = Path(path)
    exposure = float(exposure)
    if not np.isfinite(exposure) or exposure <= 0:
        raise InputError(f"{path}: exposure must be finite and > 0, got {exposure}")
    img = np.asarray(linear_rgb)
    if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)) or img.shape[0] == 0 or img.shape[1] == 0:
        raise InputError(f"{path}: need an (H, W, 3) or (H, W) image, got shape {img.shape}")
    if not np.issubdtype(img.dtype, np.number) or np.iscomplexobj(img):
        raise InputError(f"{path}: image must be real numbers, got dtype {img.dtype}")
    img = img.astype(np.float64)
    n_nan = int(np.isnan(img).sum())
    if n_nan:
        raise InputError(f"{path}: image has {n_nan} NaN values")
    with np.errstate(over="ignore", invalid="ignore"):
        scaled = img * exposure
    code = np.rint(srgb_encode(scaled) * 255.0).astype(np.uint8)
    data = iio.imwrite("<bytes>", code, extension=".png")  # encoded in memory: a full disk is one clean OSError,
    with atomic_file(path) as tmp:                          # not a second one from imageio's file destructor
        with open(tmp, "wb") as f:
            f.write(data)
