"""The ``SkinModel`` bundle: a directory holding one face's fitted (or true) model.

Layout (ARCHITECTURE.md "On-disk bundles")::

    model/
      model.json        manifest, written last (its presence = complete bundle)
      mesh.ply          TriMesh with uvs, mm, float64 (faceskin.io.mesh)
      albedo.exr        Rd, channels R, G, B, in [0, 1)
      translucency.exr  1/sigma_tr, channels R, G, B, mm, > 0
      normal.exr        object-space unit normals, channels X, Y, Z
      coeffs.exr        basis coefficients, channels c0 .. c{K-1}, >= 0
      basis.npz         "tables" float32 [1458000, K] in the fit space, "names" (K,) str

``model.json``::

    {"format": "faceskin.model", "schema_version": 1, "units": "mm",
     "eta": 1.3, "fit_space": "linear" | "cube-root",
     "basis": {"file": "basis.npz", "names": [...], "n_basis": K,
               "n_samples": 1458000, "metadata": {...}},
     "maps": [{"name": "albedo", "file": "albedo.exr", "channels": ["R", "G", "B"],
               "size": [H, W], "units": "1"}, ...],
     "mesh": {"file": "mesh.ply", "n_vertices": V, "n_faces": F},
     "provenance": {...}, "writer": {"faceskin": "0.1.0"}}

A bundle of a face database (:mod:`faceskin.io.database`) shares its basis:
``"basis": {"ref": "../../bases/<sha256>.npz", "sha256": "<sha256>", ...}``
in place of ``"file"`` (``write_model(..., basis_store=DIR)``), and no
``basis.npz`` of its own; the digest (:func:`basis_digest`) is checked when
the tables are loaded.

Round trip: maps are float32 EXR FLOAT (lossless), the mesh is float64 PLY
(uvs exact, see :mod:`faceskin.io.mesh`), the basis is an uncompressed
``.npz``; ``read_model(write_model(m))`` is bit-exact.

Validation, on write and on read alike, each error naming the file and the
problem: unknown schema version (SchemaVersionError); missing map or file
(MissingMapError: both a MissingFileError and a MapError); NaN / Inf in a map,
maps of different sizes or not square, wrong channels, albedo outside [0, 1),
translucency <= 0, negative coefficients, normals that are neither unit length
(within 1e-3) nor exactly zero (texels outside every chart) (MapError); basis
size disagreeing with the coefficient channels, wrong table shape or dtype,
NaN/Inf or negative table values, names not unique or disagreeing with
model.json (FileFormatError).

Writes are atomic (:func:`faceskin.io.atomic.atomic_dir`): a killed writer
leaves the previous bundle intact, and its temporary directory is never read.
"""

from __future__ import annotations

import hashlib
import json
import os
import struct
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import faceskin
from faceskin.errors import FileFormatError, InputError, MapError, MissingFileError
from faceskin.io.atomic import atomic_dir, atomic_file, check_replaceable, is_temp_name, recover
from faceskin.io.manifest import ManifestFields, check_schema, dumps_json, read_json, write_json
from faceskin.io.exr import read_channels, read_exr_info, write_channels
from faceskin.io.mesh import read_mesh, write_mesh
from faceskin.model import bssrdf
from faceskin.model.brdf import SPACES, BRDFBasis
from faceskin.model.halfdiff import N_SAMPLES
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SCHEMA_VERSION, SkinModel

__all__ = ["read_model", "write_model", "basis_digest", "MissingMapError", "MODEL_MANIFEST"]

MODEL_MANIFEST = "model.json"
MODEL_FORMAT = "faceskin.model"
MESH_FILE = "mesh.ply"
BASIS_FILE = "basis.npz"
NORMAL_TOL = 1e-3  # allowed | |n| - 1 | of a normal-map texel

