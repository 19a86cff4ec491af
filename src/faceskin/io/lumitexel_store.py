"""The lumitexel store: every lumitexel of a capture, tile by tile, in memory or as a directory of memory maps.

Layout of a store on disk (written by
:func:`faceskin.fit.lumitexels.extract_lumitexels` with ``store_dir``,
read by :meth:`LumitexelStore.open`)::

    lumitexels.json       format, schema version, units (mm), tile size, counts' totals, filter, full well,
                          the input's warnings and counted problems
    surfels.npz           the SurfelSet: position, normal, area, uv, face, bary, horizon_normal, texels,
                          mesh_vertices, mesh_faces, mesh_uvs
    rig.npz               light_position, light_intensity, camera_center (mm)
    counts.npz            the LumitexelCounts, one (N,) int64 array per field
    tiles/tNNNNN/         offsets.npy (n + 1,) int64; camera.npy, light.npy (M,) int16; fr_cos.npy (M, 3) float32

Samples arrive camera by camera (and light by light within a camera) as
chunks of one tile; a *sink* collects them (:class:`MemoryTileSink` in
memory, :class:`DiskTileSink` as files, so a paper-scale capture, ~0.5 G
samples of 16 bytes, never has to fit in memory) and at the end sorts every
tile into CSR order (samples of a surfel contiguous, by camera then light).
The directory is written atomically (:func:`faceskin.io.atomic.atomic_dir`),
its manifest last (:func:`write_store_meta`).
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from faceskin.errors import FileFormatError, InputError
from faceskin.io.atomic import is_temp_name, recover
from faceskin.io.manifest import ManifestFields, check_schema, read_json, write_json
from faceskin.model.lumitexel import COUNT_FIELDS, LumitexelCounts, LumitexelTile
from faceskin.model.mesh import TriMesh
from faceskin.model.surfels import Surfels, SurfelSet

__all__ = ["STORE_FORMAT", "STORE_MANIFEST", "STORE_SCHEMA_VERSION", "DiskTileSink", "LumitexelStore",
           "MemoryTileSink", "write_store_meta"]

STORE_MANIFEST = "lumitexels.json"
STORE_FORMAT = "faceskin.lumitexels"
STORE_SCHEMA_VERSION = 1


@dataclass(eq=False)
class LumitexelStore:
    """All lumitexels of a capture, tile by tile (:func:`faceskin.fit.lumitexels.extract_lumitexels`).

    Attributes
    ----------
    surfel_set : SurfelSet
    counts : LumitexelCounts
    tile_size : int
    light_position : (L, 3) float64, light_intensity : (L, 3) float64
    camera_center : (C, 3) float64
    full_well : float
    n_missing_images : int
        (camera, light) pairs of the rig without an image.
    filter : str
    path : Path or None
        The store directory (None: in memory).
    warnings : list of str
        One line per problem of the input (:mod:`faceskin.fit.lumitexels`, "Bad input").
    input_counts : dict of str -> int
        The problems counted (:data:`faceskin.fit.input_report.INPUT_COUNT_FIELDS`).
    tile_arrays : list
        Per tile, a dict of its CSR arrays (``offsets``, ``camera``, ``light``,
        ``fr_cos``; in memory) or the directory of their ``.npy`` files (on disk).
    """

    surfel_set: SurfelSet
    counts: LumitexelCounts
    tile_size: int
    light_position: np.ndarray
    light_intensity: np.ndarray
    camera_center: np.ndarray
    full_well: float
    n_missing_images: int = 0
    filter: str = "bilinear"
    path: Path | None = None
    warnings: list = field(default_factory=list)
    input_counts: dict = field(default_factory=dict)
    tile_arrays: list = field(default_factory=list, repr=False)

    # ...................................................... shape ...
    @property
    def n_surfels(self) -> int:
        return len(self.surfel_set)

    @property
    def n_tiles(self) -> int:
        return len(self.tile_arrays)

    @property
    def surfels(self) -> Surfels:
        return self.surfel_set.surfels

    @property
    def texels(self) -> np.ndarray | None:
        return self.surfel_set.texels

    @property
    def size(self) -> int | None:
        return self.surfel_set.size

    def tile_range(self, k: int) -> tuple[int, int]:
        """Global surfel range ``(start, stop)`` of tile ``k``."""
        start = k * self.tile_size
        return start, min(start + self.tile_size, self.n_surfels)

    def tile(self, k: int) -> LumitexelTile:
        """Tile ``k`` (memory-mapped when the store is on disk)."""
        if not 0 <= k < self.n_tiles:
            raise InputError(f"tile index {k} outside [0, {self.n_tiles})")
        start, stop = self.tile_range(k)
        t = self.tile_arrays[k]
        if isinstance(t, (str, os.PathLike)):
            d = Path(t)
            t = {name: np.load(d / f"{name}.npy", mmap_mode="r") for name in ("offsets", "camera", "light", "fr_cos")}
        s = self.surfels
        return LumitexelTile(start=start, stop=stop, offsets=np.asarray(t["offsets"]), camera=t["camera"],
                             light=t["light"], fr_cos=t["fr_cos"], position=s.position[start:stop],
                             normal=s.normal[start:stop], light_position=self.light_position,
                             camera_center=self.camera_center)

    def tiles(self) -> Iterator[LumitexelTile]:
        """Every tile in order."""
        for k in range(self.n_tiles):
            yield self.tile(k)

    def summary(self) -> dict:
        """Totals of the counts plus sample statistics per lumitexel."""
        out = self.counts.totals()
        n = self.counts.n_samples
        out.update(n_surfels=self.n_surfels, n_tiles=self.n_tiles, n_missing_images=int(self.n_missing_images),
                   mean_samples=float(n.mean()) if n.size else 0.0, max_samples=int(n.max(initial=0)),
                   n_empty=int(np.count_nonzero(n == 0)))
        out.update({k: int(v) for k, v in self.input_counts.items()})
        return out

    # ...................................................... disk ...
    @classmethod
    def open(cls, path: str | os.PathLike) -> LumitexelStore:
        """Open a store written by :func:`faceskin.fit.lumitexels.extract_lumitexels` with ``store_dir``.

        Raises
        ------
        MissingFileError
            No store at ``path``, or no manifest (its manifest is written last:
            not a complete store).
        SchemaVersionError
            Another schema version.
        FileFormatError
            Not a lumitexel store, or inconsistent files.
        """
        path = Path(path)
        if is_temp_name(path.name):
            raise FileFormatError(path, "is the temporary directory of an interrupted write, not a lumitexel store")
        recover(path, manifest=STORE_MANIFEST)
        mfile = path / STORE_MANIFEST
        man = read_json(mfile)
        f = ManifestFields(mfile)
        f.string(man, "format")  # required here; check_schema compares it
        check_schema(f, man, fmt=STORE_FORMAT, version=STORE_SCHEMA_VERSION)
        n_tiles, tile_size = f.integer(man, "n_tiles"), f.integer(man, "tile_size")
        full_well, n_missing = f.number(man, "full_well"), f.integer(man, "n_missing_images")
        filter_ = f.string(man, "filter")
        size = f.get(man, "size")
        if size is not None and (isinstance(size, bool) or not isinstance(size, int)):
            f.fail(f"'size' must be an integer or null, got {size!r}")
        kind = f.string(man, "kind")
        warnings = [str(w) for w in f.items(man, "warnings")]
        input_counts = {str(k): int(v) for k, v in f.mapping(man, "input_counts").items()}
        try:
            with np.load(path / "surfels.npz") as z:
                surfels = Surfels(position=z["position"], normal=z["normal"], area=z["area"], uv=z["uv"],
                                  face=z["face"], bary=z["bary"])
                hn = z["horizon_normal"]
                texels = z["texels"] if "texels" in z.files else None
                mesh = TriMesh(z["mesh_vertices"], z["mesh_faces"], z["mesh_uvs"] if "mesh_uvs" in z.files else None)
            with np.load(path / "rig.npz") as z:
                lp, li, cc = z["light_position"], z["light_intensity"], z["camera_center"]
            with np.load(path / "counts.npz") as z:
                counts = LumitexelCounts(**{k: z[k] for k in (*COUNT_FIELDS, "n_cameras")})
        except (OSError, KeyError, ValueError) as exc:
            raise FileFormatError(path, f"incomplete or corrupt lumitexel store ({exc})") from None
        tiles = [path / "tiles" / f"t{k:05d}" for k in range(n_tiles)]
        for d in tiles:
            if not (d / "offsets.npy").is_file():
                raise FileFormatError(d, "lumitexel tile missing")
        sset = SurfelSet(surfels=surfels, horizon_normal=hn, mesh=mesh, texels=texels, size=size, kind=kind)
        return cls(surfel_set=sset, counts=counts, tile_size=tile_size, light_position=lp, light_intensity=li,
                   camera_center=cc, full_well=full_well, n_missing_images=n_missing, filter=filter_, path=path,
                   warnings=warnings, input_counts=input_counts, tile_arrays=tiles)


class MemoryTileSink:
    """Chunks of samples per tile, kept in memory.

    A chunk holds one camera's samples of one tile: the surfels' local index
    in the tile (uint16 while tiles have at most 65,536 surfels), the light
    (int16) and ``fr_cos`` (3 x float32): 16 bytes a sample, the camera once.
    """

    def __init__(self):
        self.chunks: dict[int, list] = {}

    def add(self, tile: int, local, camera: int, light, fr_cos) -> None:
        """Keep one chunk of tile ``tile``: local surfel indices, the camera, lights (int16), ``fr_cos`` (float32)."""
        self.chunks.setdefault(tile, []).append((local, camera, light, fr_cos))

    def close(self) -> None:
        """Nothing to release: the tiles are the arrays :meth:`finish` returned."""

    def _load(self, tile: int) -> list:
        return self.chunks.pop(tile, [])

    def _save(self, tile: int, arrays: dict):
        return arrays

    def finish(self, tile: int, start: int, stop: int):
        """Tile ``tile`` (global surfels ``start:stop``) in CSR order: its arrays, or (on disk) their directory."""
        parts = self._load(tile)
        if parts:
            local = np.concatenate([p[0] for p in parts]).astype(np.int64)
            camera = np.concatenate([np.full(p[0].size, p[1], np.int16) for p in parts])
            light = np.concatenate([p[2] for p in parts])
            fr_cos = np.concatenate([p[3] for p in parts])
        else:
            local = np.zeros(0, np.int64)
            camera = light = np.zeros(0, np.int16)
            fr_cos = np.zeros((0, 3), np.float32)
        order = np.argsort(local, kind="stable")  # chunks arrive camera-major, light-minor: keep that order
        counts = np.bincount(local, minlength=stop - start)
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        arrays = {"offsets": offsets, "camera": camera[order], "light": light[order], "fr_cos": fr_cos[order]}
        return self._save(tile, arrays)


class DiskTileSink(MemoryTileSink):
    """Chunks of samples per tile as ``.npz`` files, tiles as ``.npy`` files (memory-mappable).

    A tile's chunks are removed as it is finished, so the disk holds about
    one copy of the samples at any time (16 bytes each).
    """

    def __init__(self, root: Path):
        super().__init__()
        self.root = root
        self.chunk_dir = root / "chunks"
        self.chunk_dir.mkdir()
        (root / "tiles").mkdir()
        self.n_chunks: dict[int, int] = {}

    def add(self, tile, local, camera, light, fr_cos):
        k = self.n_chunks.get(tile, 0)
        np.savez(self.chunk_dir / f"t{tile:05d}_{k:06d}.npz", local=local, camera=np.int16(camera), light=light,
                 fr_cos=fr_cos)
        self.n_chunks[tile] = k + 1

    def _load(self, tile):
        parts = []
        for k in range(self.n_chunks.get(tile, 0)):
            f = self.chunk_dir / f"t{tile:05d}_{k:06d}.npz"
            with np.load(f) as z:
                parts.append((z["local"], int(z["camera"]), z["light"], z["fr_cos"]))
            f.unlink()
        return parts

    def _save(self, tile, arrays):
        d = self.root / "tiles" / f"t{tile:05d}"
        d.mkdir()
        for name, a in arrays.items():
            np.save(d / f"{name}.npy", a)
        return d

    def close(self):
        shutil.rmtree(self.chunk_dir, ignore_errors=True)


def write_store_meta(root: Path, store: LumitexelStore) -> None:
    """Write the store's surfels, rig, counts and (last) its manifest into ``root`` (the tiles are already there).

    ``root`` is the temporary directory of :func:`~faceskin.io.atomic.atomic_dir`; the manifest is what makes
    the store complete.
    """
    s = store.surfel_set
    geo = dict(position=s.surfels.position, normal=s.surfels.normal, area=s.surfels.area, uv=s.surfels.uv,
               face=s.surfels.face, bary=s.surfels.bary, horizon_normal=s.horizon_normal,
               mesh_vertices=s.mesh.vertices, mesh_faces=s.mesh.faces)
    if s.texels is not None:
        geo["texels"] = s.texels
    if s.mesh.uvs is not None:
        geo["mesh_uvs"] = s.mesh.uvs
    np.savez(root / "surfels.npz", **geo)
    np.savez(root / "rig.npz", light_position=store.light_position, light_intensity=store.light_intensity,
             camera_center=store.camera_center)
    np.savez(root / "counts.npz", **store.counts.as_dict())
    write_json(root / STORE_MANIFEST, {
        "format": STORE_FORMAT, "schema_version": STORE_SCHEMA_VERSION, "units": "mm",
        "n_surfels": store.n_surfels, "n_tiles": store.n_tiles, "tile_size": store.tile_size,
        "size": s.size, "kind": s.kind, "filter": store.filter, "full_well": store.full_well,
        "n_missing_images": store.n_missing_images, "totals": store.counts.totals(),
        "warnings": list(store.warnings), "input_counts": dict(store.input_counts),
        "sample_record": "camera int16, light int16, fr_cos 3 x float32 = L / (I / d^2)",
    })
