"""A database of faces: model bundles that share their bases, and ``database.json`` (PAPER.md §7).

Layout (ARCHITECTURE.md "On-disk bundles")::

    DB/
      database.json          manifest: schema version, one record per face (below); rewritten atomically
      bases/<sha256>.npz     each basis once, named by the digest of its content
                             (:func:`faceskin.io.model_bundle.basis_digest`), checked on read
      faces/<id>/            one model bundle per face; its model.json refers to its basis in bases/

``database.json``::

    {"format": "faceskin.database", "schema_version": 1, "units": "mm",
     "faces": [{"id": "b017", "traits": {...}, "bundle": "faces/b017",
                "made": {"via": "ground-truth" | "capture", "seeds": {...}, "faceskin": "0.1.0"}}, ...]}

A face is added by writing its bundle (atomic, :func:`faceskin.io.model_bundle.write_model`)
and then the manifest (atomic): a build killed between the two leaves a
complete bundle without a record, which the next build writes again; a
record is never listed before its bundle is whole. A model bundle of the
database reads as any other (:func:`faceskin.io.model_bundle.read_model`);
a lone bundle (written without a basis store) keeps its own ``basis.npz``.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import faceskin
from faceskin.errors import FileFormatError, InputError, MissingFileError, OutputExistsError
from faceskin.io.atomic import atomic_file, recover
from faceskin.io.manifest import ManifestFields, check_schema, dumps_json, read_json, write_json
from faceskin.io.model_bundle import MODEL_MANIFEST, read_model, write_model
from faceskin.model.skin import SkinModel

__all__ = ["BASES_DIR", "DATABASE_FORMAT", "DATABASE_MANIFEST", "DATABASE_SCHEMA_VERSION", "FACES_DIR", "VIA",
           "Database", "FaceEntry", "open_database"]

DATABASE_MANIFEST = "database.json"
DATABASE_FORMAT = "faceskin.database"
DATABASE_SCHEMA_VERSION = 1
BASES_DIR = "bases"
FACES_DIR = "faces"
VIA = ("ground-truth", "capture")
"""How a face's model was made: the synthetic ground truth as it is, or fitted from a (virtual) capture."""
_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


@dataclass(frozen=True)
class FaceEntry:
    """One face of a database: its id, traits, bundle (relative to the database) and how it was made."""

    id: str
    traits: dict
    bundle: str
    made: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"id": self.id, "traits": dict(self.traits), "bundle": self.bundle, "made": dict(self.made)}


def _check_id(face_id, where) -> str:
    if not isinstance(face_id, str) or not _ID.match(face_id):
        raise InputError(f"{where}: a face id is 1-64 letters, digits, '_', '.' or '-' (not first), "
                         f"got {face_id!r}")
    return face_id