# Physical plausibility of a model's parameters, checked on write and on read (issue 18): values far
# outside these are corrupt files, and they do not fail loudly downstream (Inf pixels, a numba SystemError).
ETA_RANGE = (1.0, 3.0)
"""Relative refractive index: skin is 1.3-1.5, no tissue or common dielectric is above ~2.5 (diamond 2.42),
and below 1 the surface would be optically thinner than air; 1.0 is allowed (index-matched tests)."""
TRANSLUCENCY_MM = (1e-6, 1e4)
"""1/sigma_tr in mm: skin's is 0.5-3 mm (Table 2); below a nanometre or above 10 m no medium is meant."""
MAX_COEFF = 1e10
"""Basis coefficients weight BRDF tables (peaks <= ~1e4 1/sr) into skin's reflectance (a few 1/sr); 1e10 is
orders beyond any fit, while 3e38 renders to Inf."""
_ROW_BLOCK = 1 << 16  # rows of the basis tables checked at a time


class MissingMapError(MapError, MissingFileError):
    """A map (or another file) the bundle lists is absent."""


@dataclass(frozen=True)
class _MapSpec:
    name: str
    file: str
    units: str
    attr: str  # SkinModel attribute


_MAPS = (
    _MapSpec("albedo", "albedo.exr", "1", "albedo"),
    _MapSpec("translucency", "translucency.exr", "mm", "translucency"),
    _MapSpec("normal", "normal.exr", "1", "normal"),
    _MapSpec("coeffs", "coeffs.exr", "1", "coeffs"),
)


def _channels(spec: _MapSpec, n_basis: int) -> list[str]:
    if spec.name in ("albedo", "translucency"):
        return ["R", "G", "B"]
    if spec.name == "normal":
        return ["X", "Y", "Z"]
    return [f"c{k}" for k in range(n_basis)]


# --- validation (shared by read and write) ---------------------------------------


def _first_index(mask: np.ndarray) -> tuple[int, ...]:
    return tuple(int(i) for i in np.unravel_index(int(np.argmax(mask)), mask.shape))


def _check_map(file: Path, spec: _MapSpec, a: np.ndarray, n_channels: int) -> None:
    """Value checks of one map (PAPER.md §1 parameter ranges); MapError naming ``file``."""
    if a.ndim != 3 or a.shape[2] != n_channels or a.shape[0] == 0 or a.shape[1] == 0:
        raise MapError(file, f"{spec.name} map must be (H, W, {n_channels}), got {a.shape}")
    if a.shape[0] != a.shape[1]:
        raise MapError(file, f"{spec.name} map must be square (ARCHITECTURE.md textures), got {a.shape[0]}x{a.shape[1]}")
    bad = ~np.isfinite(a)
    if bad.any():
        raise MapError(file, f"{spec.name} map has {int(bad.sum())} NaN/Inf values (first at row, col, channel {_first_index(bad)})")
    if spec.name == "albedo":
        bad = (a < 0) | (a >= 1)
        if bad.any():
            raise MapError(file, f"albedo Rd must lie in [0, 1); {int(bad.sum())} values outside (first at {_first_index(bad)}: {a[_first_index(bad)]})")
    elif spec.name == "translucency":
        bad = a <= 0
        if bad.any():
            raise MapError(file, f"translucency 1/sigma_tr must be > 0 mm; {int(bad.sum())} values are not (first at {_first_index(bad)}: {a[_first_index(bad)]})")
        bad = (a < TRANSLUCENCY_MM[0]) | (a > TRANSLUCENCY_MM[1])
        if bad.any():
            raise MapError(file, f"translucency 1/sigma_tr must lie in [{TRANSLUCENCY_MM[0]:g}, {TRANSLUCENCY_MM[1]:g}] mm "
                                 f"(skin: 0.5-3 mm); {int(bad.sum())} values do not (first at {_first_index(bad)}: {a[_first_index(bad)]:g})")
    elif spec.name == "coeffs":
        bad = a < 0
        if bad.any():
            raise MapError(file, f"basis coefficients must be >= 0; {int(bad.sum())} are negative (first at {_first_index(bad)}: {a[_first_index(bad)]})")
        bad = a > MAX_COEFF
        if bad.any():
            raise MapError(file, f"basis coefficients must be <= {MAX_COEFF:g}; {int(bad.sum())} are larger (first at {_first_index(bad)}: {a[_first_index(bad)]:g})")
    elif spec.name == "normal":
        length = np.sqrt(np.einsum("ijk,ijk->ij", a.astype(np.float64), a.astype(np.float64)))
        bad = (np.abs(length - 1.0) > NORMAL_TOL) & (length != 0.0)
        if bad.any():
            raise MapError(file, f"normals must be unit length (+-{NORMAL_TOL:g}) or zero; {int(bad.sum())} texels are not (first at {_first_index(bad)}: |n| = {length[_first_index(bad)]:.6g})")


