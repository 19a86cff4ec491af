"""OpenEXR images with named float channels (ARCHITECTURE.md: "images on disk").

Every data image of faceskin is an OpenEXR file of linear float channels:
texture maps (``R,G,B`` albedo, ``X,Y,Z`` normals, ``c0..c{K-1}`` basis
coefficients) and HDR capture images (``R,G,B``). Arrays are row-major with
row 0 at the top, shape ``(H, W)`` per channel.

Storage: one part, scanlines, FLOAT (or HALF with ``half=True``), lossless
compression (ZIP by default), so a float32 round trip is bit-exact. faceskin
adds a string attribute ``faceskin_crc32`` (JSON: channel name -> CRC-32 of the
stored pixel bytes) and checks it on read: OpenEXR itself carries no checksum,
and a damaged uncompressed chunk would otherwise read back silently wrong.
Files from other tools have no such attribute and are read unchecked.

Uses the OpenEXR >= 3.3 Python API (``OpenEXR.File``); writes are atomic
(:func:`faceskin.io._atomic.atomic_file`).
"""

from __future__ import annotations

import json
import os
import re
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
import OpenEXR

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.io.atomic import atomic_file
from faceskin.io.library_output import captured_output

__all__ = [
    "read_exr",
    "write_exr",
    "read_rgb",
    "write_rgb",
    "read_channels",
    "write_channels",
    "read_exr_info",
    "natural_sorted",
    "EXR_COMPRESSIONS",
]

_CRC_ATTR = "faceskin_crc32"
EXR_COMPRESSIONS = {
    "none": OpenEXR.NO_COMPRESSION,
    "rle": OpenEXR.RLE_COMPRESSION,
    "zips": OpenEXR.ZIPS_COMPRESSION,
    "zip": OpenEXR.ZIP_COMPRESSION,
    "piz": OpenEXR.PIZ_COMPRESSION,
}  # lossless only
_HALF_MAX = float(np.finfo(np.float16).max)


def natural_sorted(names) -> list[str]:
    """Sort channel names with their digits as numbers: ``c2`` before ``c10``."""

    def key(name: str):
        return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", name)]

    return sorted(names, key=key)


def _check_readable(path: Path) -> None:
    if not path.exists():
        raise MissingFileError(path, "no such file")
    if not path.is_file():
        raise FileFormatError(path, "not a regular file")


def _open(path: Path, *, header_only: bool) -> OpenEXR.File:
    _check_readable(path)
    try:
        f = OpenEXR.File(os.fspath(path), separate_channels=True, header_only=header_only)
    except Exception as exc:  # the binding raises RuntimeError / ValueError for damaged files
        raise FileFormatError(path, f"not a readable OpenEXR file ({exc})") from None
    return f


class _NoImageData(Exception):
    """The binding returned no part: what went wrong is only in the library's own printed lines."""


def _read_parts(path: Path, *, header_only: bool) -> tuple[dict, dict[str, np.ndarray]]:
    with _open(path, header_only=header_only) as f:
        parts = f.parts
        if not parts:  # the binding reads no part when a chunk is truncated or damaged (not a multi-part file)
            raise _NoImageData()
        if len(parts) != 1:
            raise FileFormatError(path, f"multi-part OpenEXR ({len(parts)} parts) is not supported")
        header = dict(f.header())
        channels = {} if header_only else {name: ch for name, ch in f.channels().items()}
        pixels = {}
        for name, ch in channels.items():
            if ch.xSampling != 1 or ch.ySampling != 1:
                raise FileFormatError(path, f"channel {name!r} is subsampled ({ch.xSampling}x{ch.ySampling}); not supported")
            pixels[name] = ch.pixels
    return header, pixels


def _header_and_pixels(path: Path, *, header_only: bool) -> tuple[dict, dict[str, np.ndarray]]:
    """Header and pixels of ``path``; what the OpenEXR library prints about a damaged file becomes the error's one line.

    The C library reports a damaged chunk by printing to the process's stdout
    and stderr and returning no part; those lines are captured at the file
    descriptor level (:func:`faceskin.io.library_output.captured_output`), kept
    off the user's terminal, and classified by :func:`_damage`.
    """
    with captured_output() as printed:
        try:
            return _read_parts(path, header_only=header_only)
        except FileFormatError:
            printed.consume()  # the library's lines say no more than the message
            raise
        except _NoImageData:
            failure, text = None, printed.consume()
        except Exception as exc:  # truncated / corrupt pixel data surfaces here
            failure, text = exc, printed.consume()
    raise FileFormatError(path, _damage(path, text, failure)) from None


