"""Triangle meshes on disk: PLY and OBJ, with per-vertex uvs.

Reading goes through trimesh (``process=False``: nothing is merged, reordered
or removed). Writing is done here with numpy so that the result is exact and
predictable:

* PLY: ``binary_little_endian``; vertex properties ``double x, y, z`` and,
  with uvs, ``double s, t`` plus ``double faceskin_t_err`` (see below); faces
  ``list uchar int vertex_indices``.
* OBJ: ``v`` / ``vt`` lines with 17 significant digits (float64 round trip),
  ``f a/a b/b c/c`` (1-based; the uv index equals the vertex index).

uv convention. faceskin's uvs follow glTF (ARCHITECTURE.md "textures"): (0, 0)
is the top-left of a texture, v grows downwards. OBJ ``vt`` and PLY ``s, t``
have v growing upwards, so both are flipped on import and export:
``v_ours = 1 - v_file``. ``1 - (1 - v)`` is not always ``v`` in floating point,
so the PLY writer also stores ``faceskin_t_err``, the exact rounding error of
``t = fl(1 - v)`` (TwoSum); the reader adds it back, making the PLY round trip
bit-exact for ``v`` in [-1, 2]. Other tools ignore the extra property; a file
without it (or an OBJ) reads with at most one ulp of error in v.

Vertices split at uv seams. A texture coordinate belongs to a vertex
(:class:`~faceskin.model.mesh.TriMesh`), so a position that carries different
uvs in different faces becomes several vertices. The real head scan of the
test data (``LeePerrySmith_converted.obj``) has 8,844 ``v`` lines, 9,218 ``vt``
lines and 17,684 triangles; its faces use 9,223 distinct (v, vt) pairs, which
is the vertex count of the loaded mesh.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.io.atomic import atomic_file
from faceskin.model.mesh import TriMesh

__all__ = ["read_mesh", "write_mesh", "write_scene_ply", "MESH_FORMATS"]

MESH_FORMATS = (".ply", ".obj")
_UV_NAMES = (("s", "t"), ("texture_u", "texture_v"), ("u", "v"))
_T_ERR = "faceskin_t_err"


def _two_sum_flip(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``t = fl(1 - v)`` and its exact rounding error ``e``: ``1 - v = t + e`` exactly (Knuth's TwoSum)."""
    a = 1.0
    b = -v
    t = a + b
    bp = t - a
    ap = t - bp
    e = (a - ap) + (b - bp)
    return t, e


def _format_of(path: Path, *, for_write: bool) -> str:
    ext = path.suffix.lower()
    if ext not in MESH_FORMATS:
        msg = f"unsupported mesh format {ext!r} (use {' or '.join(MESH_FORMATS)})"
        if for_write:
            raise InputError(f"{path}: {msg}")
        raise FileFormatError(path, msg)
    return ext


MAX_COORDINATE = 1e7
"""Largest |coordinate| of a mesh vertex, in the file's units: a face is ~300 mm (0.3 m, 3e5 um), so 1e7
leaves every sensible unit room, while values near 1e308 overflow the geometry (landmarks, normals)."""


def _check_mesh_arrays(vertices, faces, uvs, fail) -> None:
    """Validate mesh arrays; ``fail(problem)`` raises the caller's error type."""
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        fail(f"vertices must be (V, 3), got shape {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3:
        fail(f"faces must be (F, 3), got shape {faces.shape}")
    if vertices.shape[0] == 0 and faces.shape[0] == 0:
        fail("empty mesh (no vertices, no faces)")
    if faces.shape[0] == 0:
        fail(f"mesh has no triangles ({vertices.shape[0]} vertices)")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        fail(f"{int(bad.sum())} vertices have NaN/Inf coordinates (first: vertex {int(np.argmax(bad))})")
    big = (np.abs(vertices) > MAX_COORDINATE).any(axis=1)
    if big.any():
        i = int(np.argmax(big))
        fail(f"{int(big.sum())} vertices have coordinates beyond {MAX_COORDINATE:g} (first: vertex {i} at "
             f"{vertices[i].tolist()}): not a face in mm or any other unit")
    n = vertices.shape[0]
    if faces.min() < 0 or faces.max() >= n:
        bad_f = np.nonzero(((faces < 0) | (faces >= n)).any(axis=1))[0]
        fail(f"{bad_f.size} faces index vertices out of range [0, {n}) (first: face {int(bad_f[0])} = {faces[bad_f[0]].tolist()})")
    if uvs is not None:
        if uvs.shape != (n, 2):
            fail(f"uvs must be (V, 2) = ({n}, 2), got {uvs.shape}")
        bad_uv = ~np.isfinite(uvs).all(axis=1)
        if bad_uv.any():
            fail(f"{int(bad_uv.sum())} vertices have NaN/Inf uvs (first: vertex {int(np.argmax(bad_uv))})")


def read_mesh(path: str | os.PathLike, *, scale: float = 1.0) -> TriMesh:
    """Read a PLY or OBJ triangle mesh with its uvs.

    Parameters
    ----------
    path : str or os.PathLike
        ``.ply`` (ascii or binary) or ``.obj`` file. Polygons are triangulated
        by trimesh; vertices are split at uv seams (module docstring).
    scale : float
        Multiplies the vertex coordinates, to convert the file's units to mm
        (e.g. the head scan's units of about 53 mm: ``scale=53.0``).

    Returns
    -------
    TriMesh
        ``vertices`` (V, 3) float64 mm, ``faces`` (F, 3) int64, ``uvs`` (V, 2)
        float64 in the glTF convention (``v = 1 - t_file``) or None if the file
        has none; ``name`` is the file's stem.

    Raises
    ------
    MissingFileError
        No such file.
    FileFormatError
        Unknown extension, unparsable file, no triangles, NaN/Inf vertices or
        uvs, face indices out of range.
    """
    path = Path(path)
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"{path}: scale must be finite and > 0, got {scale}")
    ext = _format_of(path, for_write=False)
    if not path.exists():
        raise MissingFileError(path, "no such file")
    if not path.is_file():
        raise FileFormatError(path, "not a regular file")
    vertices, faces, uvs = _read_ply(path) if ext == ".ply" else _read_obj(path)

    def fail(problem):
        raise FileFormatError(path, problem)

    _check_mesh_arrays(vertices, faces, uvs, fail)
    if scale != 1.0:
        vertices = vertices * scale
    return TriMesh(vertices=vertices, faces=faces, uvs=uvs, name=path.stem)