def _check_maps(root: Path, maps: dict[str, np.ndarray], n_basis: int) -> None:
    sizes = {}
    for spec in _MAPS:
        a = maps[spec.name]
        _check_map(root / spec.file, spec, a, len(_channels(spec, n_basis)))
        sizes[spec.name] = a.shape[:2]
    if len(set(sizes.values())) != 1:
        ref = sizes["albedo"]
        odd = next(s for s in _MAPS if sizes[s.name] != ref)
        raise MapError(root / odd.file, f"map size {sizes[odd.name][0]}x{sizes[odd.name][1]} differs from the albedo's {ref[0]}x{ref[1]} (sizes: {sizes})")


def _check_basis(file: Path, tables: np.ndarray, names: tuple, space: str, n_coeffs: int, *, values: bool,
                 writing: bool = False) -> None:
    if space not in SPACES:
        raise FileFormatError(file, f"fit space must be one of {SPACES}, got {space!r}")
    if tables.ndim != 2 or tables.shape[0] != N_SAMPLES:
        raise FileFormatError(file, f"basis tables must be [{N_SAMPLES}, n_basis], got shape {tables.shape}")
    if tables.dtype != np.float32:
        raise FileFormatError(file, f"basis tables must be float32, got {tables.dtype}")
    k = tables.shape[1]
    if k == 0:
        raise FileFormatError(file, "basis has no BRDFs")
    if k != n_coeffs:
        raise FileFormatError(file, f"basis has {k} BRDFs but the coefficient map has {n_coeffs} channels")
    if len(names) != k or not all(isinstance(n, str) for n in names):
        raise FileFormatError(file, f"basis needs {k} string names, got {list(names)}")
    if len(set(names)) != k:
        raise FileFormatError(file, f"basis names must be unique, got {list(names)}")
    if values:
        finite = np.ones(k, dtype=bool)
        negative = np.zeros(k, dtype=bool)
        for r0 in range(0, tables.shape[0], _ROW_BLOCK):  # contiguous row blocks: fast, small temporaries
            block = tables[r0 : r0 + _ROW_BLOCK]
            finite &= np.isfinite(block).all(axis=0)
            negative |= (block < 0).any(axis=0)
        # on write the tables are the caller's (a fit's --basis, the basis cache), not the file's: say so
        whose = "the basis tables to write" if writing else "basis tables"
        after = "; nothing written (the bad values come from the model's basis in memory, not from this file)" \
            if writing else ""
        if not finite.all():
            raise FileFormatError(file, f"{whose} have NaN/Inf values (basis BRDFs "
                                        f"{[names[j] for j in np.nonzero(~finite)[0]]}){after}")
        if negative.any():
            raise FileFormatError(file, f"{whose} have negative values (basis BRDFs "
                                        f"{[names[j] for j in np.nonzero(negative)[0]]}){after}")


def _check_eta(file: Path, eta: float) -> float:
    eta = float(eta)
    if not np.isfinite(eta) or not ETA_RANGE[0] <= eta <= ETA_RANGE[1]:
        raise FileFormatError(file, f"eta (relative refractive index) must lie in [{ETA_RANGE[0]:g}, {ETA_RANGE[1]:g}] "
                                    f"(skin: 1.3-1.5), got {eta:g}")
    return eta


# --- write -------------------------------------------------------------------------