_LEADER_RE = re.compile(r"scanline (-?\d+) \(chunk (\d+)\).*packed size (\d+), file offset (\d+), size (\d+)")
_EXR_ERR_RE = re.compile(r"\((EXR_ERR_\w+)\)\s*(.*)")


def _damage(path: Path, printed: str, failure: Exception | None) -> str:
    """What is wrong with a file the library could not decode, in one line, from what the library printed.

    A chunk whose leader (offset + packed size) reaches past the end of the
    file means the file is truncated (a copy or a download cut short); any
    other library error is corruption, named with the library's code and words.
    """
    for line in printed.splitlines():
        m = _LEADER_RE.search(line)
        if m is not None:
            scanline, chunk, packed, offset, total = (int(g) for g in m.groups())
            if offset + packed > total:
                return (f"truncated: {total} bytes, but chunk {chunk} (scanline {scanline}) needs bytes up to "
                        f"{offset + packed}")
    for line in printed.splitlines():
        m = _EXR_ERR_RE.search(line)
        if m is not None:
            return f"corrupt pixel data (OpenEXR {m.group(1)}: {' '.join(m.group(2).split())})"
    if failure is not None:
        return f"corrupt OpenEXR file ({' '.join(str(failure).split())})"
    return f"truncated or corrupt: OpenEXR could read no image data from its {path.stat().st_size} bytes"


def _size_from_header(path: Path, header: dict) -> tuple[int, int]:
    try:
        lo, hi = header["dataWindow"]
        width = int(hi[0]) - int(lo[0]) + 1
        height = int(hi[1]) - int(lo[1]) + 1
    except Exception:
        raise FileFormatError(path, "OpenEXR header has no valid dataWindow") from None
    if width <= 0 or height <= 0:
        raise FileFormatError(path, f"empty image ({width}x{height})")
    return height, width


def read_exr_info(path: str | os.PathLike) -> tuple[int, int, list[str]]:
    """Read only the header: ``(height, width, channel names)``.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    height, width : int
        Size of the data window in pixels.
    names : list of str
        Channel names, in natural order (``c2`` before ``c10``).
    """
    path = Path(path)
    header, _ = _header_and_pixels(path, header_only=True)
    height, width = _size_from_header(path, header)
    try:
        names = [ch.name for ch in header["channels"]]
    except Exception:
        raise FileFormatError(path, "OpenEXR header has no channel list") from None
    return height, width, natural_sorted(names)