def _trimesh_load(path: Path, **kwargs):
    import trimesh

    try:
        return trimesh.load(os.fspath(path), process=False, force="mesh", **kwargs)
    except IndexError as exc:
        raise FileFormatError(path, f"faces index vertices or uvs out of range ({exc})") from None
    except Exception as exc:  # trimesh raises many types for malformed files
        raise FileFormatError(path, f"cannot parse mesh ({type(exc).__name__}: {exc})") from None


def _read_obj(path: Path):
    mesh = _trimesh_load(path)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3) if len(mesh.faces) else np.zeros((0, 3), np.int64)
    uv = getattr(mesh.visual, "uv", None)
    uvs = None
    if uv is not None and len(uv):
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape != (vertices.shape[0], 2):
            raise FileFormatError(path, f"texture coordinates do not match the vertices ({uv.shape} vs {vertices.shape[0]})")
        uvs = np.column_stack([uv[:, 0], 1.0 - uv[:, 1]])  # OBJ v up -> ours v down
    return vertices, faces, uvs


def _vertex_columns(mesh) -> dict[str, np.ndarray]:
    """The PLY vertex properties as parsed by trimesh: name -> (V,) array."""
    raw = mesh.metadata.get("_ply_raw", {}) if isinstance(mesh.metadata, dict) else {}
    element = raw.get("vertex") if isinstance(raw, dict) else None
    data = element.get("data") if isinstance(element, dict) else None
    if isinstance(data, dict):  # ascii PLY
        return {str(k): np.asarray(v) for k, v in data.items()}
    if isinstance(data, np.ndarray) and data.dtype.names:  # binary PLY
        return {k: np.asarray(data[k]) for k in data.dtype.names}
    return {}


def _read_ply(path: Path):
    # fix_texture=False: keep trimesh from merging / reordering vertices; uvs
    # are taken from the raw vertex properties below.
    mesh = _trimesh_load(path, fix_texture=False)
    cols = _vertex_columns(mesh)
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    if all(k in cols for k in "xyz") and all(cols[k].shape == (len(vertices),) for k in "xyz"):
        vertices = np.column_stack([cols[k].astype(np.float64) for k in "xyz"])  # exactly as stored
    faces = np.asarray(mesh.faces, dtype=np.int64).reshape(-1, 3) if len(mesh.faces) else np.zeros((0, 3), np.int64)
    uvs = None
    for un, vn in _UV_NAMES:
        if un in cols and vn in cols:
            u = cols[un].astype(np.float64).reshape(-1)
            t = cols[vn].astype(np.float64).reshape(-1)
            if u.shape[0] != vertices.shape[0] or t.shape[0] != vertices.shape[0]:
                raise FileFormatError(path, "texture coordinates do not match the vertices")
            v = 1.0 - t  # PLY t up -> ours v down
            if _T_ERR in cols and cols[_T_ERR].shape == t.shape:
                v = v - cols[_T_ERR].astype(np.float64)
            uvs = np.column_stack([u, v])
            break
    return vertices, faces, uvs