def write_model(path: str | os.PathLike, model: SkinModel, *, durable: bool = False, basis_store=None,
                overwrite: bool = True) -> None:
    """Write a SkinModel bundle directory, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The bundle directory (created, or replaced as a whole).
    model : SkinModel
        Maps of any float dtype are stored as float32 (and checked after the
        conversion); the basis tables must be float32 ``[1458000, K]``.
    durable : bool
        Also ``fsync`` before the commit (see :mod:`faceskin.io.atomic`).
    basis_store : str or os.PathLike, optional
        A folder of content-addressed bases (a database's ``bases/``): the
        basis goes there once, as ``<sha256>.npz`` (:func:`basis_digest`), and
        ``model.json`` refers to it by relative path and digest, checked on
        read. Default: the bundle holds its own ``basis.npz``.
    overwrite : bool
        Whether an existing model bundle at ``path`` may be replaced (the CLI's
        ``--overwrite``). Anything else there is never replaced.

    Raises
    ------
    MapError, FileFormatError
        The model fails validation (module docstring); nothing is written.
        The error names the file that would have held the bad data.
    InputError
        Not a SkinModel, the mesh has no uvs or is invalid, provenance or
        basis metadata not JSON-serialisable.
    """
    path = Path(path)
    check_replaceable(path, manifest=MODEL_MANIFEST, overwrite=overwrite)  # before any work
    if not isinstance(model, SkinModel):
        raise InputError(f"{path}: need a SkinModel, got {type(model).__name__}")
    basis = model.basis
    if not isinstance(basis, BRDFBasis):
        raise InputError(f"{path}: model.basis must be a BRDFBasis, got {type(basis).__name__}")
    if not isinstance(model.mesh, TriMesh) or model.mesh.uvs is None:
        raise InputError(f"{path / MESH_FILE}: the model's mesh must be a TriMesh with uvs")
    maps = {}
    for spec in _MAPS:
        a = np.asarray(getattr(model, spec.attr))
        if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a):
            raise MapError(path / spec.file, f"{spec.name} map must be real numbers, got dtype {a.dtype}")
        maps[spec.name] = np.ascontiguousarray(a, dtype=np.float32)
    tables = np.asarray(basis.tables)
    names = tuple(basis.names)
    k = int(tables.shape[1]) if tables.ndim == 2 else -1
    coeffs = maps["coeffs"]
    if coeffs.ndim != 3:
        raise MapError(path / "coeffs.exr", f"coeffs map must be (H, W, n_basis), got shape {coeffs.shape}")
    n_coeffs = coeffs.shape[2]
    _check_basis(path / BASIS_FILE, tables, names, basis.space, n_coeffs, values=True, writing=True)
    _check_maps(path, maps, k)
    eta = _check_eta(path / MODEL_MANIFEST, model.eta)
    bssrdf.get(model.subsurface)  # InputError naming the choices: never write a bundle that cannot be read
    bssrdf.check_weighting(model.weighting)
    h, w = maps["albedo"].shape[:2]
    manifest = {
        "format": MODEL_FORMAT,
        "schema_version": SCHEMA_VERSION,
        "units": "mm",
        "eta": eta,
        "subsurface": {"model": model.subsurface, "weighting": model.weighting},
        "surface_fresnel": bool(model.surface_fresnel),
        "fit_space": basis.space,
        "basis": {
            **_basis_location(path, tables, names, basis.space, basis_store),
            "names": list(names),
            "n_basis": k,
            "n_samples": N_SAMPLES,
            "metadata": basis.metadata,
        },
        "maps": [
            {"name": s.name, "file": s.file, "channels": _channels(s, k), "size": [h, w], "units": s.units}
            for s in _MAPS
        ],
        "mesh": {"file": MESH_FILE, "name": str(model.mesh.name), "n_vertices": model.mesh.n_vertices, "n_faces": model.mesh.n_faces},
        "provenance": model.provenance,
        "writer": {"faceskin": faceskin.__version__},
    }
    dumps_json(manifest, path=path / MODEL_MANIFEST)  # fail on bad metadata before writing anything
    with atomic_dir(path, manifest=MODEL_MANIFEST, durable=durable, overwrite=overwrite) as tmp:
        write_mesh(tmp / MESH_FILE, model.mesh)
        for spec in _MAPS:
            write_channels(tmp / spec.file, maps[spec.name], _channels(spec, k))
        if basis_store is None:
            _write_basis(tmp / BASIS_FILE, tables, names, basis.space)
        write_json(tmp / MODEL_MANIFEST, manifest)  # LAST: its presence makes the bundle complete