def read_exr(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """Read every channel of an OpenEXR file.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    dict of str to (H, W) float32 ndarray
        One C-contiguous float32 array per channel (HALF channels are widened
        exactly), in natural name order. Values are returned as stored: NaN and
        Inf are not rejected here (the bundle readers validate their maps).

    Raises
    ------
    MissingFileError
        ``path`` does not exist.
    FileFormatError
        Not an OpenEXR file, truncated or damaged (including a failed
        ``faceskin_crc32`` check), multi-part, subsampled or UINT channels.
    """
    path = Path(path)
    header, raw = _header_and_pixels(path, header_only=False)
    height, width = _size_from_header(path, header)
    if not raw:
        raise FileFormatError(path, "OpenEXR file has no channels")
    crcs = _stored_crcs(path, header)
    out = {}
    for name in natural_sorted(raw):
        px = raw[name]
        if px is None or px.shape != (height, width):
            raise FileFormatError(path, f"channel {name!r} has no pixel data of the header's size {height}x{width}")
        if px.dtype not in (np.float16, np.float32):
            raise FileFormatError(path, f"channel {name!r} is {px.dtype}; faceskin stores float (HALF/FLOAT) data")
        px = np.ascontiguousarray(px)
        if crcs is not None:
            want = crcs.get(name)
            if want is None:
                raise FileFormatError(path, f"channel {name!r} is not covered by the {_CRC_ATTR} checksum")
            if zlib.crc32(px) != want:
                raise FileFormatError(path, f"channel {name!r} fails its CRC-32 check: the file is damaged")
        out[name] = px.astype(np.float32, copy=False)
    if crcs is not None and set(crcs) != set(out):
        raise FileFormatError(path, f"channels {sorted(set(crcs) - set(out))} of the checksum are missing: the file is damaged")
    return out


def _stored_crcs(path: Path, header: dict) -> dict[str, int] | None:
    text = header.get(_CRC_ATTR)
    if text is None:
        return None
    try:
        crcs = json.loads(text)
        return {str(k): int(v) for k, v in crcs.items()}
    except Exception:
        raise FileFormatError(path, f"attribute {_CRC_ATTR} is not a JSON map of channel to CRC-32") from None


def read_channels(path: str | os.PathLike, names: Sequence[str]) -> np.ndarray:
    """Read named channels stacked on the last axis.

    Parameters
    ----------
    path : str or os.PathLike
    names : sequence of str
        Channels to return, in this order (e.g. ``["X", "Y", "Z"]``).

    Returns
    -------
    (H, W, len(names)) float32 ndarray

    Raises
    ------
    FileFormatError
        A requested channel is absent (the message lists those present), or
        anything :func:`read_exr` raises.
    """
    names = [str(n) for n in names]
    if not names:
        raise InputError(f"{path}: no channel names given")
    channels = read_exr(path)
    absent = [n for n in names if n not in channels]
    if absent:
        raise FileFormatError(path, f"has no channel(s) {absent} (channels: {list(channels)})")
    return np.stack([channels[n] for n in names], axis=-1)


def read_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read channels R, G, B as an (H, W, 3) float32 linear image."""
    return read_channels(path, ["R", "G", "B"])


def _as_channel(path: Path, name: str, arr, *, half: bool) -> np.ndarray:
    if not isinstance(name, str) or not name or len(name) > 255:
        raise InputError(f"{path}: channel names must be non-empty strings, got {name!r}")
    a = np.asarray(arr)
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] == 0:
        raise InputError(f"{path}: channel {name!r} must be a non-empty (H, W) array, got shape {a.shape}")
    if not (np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.integer) or a.dtype == np.bool_):
        raise InputError(f"{path}: channel {name!r} must be real numbers, got dtype {a.dtype}")
    if half:
        big = np.abs(a) > _HALF_MAX  # Inf too, NaN not: only finite ones refused below
        if big.any() and np.isfinite(a[big]).any():
            raise InputError(f"{path}: channel {name!r} has finite values beyond the half-float range ({_HALF_MAX})")
        return np.ascontiguousarray(a, dtype=np.float16)
    return np.ascontiguousarray(a, dtype=np.float32)


def write_exr(
    path: str | os.PathLike,
    channels: Mapping[str, np.ndarray],
    *,
    half: bool = False,
    compression: str = "zip",
) -> None:
    """Write named channels to an OpenEXR file, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Output file (``.exr``); its parent is created if needed.
    channels : mapping of str to (H, W) array_like
        Channel name -> pixels; any real dtype, stored as float32 (or float16).
        All channels must have the same shape. NaN and Inf are stored as given.
    half : bool
        Store HALF (float16) instead of FLOAT; finite values beyond 65504 are
        rejected rather than turned into Inf.
    compression : {"zip", "zips", "piz", "rle", "none"}
        Lossless compression method.

    Raises
    ------
    InputError
        No channels, bad names, shapes that are not (H, W) or disagree,
        non-numeric data, unknown compression.
    """
    path = Path(path)
    if compression not in EXR_COMPRESSIONS:
        raise InputError(f"{path}: compression must be one of {sorted(EXR_COMPRESSIONS)}, got {compression!r}")
    if not isinstance(channels, Mapping) or not channels:
        raise InputError(f"{path}: need a non-empty mapping of channel name to (H, W) array")
    arrays = {name: _as_channel(path, name, arr, half=half) for name, arr in channels.items()}
    shapes = {a.shape for a in arrays.values()}
    if len(shapes) != 1:
        raise InputError(f"{path}: channels have different shapes: { {n: a.shape for n, a in arrays.items()} }")
    crcs = {name: zlib.crc32(a) for name, a in arrays.items()}
    header = {
        "compression": EXR_COMPRESSIONS[compression],
        "type": OpenEXR.scanlineimage,
        _CRC_ATTR: json.dumps(crcs, sort_keys=True),
    }
    with atomic_file(path) as tmp:
        # The binding consumes the dict (turns values into Channel objects): give it a copy.
        with OpenEXR.File(header, dict(arrays)) as f:
            f.write(os.fspath(tmp))


def write_channels(
    path: str | os.PathLike,
    image: np.ndarray,
    names: Sequence[str],
    *,
    half: bool = False,
    compression: str = "zip",
) -> None:
    """Write an (H, W, C) array as channels ``names[0..C-1]`` (see :func:`write_exr`)."""
    a = np.asarray(image)
    names = list(names)
    if a.ndim != 3 or a.shape[2] != len(names):
        raise InputError(f"{path}: need an (H, W, {len(names)}) array for channels {names}, got shape {a.shape}")
    if len(set(names)) != len(names):
        raise InputError(f"{path}: duplicate channel names {names}")
    write_exr(path, {n: a[:, :, k] for k, n in enumerate(names)}, half=half, compression=compression)


def write_rgb(path: str | os.PathLike, image: np.ndarray, *, half: bool = False, compression: str = "zip") -> None:
    """Write an (H, W, 3) linear image as channels R, G, B (see :func:`write_exr`)."""
    write_channels(path, image, ["R", "G", "B"], half=half, compression=compression)