def write_mesh(path: str | os.PathLike, mesh: TriMesh, *, scale: float = 1.0) -> None:
    """Write a TriMesh as PLY (binary, float64) or OBJ, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        ``.ply`` or ``.obj``.
    mesh : TriMesh
        Vertices in mm; uvs (if any) in the glTF convention; they are written
        with v flipped (module docstring).
    scale : float
        Multiplies the coordinates on the way out (mm -> file units).

    Raises
    ------
    InputError
        Unknown extension, no triangles, NaN/Inf vertices or uvs, faces out of
        range, more than 2^31 - 1 vertices (PLY int indices).
    """
    path = Path(path)
    ext = _format_of(path, for_write=True)
    scale = float(scale)
    if not np.isfinite(scale) or scale <= 0:
        raise InputError(f"{path}: scale must be finite and > 0, got {scale}")
    if not isinstance(mesh, TriMesh):
        raise InputError(f"{path}: need a TriMesh, got {type(mesh).__name__}")
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    uvs = None if mesh.uvs is None else np.asarray(mesh.uvs, dtype=np.float64)

    def fail(problem):
        raise InputError(f"{path}: {problem}")

    _check_mesh_arrays(vertices, faces, uvs, fail)
    if vertices.shape[0] > np.iinfo(np.int32).max:
        fail("too many vertices for 32-bit face indices")
    if scale != 1.0:
        vertices = vertices * scale
    with atomic_file(path) as tmp:
        if ext == ".ply":
            _write_ply(tmp, vertices, faces, uvs, name=mesh.name)
        else:
            _write_obj(tmp, vertices, faces, uvs, name=mesh.name)


def _write_ply(tmp: Path, vertices, faces, uvs, *, name: str) -> None:
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if uvs is not None:
        fields += [("s", "<f8"), ("t", "<f8"), (_T_ERR, "<f8")]
    vd = np.empty(vertices.shape[0], dtype=fields)
    vd["x"], vd["y"], vd["z"] = vertices.T
    if uvs is not None:
        t, err = _two_sum_flip(uvs[:, 1])
        vd["s"], vd["t"], vd[_T_ERR] = uvs[:, 0], t, err
    fd = np.empty(faces.shape[0], dtype=[("n", "u1"), ("i", "<i4", (3,))])
    fd["n"] = 3
    fd["i"] = faces
    safe_name = "".join(c if c.isprintable() else "_" for c in str(name))
    lines = [
        "ply",
        "format binary_little_endian 1.0",
        f"comment faceskin mesh {safe_name}; units mm",
        "comment uv: s, t with t up (t = 1 - v of faceskin's top-left convention);"
        f" {_T_ERR} = exact rounding error of t" if uvs is not None else "comment no uvs",
        f"element vertex {vertices.shape[0]}",
        *(f"property double {f}" for f, _ in fields),
        f"element face {faces.shape[0]}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    with open(tmp, "wb") as fh:
        fh.write(("\n".join(lines) + "\n").encode("ascii", errors="replace"))
        fh.write(vd.tobytes())
        fh.write(fd.tobytes())


def write_scene_ply(path: str | os.PathLike, mesh: TriMesh, normals, *, uvs=None) -> Path:
    """Binary PLY for another renderer: float ``x y z``, ``nx ny nz`` (the given vertex normals), ``u v`` if given.

    What Mitsuba 3's and pbrt-v4's ``ply`` shapes read: positions in mm and the
    shading normals faceskin itself uses, so the two renderers shade alike.
    ``uvs`` (N, 2) are written as they are (no flip: the caller picks the
    target's convention). Not a faceskin mesh file (:func:`write_mesh` is): single
    precision and no uv rounding record. Written atomically.
    """
    path = Path(path)
    cols = [np.asarray(mesh.vertices, np.float64), np.asarray(normals, np.float64)]
    props = ["x", "y", "z", "nx", "ny", "nz"]
    if uvs is not None:
        cols.append(np.asarray(uvs, np.float64))
        props += ["u", "v"]
    verts = np.concatenate(cols, axis=1).astype("<f4")
    if verts.shape != (mesh.n_vertices, len(props)):
        raise InputError(f"{path}: normals / uvs must have one row per vertex ({mesh.n_vertices})")
    fd = np.empty(mesh.n_faces, dtype=[("n", "u1"), ("i", "<i4", (3,))])
    fd["n"] = 3
    fd["i"] = mesh.faces
    header = ("ply\nformat binary_little_endian 1.0\n"
              f"element vertex {mesh.n_vertices}\n" + "".join(f"property float {p}\n" for p in props)
              + f"element face {mesh.n_faces}\nproperty list uchar int vertex_indices\nend_header\n")
    with atomic_file(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header.encode("ascii"))
            fh.write(verts.tobytes())
            fh.write(fd.tobytes())
    return path


def _write_obj(tmp: Path, vertices, faces, uvs, *, name: str) -> None:
    safe_name = "".join(c if c.isprintable() else "_" for c in str(name))
    with open(tmp, "w", encoding="ascii", errors="replace") as fh:
        fh.write(f"# faceskin mesh {safe_name}; units mm; vt with v up (1 - v of faceskin's top-left convention)\n")
        np.savetxt(fh, vertices, fmt="v %.17g %.17g %.17g")
        if uvs is not None:
            np.savetxt(fh, np.column_stack([uvs[:, 0], 1.0 - uvs[:, 1]]), fmt="vt %.17g %.17g")
            f1 = faces + 1
            np.savetxt(fh, np.repeat(f1, 2, axis=1), fmt="f %d/%d %d/%d %d/%d")
        else:
            np.savetxt(fh, faces + 1, fmt="f %d %d %d")