def basis_digest(tables: np.ndarray, names, space: str) -> str:
    """SHA-256 (hex) of a basis's content: its float32 tables, names and fit space (not of its file's bytes)."""
    h = hashlib.sha256()
    h.update(json.dumps({"names": list(names), "space": space, "shape": list(tables.shape)}).encode())
    t = np.ascontiguousarray(tables, dtype=np.float32)
    for r0 in range(0, t.shape[0], _ROW_BLOCK):
        h.update(t[r0:r0 + _ROW_BLOCK].tobytes())
    return h.hexdigest()


def _basis_location(path: Path, tables, names, space: str, store) -> dict:
    """The manifest's basis entry: the bundle's own file, or a digest in ``store`` (written there if new)."""
    if store is None:
        return {"file": BASIS_FILE}
    store = Path(store)
    digest = basis_digest(tables, names, space)
    file = store / f"{digest}.npz"
    if not file.is_file():
        store.mkdir(parents=True, exist_ok=True)
        _write_basis(file, tables, names, space)
    return {"ref": os.path.relpath(file.resolve(), path.resolve()), "sha256": digest}


def _write_basis(file: Path, tables: np.ndarray, names: tuple, space: str) -> None:
    with atomic_file(file) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                tables=np.ascontiguousarray(tables, dtype=np.float32),
                names=np.array(names, dtype=np.str_),
                space=np.array(space, dtype=np.str_),
            )


# --- read --------------------------------------------------------------------------


def _npz_member(file: Path, member: str) -> tuple[np.memmap, int, bytes] | None:
    """Memory-map an uncompressed array member of an ``.npz``.

    ``np.savez`` stores members uncompressed, so the ``.npy`` bytes lie
    contiguously in the zip: skip the local file header, parse the ``.npy``
    header, map the rest.

    Returns
    -------
    (array, crc, npy_header) or None
        The read-only memmap, the zip's CRC-32 of the whole member, and the
        member's ``.npy`` header bytes (the CRC covers header + data); None if
        the member is compressed (another tool wrote the file).
    """
    with zipfile.ZipFile(file) as zf:
        info = zf.getinfo(member)
    if info.compress_type != zipfile.ZIP_STORED:
        return None
    with open(file, "rb") as fh:
        fh.seek(info.header_offset)
        local = fh.read(30)
        if len(local) != 30 or local[:4] != b"PK\x03\x04":
            raise FileFormatError(file, f"damaged zip local header of {member}")
        name_len, extra_len = struct.unpack("<HH", local[26:30])
        start = info.header_offset + 30 + name_len + extra_len
        fh.seek(start)
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
        else:
            return None
        offset = fh.tell()
        fh.seek(start)
        npy_header = fh.read(offset - start)
    if dtype.hasobject:
        raise FileFormatError(file, f"{member} holds Python objects; refusing to load")
    nbytes = int(np.prod(shape)) * dtype.itemsize
    if offset + nbytes != start + info.compress_size or offset + nbytes > file.stat().st_size:
        raise FileFormatError(file, f"{member} is truncated or its header is inconsistent")
    mm = np.memmap(file, dtype=dtype, mode="r", offset=offset, shape=tuple(shape), order="F" if fortran else "C")
    return mm, info.CRC, npy_header


