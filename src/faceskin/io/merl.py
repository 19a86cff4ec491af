"""MERL BRDF ``.binary`` files (Matusik et al. 2003, ``BRDFRead.cpp``).

Layout (little-endian, as the original files written on x86)::

    int32 dims[3]                       90, 90, 180  (theta_h, theta_d, phi_d bins)
    float64 R[1458000], G[1458000], B[1458000]

Each block is indexed by the flat MERL index ``k + 180 j + 16200 i``
(:func:`faceskin.model.halfdiff.merl_index`). Stored values are scaled: the
BRDF (1/sr) is ``R * 1/1500``, ``G * 1.15/1500``, ``B * 1.66/1500``. Negative
values mean "no data" (below the horizon) and are returned as they are (still
negative after scaling). A valid file is exactly
``12 + 3 * 1458000 * 8 = 34,992,012`` bytes.
"""

from __future__ import annotations

import os

import numpy as np

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.io._atomic import atomic_file

__all__ = ["MERL_DIMS", "MERL_FILE_SIZE", "MERL_SCALES", "read_merl", "write_merl"]

MERL_DIMS = (90, 90, 180)
N_SAMPLES = 90 * 90 * 180  # 1,458,000 per channel
HEADER_BYTES = 3 * 4
MERL_FILE_SIZE = HEADER_BYTES + 3 * N_SAMPLES * 8  # 34,992,012
#: R, G, B scale factors of BRDFRead.cpp (RED_SCALE, GREEN_SCALE, BLUE_SCALE).
MERL_SCALES = (1.0 / 1500.0, 1.15 / 1500.0, 1.66 / 1500.0)

_DIMS_DTYPE = np.dtype("<i4")
_DATA_DTYPE = np.dtype("<f8")


def read_merl(path) -> np.ndarray:
    """Read a MERL ``.binary`` BRDF (FIXED public name).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    (1458000, 3) float64 ndarray
        R, G, B BRDF values in 1/sr (scale factors applied); negative where
        the file has no data.

    Raises
    ------
    MissingFileError
        The file does not exist.
    FileFormatError
        Truncated or oversized file, wrong header dims (or their product is
        not 1,458,000), NaN / Inf values. The message names the file.
    """
    path = os.fspath(path)
    try:
        size = os.stat(path).st_size
        f = open(path, "rb")
    except FileNotFoundError:
        raise MissingFileError(path, "no such MERL file") from None
    except IsADirectoryError:
        raise FileFormatError(path, "is a directory, not a MERL .binary file") from None
    with f:
        header = f.read(HEADER_BYTES)
        if len(header) < HEADER_BYTES:
            raise FileFormatError(path, f"truncated: {size} bytes, too short for the 12-byte header")
        dims = tuple(int(d) for d in np.frombuffer(header, dtype=_DIMS_DTYPE))
        product = dims[0] * dims[1] * dims[2]
        if product != N_SAMPLES:
            raise FileFormatError(path, f"header dims {dims}: product {product} != {N_SAMPLES} (not a MERL BRDF?)")
        if dims != MERL_DIMS:
            raise FileFormatError(path, f"header dims {dims}, expected {MERL_DIMS}")
        if size < MERL_FILE_SIZE:
            raise FileFormatError(path, f"truncated: {size} bytes, expected {MERL_FILE_SIZE}")
        if size > MERL_FILE_SIZE:
            raise FileFormatError(path, f"oversized: {size} bytes, expected {MERL_FILE_SIZE} (trailing data)")
        raw = np.fromfile(f, dtype=_DATA_DTYPE, count=3 * N_SAMPLES)
    if raw.size != 3 * N_SAMPLES:  # the file shrank while we read it
        raise FileFormatError(path, f"truncated: read {raw.size * 8 + HEADER_BYTES} bytes, expected {MERL_FILE_SIZE}")
    raw = raw.reshape(3, N_SAMPLES)
    bad = ~np.isfinite(raw)
    if bad.any():
        c, i = np.argwhere(bad)[0]
        raise FileFormatError(path, f"{int(bad.sum())} NaN/Inf values (first: channel {'RGB'[c]}, index {i})")
    rgb = np.empty((N_SAMPLES, 3), dtype=np.float64)
    for c in range(3):
        np.multiply(raw[c], MERL_SCALES[c], out=rgb[:, c])
    return rgb


def _unscale(values: np.ndarray, scale: float) -> np.ndarray:
    """Stored values ``r`` with ``r * scale == values`` bit-exactly wherever such an ``r`` exists.

    ``values / scale`` misses for some values; its neighbours one ulp away are
    tried, so that every value that is a product ``raw * scale`` (every table
    read from a MERL file) reads back exactly. Other float64 values (about
    one in ten, when ``x -> x * scale`` skips them) read back within one ulp.
    """
    raw = values / scale
    bad = raw * scale != values
    if bad.any():
        for direction in (np.inf, -np.inf):
            cand = np.nextafter(raw[bad], direction)
            ok = cand * scale == values[bad]
            sub = raw[bad]
            sub[ok] = cand[ok]
            raw[bad] = sub
            bad = raw * scale != values
            if not bad.any():
                break
    return raw


def write_merl(path, rgb) -> None:
    """Write a MERL ``.binary`` BRDF atomically (FIXED public name).

    Parameters
    ----------
    path : str or os.PathLike
    rgb : (1458000, 3) array_like
        R, G, B BRDF values in 1/sr (negative = no data); the scale factors
        are divided out. Values read from a MERL file are written so that they
        read back bit-exactly; any other value reads back within one ulp.

    Raises
    ------
    InputError
        Wrong shape, NaN / Inf.
    """
    a = np.asarray(rgb, dtype=np.float64)
    if a.shape != (N_SAMPLES, 3):
        raise InputError(f"MERL table must have shape ({N_SAMPLES}, 3), got {a.shape}")
    if not np.isfinite(a).all():
        raise InputError("MERL table contains NaN or Inf")
    with atomic_file(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(np.asarray(MERL_DIMS, dtype=_DIMS_DTYPE).tobytes())
            for c in range(3):
                _unscale(np.ascontiguousarray(a[:, c]), MERL_SCALES[c]).astype(_DATA_DTYPE, copy=False).tofile(f)