class Database:
    """A face database on disk (module docstring); :func:`open_database` opens or creates one."""

    def __init__(self, root: Path, records: dict[str, FaceEntry]):
        self.root = root
        self._records = records

    @property
    def manifest(self) -> Path:
        return self.root / DATABASE_MANIFEST

    @property
    def records(self) -> list[FaceEntry]:
        """The faces, in the order they were added."""
        return list(self._records.values())

    def __contains__(self, face_id) -> bool:
        return face_id in self._records

    def __len__(self) -> int:
        return len(self._records)

    def add_face(self, face_id: str, model: SkinModel, *, traits: dict, via: str, seeds: dict | None = None,
                 durable: bool = False) -> FaceEntry:
        """Write ``model`` as face ``face_id`` (its basis into ``bases/`` once) and record it.

        A face already recorded is replaced (its bundle atomically, then the record).
        ``via`` is one of :data:`VIA`; ``traits`` and ``seeds`` must be JSON.
        Nothing is written for a refused face.
        """
        self._entry(face_id, traits, via, seeds)  # refuse before writing anything
        write_model(self.bundle_path(face_id), model, durable=durable, basis_store=self.basis_store)
        return self.record_face(face_id, traits=traits, via=via, seeds=seeds, durable=durable)

    @property
    def basis_store(self) -> Path:
        """``bases/``: where the database's bundles keep their bases (``write_model(..., basis_store=)``)."""
        return self.root / BASES_DIR

    def bundle_path(self, face_id: str) -> Path:
        """Where face ``face_id``'s bundle goes (``faces/<id>``)."""
        return self.root / FACES_DIR / _check_id(face_id, self.manifest)

    def record_face(self, face_id: str, *, traits: dict, via: str, seeds: dict | None = None,
                    durable: bool = False) -> FaceEntry:
        """Record a face whose complete bundle is already at :meth:`bundle_path` (written by a worker)."""
        record = self._entry(face_id, traits, via, seeds)
        if not (self.bundle_path(face_id) / MODEL_MANIFEST).is_file():
            raise MissingFileError(self.bundle_path(face_id) / MODEL_MANIFEST, "the face's bundle is not complete")
        self._records.pop(face_id, None)
        self._records[face_id] = record
        self._write_manifest(durable=durable)
        return record

    def _entry(self, face_id, traits, via, seeds) -> FaceEntry:
        """The record of a face, checked: its id, ``via``, and that the manifest with it is JSON."""
        _check_id(face_id, self.manifest)
        if via not in VIA:
            raise InputError(f"{self.manifest}: via must be one of {VIA}, got {via!r}")
        made = {"via": via, "seeds": dict(seeds or {}), "faceskin": faceskin.__version__}
        record = FaceEntry(id=face_id, traits=dict(traits), bundle=f"{FACES_DIR}/{face_id}", made=made)
        candidate = self._manifest_dict()
        candidate["faces"] = [*(r for r in candidate["faces"] if r["id"] != face_id), record.to_json()]
        dumps_json(candidate, path=self.manifest)  # unserialisable traits fail here
        return record

    def read_face(self, face_id: str, *, load_basis: bool = True) -> SkinModel:
        """The model bundle of a recorded face."""
        if face_id not in self._records:
            raise InputError(f"{self.manifest}: no face {face_id!r} (faces: {len(self)})")
        return read_model(self.root / self._records[face_id].bundle, load_basis=load_basis)

    def _manifest_dict(self) -> dict:
        return {"format": DATABASE_FORMAT, "schema_version": DATABASE_SCHEMA_VERSION, "units": "mm",
                "faces": [r.to_json() for r in self._records.values()]}

    def _write_manifest(self, *, durable: bool = False) -> None:
        with atomic_file(self.manifest, durable=durable) as tmp:
            write_json(tmp, self._manifest_dict())


def open_database(root, *, create: bool = False) -> Database:
    """The database at ``root``; with ``create`` an empty one is made where none is.

    Raises MissingFileError (no database there and not ``create``),
    OutputExistsError (``create`` in a folder that holds files but no database),
    FileFormatError / SchemaVersionError naming ``database.json`` (bad
    manifest, a record whose bundle is not complete, duplicate ids).
    """
    root = Path(root)
    manifest = root / DATABASE_MANIFEST
    recover(manifest)
    if not manifest.is_file():
        if not create:
            raise MissingFileError(manifest, "no face database here (database.json is missing)")
        if root.exists() and not root.is_dir():
            raise InputError(f"{root}: not a directory")
        if root.is_dir():
            held = sorted(p.name for p in root.iterdir() if not p.name.startswith("."))
            if held:  # a user's folder: never made into (or mixed with) a database
                raise OutputExistsError(root, f"holds {', '.join(repr(n) for n in held[:3])}"
                                              f"{' ...' if len(held) > 3 else ''} but no database.json: not a face "
                                              "database; choose an empty or new folder")
        root.mkdir(parents=True, exist_ok=True)
        db = Database(root, {})
        db._write_manifest()
        return db
    d = read_json(manifest)
    f = ManifestFields(manifest)
    check_schema(f, d, fmt=DATABASE_FORMAT, version=DATABASE_SCHEMA_VERSION)
    records: dict[str, FaceEntry] = {}
    for i, r in enumerate(f.items(d, "faces")):
        w = f"faces[{i}]."
        face_id = f.string(r, "id", w)
        if not _ID.match(face_id):
            f.fail(f"{w}id {face_id!r} is not a face id")
        if face_id in records:
            f.fail(f"face id {face_id!r} is listed twice")
        bundle = f.string(r, "bundle", w)
        if os.path.isabs(bundle) or ".." in Path(bundle).parts:
            f.fail(f"{w}bundle must be a path inside the database, got {bundle!r}")
        if not (root / bundle / MODEL_MANIFEST).is_file():
            raise FileFormatError(manifest, f"face {face_id!r}: its bundle {root / bundle} is not complete")
        made = f.mapping(r, "made", w, default={})
        if made.get("via") not in VIA:
            f.fail(f"{w}made.via must be one of {VIA}, got {made.get('via')!r}")
        records[face_id] = FaceEntry(id=face_id, traits=f.mapping(r, "traits", w), bundle=bundle, made=made)
    return Database(root, records)