def _read_basis(file: Path, *, load: bool) -> tuple[np.ndarray, tuple[str, ...], str]:
    if not file.is_file():
        raise MissingFileError(file, "the basis file is missing")
    try:
        # Own the file handle: np.load leaks it when the zip directory is damaged.
        with open(file, "rb") as fh, np.load(fh, allow_pickle=False) as z:
            for key in ("tables", "names", "space"):
                if key not in z.files:
                    raise FileFormatError(file, f"no array {key!r} (arrays: {z.files})")
            names = tuple(str(n) for n in z["names"].reshape(-1))
            space = str(z["space"].reshape(()))
            mapped = _npz_member(file, "tables.npy")
            if mapped is None:  # compressed by another tool: let numpy inflate it
                tables = z["tables"]
            elif load:
                # One readinto() at the mapped offset, and the zip's CRC-32 checked
                # here: several times faster than zipfile's chunked read of 344 MB.
                mm, crc, npy_header = mapped
                fortran = not mm.flags.c_contiguous and mm.ndim > 1
                tables = np.empty(mm.shape, dtype=mm.dtype, order="F" if fortran else "C")
                buf = tables.T if fortran else tables  # file order, as one C-contiguous buffer
                with open(file, "rb") as raw:
                    raw.seek(mm.offset)
                    if raw.readinto(memoryview(buf).cast("B")) != tables.nbytes:
                        raise FileFormatError(file, "basis tables are truncated")
                if zlib.crc32(buf, zlib.crc32(npy_header)) != crc:
                    raise FileFormatError(file, "basis tables fail the zip CRC-32 check: the file is damaged")
            else:
                tables = mapped[0]
    except FileFormatError:
        raise
    except Exception as exc:  # BadZipFile, ValueError (pickle, header), EOFError, OSError
        raise FileFormatError(file, f"not a readable .npz basis ({type(exc).__name__}: {exc})") from None
    return tables, names, space


