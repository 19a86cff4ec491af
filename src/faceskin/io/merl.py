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
from pathlib import Path

import numba
import numpy as np

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.io.atomic import atomic_dir, atomic_file, is_temp_name, recover
from faceskin.io.manifest import ManifestFields, check_schema, read_json, write_json
from faceskin.model.brdf import SPACES, BRDFBasis
from faceskin.model.color import REC709_LUMINANCE

__all__ = ["BASIS_MANIFEST", "LUMINANCE_WEIGHTS", "MAX_BRDF_PER_SR", "MERL_DIMS", "MERL_FILE_SIZE", "MERL_SCALES",
           "load_basis", "read_merl", "write_basis_merl", "write_merl"]

BASIS_MANIFEST = "basis.json"
"""The manifest of a basis folder written by :func:`write_basis_merl` (its file list; written last)."""
BASIS_FORMAT = "faceskin.basis-merl"

MAX_BRDF_PER_SR = 1e6
"""Largest BRDF value (1/sr) a basis file may hold. Measured MERL materials peak
near 1e3-1e4 1/sr (mirror-like metals at 0.5-degree bins); 1e6 leaves two
orders of margin, while a value beyond it is a corrupted or mis-scaled file
(values near 1e300 overflow the fit's normal equations without an error)."""

LUMINANCE_WEIGHTS = REC709_LUMINANCE
"""Rec. 709 luminance: the default monochrome value of an RGB MERL file."""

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


# ---------------------------------------------------------- MERL folders ---

@numba.njit(cache=True, nogil=True)
def _fill_along_theta_d(table):
    """Replace negative (no data) values by the nearest valid value along theta_d, in place.

    Rows with no valid value become 0.
    """
    n_th, n_td, n_pd = 90, 90, 180
    for i in range(n_th):
        for k in range(n_pd):
            last = -1.0
            for j in range(n_td):
                q = k + n_pd * j + n_pd * n_td * i
                if table[q] >= 0.0:
                    last = table[q]
                elif last >= 0.0:
                    table[q] = last
            # leading gaps: fill backwards from the first valid value
            nxt = -1.0
            for j in range(n_td - 1, -1, -1):
                q = k + n_pd * j + n_pd * n_td * i
                if table[q] >= 0.0:
                    nxt = table[q]
                else:
                    table[q] = nxt if nxt >= 0.0 else 0.0


def _check_basis_values(path, rgb: np.ndarray) -> None:
    """Refuse a MERL table that cannot be a BRDF of the basis (the file is named in the error).

    Bounds, and why: some sample must carry data (all negative is "no data
    anywhere", nothing to fit with); some value must be > 0 (an all-zero
    BRDF is a dead column of the NNLS); no value above
    :data:`MAX_BRDF_PER_SR` (see there).
    """
    valid = rgb >= 0
    if not valid.any():
        raise FileFormatError(path, "every value is negative (MERL's 'no data'): not a BRDF to fit with")
    peak = float(rgb.max())
    if peak <= 0:
        raise FileFormatError(path, "is zero everywhere: not a BRDF to fit with")
    if peak > MAX_BRDF_PER_SR:
        raise FileFormatError(path, f"values up to {peak:.3g} 1/sr, beyond any measured BRDF "
                                    f"(<= {MAX_BRDF_PER_SR:.0e} 1/sr): corrupted or mis-scaled")


def _basis_files(root: Path) -> list[Path]:
    """The ``.binary`` files of a basis folder (hidden and temporary names skipped), checked against its manifest.

    A folder written by :func:`write_basis_merl` holds ``basis.json`` (written
    last): every file it lists must be there, else the folder is an
    incomplete copy and is refused. A folder without it (real MERL files) is
    taken as it is. An entry ``*.binary`` that is not a readable file (a
    broken link, a folder) is an error, not silently skipped.
    """
    files = []
    for p in sorted(root.iterdir()):
        if p.suffix != ".binary" or p.name.startswith(".") or is_temp_name(p.name):
            continue
        if not p.is_file():
            what = "a broken link" if p.is_symlink() and not p.exists() else "not a file"
            raise MissingFileError(p, f"is {what}, in the basis folder {root}")
        files.append(p)
    manifest = root / BASIS_MANIFEST
    if manifest.is_file():
        d = read_json(manifest)
        fields = ManifestFields(manifest)
        check_schema(fields, d, fmt=BASIS_FORMAT, version=1)
        listed = fields.get(d, "files")
        if not isinstance(listed, list) or not all(isinstance(n, str) for n in listed):
            fields.fail("files must be a list of file names")
        present = {p.name for p in files}
        missing = [n for n in listed if n not in present]
        if missing:
            raise MissingFileError(root / missing[0], f"listed in {BASIS_MANIFEST} but absent: the basis folder is "
                                                      f"incomplete ({len(missing)} of {len(listed)} files missing)")
    if not files:
        raise MissingFileError(root, "no MERL .binary files in this directory")
    return files


def load_basis(path_or_dir, space: str = "linear", *, weights=LUMINANCE_WEIGHTS, fill: str = "nearest") -> BRDFBasis:
    """A basis from real MERL ``.binary`` files (the ``--basis DIR`` option).

    Parameters
    ----------
    path_or_dir : path
        A directory (every ``*.binary`` in it, sorted by file name) or one file.
    space : "linear" or "cube-root"
    weights : (3,) floats or "mean", keyword-only
        Monochrome value ``w_r R + w_g G + w_b B`` (normalised to sum 1);
        default Rec. 709 luminance. ``"mean"`` is ``(R + G + B) / 3``.
    fill : "nearest" or "zero", keyword-only
        What replaces negative values (MERL's "no data", below the horizon):
        the nearest valid value along ``theta_d`` in the same
        ``(theta_h, phi_d)`` row (rows without data become 0), or 0.

    Returns
    -------
    BRDFBasis
        Names are the file stems.

    Raises
    ------
    MissingFileError
        No such path, a directory without ``.binary`` files, a broken link,
        or a folder missing a file its ``basis.json`` lists.
    FileFormatError
        A malformed file (see :func:`faceskin.io.merl.read_merl`), or one
        that cannot be a BRDF (all negative, all zero, values above
        :data:`MAX_BRDF_PER_SR`).

    """
    if space not in SPACES:
        raise InputError(f"space must be one of {SPACES}, got {space!r}")
    if fill not in ("nearest", "zero"):
        raise InputError(f"fill must be 'nearest' or 'zero', got {fill!r}")
    if isinstance(weights, str):
        if weights != "mean":
            raise InputError(f"weights must be three numbers or 'mean', got {weights!r}")
        w = np.full(3, 1.0 / 3.0)
    else:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (3,) or not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise InputError(f"weights must be three non-negative numbers, got {weights!r}")
        w = w / w.sum()
    root = Path(path_or_dir)
    if is_temp_name(root.name):
        raise FileFormatError(root, "is the temporary folder of an interrupted write, not a basis")
    recover(root, manifest=BASIS_MANIFEST)  # a writer killed mid-swap: its previous folder is put back first
    if root.is_dir():
        files = _basis_files(root)
    elif root.is_file():
        files = [root]
    else:
        raise MissingFileError(root, "no such file or directory")
    tables = np.empty((N_SAMPLES, len(files)), dtype=np.float32)
    for k, f in enumerate(files):
        rgb = read_merl(f)
        _check_basis_values(f, rgb)
        no_data = (rgb < 0).any(axis=1)
        mono = rgb @ w
        mono[no_data] = -1.0
        if fill == "nearest":
            _fill_along_theta_d(mono)
        else:
            mono[no_data] = 0.0
        tables[:, k] = mono
    names = tuple(f.stem for f in files)
    if len(set(names)) != len(names):
        raise FileFormatError(root, "two MERL files have the same name")
    meta = {"source": os.fspath(root), "files": [f.name for f in files], "monochrome_weights": w.tolist(),
            "fill": fill}
    basis = BRDFBasis(tables, names, "linear", meta)
    if space == "cube-root":
        np.cbrt(basis.tables, out=basis.tables)
        basis.space = "cube-root"
    return basis


def write_basis_merl(basis: BRDFBasis, out_dir, *, overwrite: bool = True) -> list[Path]:
    """Write every basis BRDF as a MERL ``.binary`` file ``<out_dir>/<name>.binary``, atomically.

    The monochrome linear value is replicated to R, G and B (so each channel
    reads back as the BRDF after the MERL scale factors; :func:`load_basis`
    inverts this to float32 precision). The folder is written like a bundle
    (:func:`faceskin.io.atomic.atomic_dir`): into a hidden temporary, with
    ``basis.json`` (the file list) last, then renamed, so that a killed writer
    never leaves a folder of a few BRDFs that reads as a basis.

    Parameters
    ----------
    overwrite : bool, keyword-only
        Whether an existing basis folder (one holding ``basis.json``) may be
        replaced; any other non-empty folder never is.

    Returns
    -------
    list of pathlib.Path, in basis order
    """
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"write_basis_merl needs a BRDFBasis, got {type(basis).__name__}")
    for name in basis.names:
        if not name or "/" in name or "\\" in name or name in (".", "..") or "\0" in name:
            raise InputError(f"basis name {name!r} cannot be a file name")
    out = Path(out_dir)
    files = [f"{name}.binary" for name in basis.names]
    rgb = np.empty((N_SAMPLES, 3), dtype=np.float64)
    with atomic_dir(out, manifest=BASIS_MANIFEST, overwrite=overwrite) as tmp:
        for k, file in enumerate(files):
            col = basis.tables[:, k].astype(np.float64)
            if basis.space == "cube-root":
                col = col ** 3
            rgb[:] = col[:, None]
            write_merl(tmp / file, rgb)
        write_json(tmp / BASIS_MANIFEST, {"format": BASIS_FORMAT, "schema_version": 1, "units": "mm",
                                          "n_basis": len(files), "files": files})  # LAST
    return [out / f for f in files]