def read_model(path: str | os.PathLike, *, load_basis: bool = True) -> SkinModel:
    """Read and validate a SkinModel bundle.

    Parameters
    ----------
    path : str or os.PathLike
        The bundle directory.
    load_basis : bool
        True: read the basis tables into memory and check them (NaN / Inf,
        negative values).
        False: memory-map them read-only (the 344 MB of the default 59-BRDF
        basis are paged in only where indexed); only their shape, dtype and
        names are checked.

    Returns
    -------
    SkinModel
        Maps (H, W, C) float32, mesh float64 with uvs, basis tables
        [1458000, K] float32 in the fit space.

    Raises
    ------
    MissingFileError
        No bundle at ``path`` (or no model.json: not a complete bundle).
    SchemaVersionError
        The bundle has another schema version.
    MissingMapError, MapError, FileFormatError
        See the module docstring.
    """
    path = Path(path)
    if is_temp_name(path.name):
        raise FileFormatError(path, "is the temporary directory of an interrupted write, not a bundle")
    recover(path, manifest=MODEL_MANIFEST)
    if not path.is_dir():
        raise MissingFileError(path, "no such model bundle directory" if not path.exists() else "not a directory")
    mfile = path / MODEL_MANIFEST
    if not mfile.is_file():
        raise MissingFileError(mfile, "not a complete model bundle: model.json is missing")
    d = read_json(mfile)
    f = ManifestFields(mfile)
    check_schema(f, d, fmt=MODEL_FORMAT, version=SCHEMA_VERSION)
    eta = _check_eta(mfile, f.number(d, "eta"))
    sub = f.mapping(d, "subsurface", default={})  # bundles before the option: the paper's
    subsurface = f.string(sub, "model", "subsurface.") if "model" in sub else "dipole"
    weighting = f.string(sub, "weighting", "subsurface.") if "weighting" in sub else "paper"
    if subsurface not in bssrdf.names():
        f.fail(f"subsurface.model must be one of {bssrdf.names()}, got {subsurface!r}")
    if weighting not in bssrdf.WEIGHTINGS:
        f.fail(f"subsurface.weighting must be one of {bssrdf.WEIGHTINGS}, got {weighting!r}")
    surface_fresnel = d.get("surface_fresnel", True)  # bundles before the field: the paper's Fr fs
    if not isinstance(surface_fresnel, bool):
        f.fail(f"surface_fresnel must be true or false, got {surface_fresnel!r}")
    space = f.string(d, "fit_space")
    if space not in SPACES:
        f.fail(f"fit_space must be one of {SPACES}, got {space!r}")
    bmeta = f.mapping(d, "basis")
    json_names = f.items(bmeta, "names", "basis.")
    k = len(json_names)
    if "ref" in bmeta:  # a database's bundle: the basis is shared, content-addressed
        bfile = path / f.string(bmeta, "ref", "basis.")
        digest = f.string(bmeta, "sha256", "basis.")
    else:
        if f.string(bmeta, "file", "basis.") != BASIS_FILE:
            f.fail(f"basis.file must be {BASIS_FILE!r}")
        bfile, digest = path / BASIS_FILE, None
    basis_metadata = f.mapping(bmeta, "metadata", "basis.", default={})
    provenance = f.mapping(d, "provenance", default={})

    listed = {}
    for i, m in enumerate(f.items(d, "maps")):
        name = f.string(m, "name", f"maps[{i}].")
        listed[name] = m
    maps = {}
    for spec in _MAPS:
        file = path / spec.file
        if spec.name not in listed:
            raise MissingMapError(file, f"model.json does not list the {spec.name} map")
        entry = listed[spec.name]
        w = f"maps[{spec.name}]."
        if f.string(entry, "file", w) != spec.file:
            f.fail(f"'{w}file' must be {spec.file!r}, got {entry['file']!r}")
        want = _channels(spec, k)
        if f.items(entry, "channels", w) != want:
            f.fail(f"'{w}channels' must be {want}, got {entry['channels']}")
        size = f.items(entry, "size", w)
        if not file.is_file():
            raise MissingMapError(file, f"the {spec.name} map is missing")
        h, wd, present = read_exr_info(file)
        if set(present) != set(want):
            raise MapError(file, f"{spec.name} map has channels {present}, expected {want}")
        if [h, wd] != size:
            raise MapError(file, f"{spec.name} map is {h}x{wd} but model.json says {size[0]}x{size[1]}")
        maps[spec.name] = read_channels(file, want)
    _check_maps(path, maps, k)

    tables, names, npz_space = _read_basis(bfile, load=load_basis)
    if digest is not None and load_basis and basis_digest(tables, names, npz_space) != digest:
        raise FileFormatError(bfile, f"the shared basis's content is not the sha256 {digest[:12]}... that "
                                     f"{mfile} refers to: it was changed or damaged")
    if npz_space != space:
        raise FileFormatError(bfile, f"fit space {npz_space!r} disagrees with model.json's {space!r}")
    _check_basis(bfile, tables, names, space, maps["coeffs"].shape[2], values=load_basis)
    if list(names) != json_names:
        raise FileFormatError(bfile, f"basis names {list(names)} disagree with model.json's {json_names}")

    mesh_file = path / MESH_FILE
    if not mesh_file.is_file():
        raise MissingFileError(mesh_file, "the mesh is missing")
    mesh = read_mesh(mesh_file)
    if mesh.uvs is None:
        raise FileFormatError(mesh_file, "the model's mesh has no uvs")
    mmeta = f.mapping(d, "mesh")
    for key, have in (("n_vertices", mesh.n_vertices), ("n_faces", mesh.n_faces)):
        if f.integer(mmeta, key, "mesh.") != have:
            raise FileFormatError(mesh_file, f"mesh has {have} {key[2:]} but model.json says {mmeta[key]}")
    mesh.name = str(mmeta.get("name", mesh.name))
    try:
        basis = BRDFBasis(tables=tables, names=names, space=space, metadata=basis_metadata)
    except InputError as exc:
        raise FileFormatError(bfile, str(exc)) from None
    return SkinModel(
        mesh=mesh,
        albedo=maps["albedo"],
        translucency=maps["translucency"],
        normal=maps["normal"],
        coeffs=maps["coeffs"],
        basis=basis,
        eta=eta,
        subsurface=subsurface,
        weighting=weighting,
        surface_fresnel=surface_fresnel,
        provenance=provenance,
    )
