"""The face database: bundles that share content-addressed bases, and database.json."""

import dataclasses
import json

import numpy as np
import pytest

from faceskin.errors import FileFormatError, InputError, MissingFileError, SchemaVersionError
from faceskin.io.database import BASES_DIR, DATABASE_MANIFEST, open_database
from faceskin.io.model_bundle import BASIS_FILE, basis_digest, read_model, write_model
from faceskin.model.brdf import BRDFBasis
from faceskin.model.halfdiff import N_SAMPLES
from faceskin.synth.subject import make_subject
from faceskin.synth.traits import Traits


@pytest.fixture(scope="module")
def small_model():
    rng = np.random.default_rng(5)
    basis = BRDFBasis(rng.uniform(0.0, 1.0, (N_SAMPLES, 2)).astype(np.float32), ("a", "b"))
    m = make_subject(Traits(31, "male", "caucasian"), seed=0, size=16, resolution_mm=5.0, shape="procedural", surface="oil")
    return dataclasses.replace(m, basis=basis, coeffs=np.ascontiguousarray(m.coeffs[..., :2]))


def test_faces_share_one_basis_file(tmp_path, small_model):
    db = open_database(tmp_path / "db", create=True)
    other = dataclasses.replace(small_model, albedo=small_model.albedo * np.float32(0.9))
    db.add_face("a01", small_model, traits={"age": 31}, via="ground-truth", seeds={"subject": 0})
    db.add_face("a02", other, traits={"age": 31}, via="capture", seeds={"subject": 0, "capture": 1})
    bases = sorted((tmp_path / "db" / BASES_DIR).iterdir())
    digest = basis_digest(small_model.basis.tables, small_model.basis.names, small_model.basis.space)
    assert [b.name for b in bases] == [f"{digest}.npz"]
    assert not (tmp_path / "db" / "faces" / "a01" / BASIS_FILE).exists()
    back = open_database(tmp_path / "db")
    assert [r.id for r in back.records] == ["a01", "a02"] and back.records[1].made["via"] == "capture"
    for face_id, m in (("a01", small_model), ("a02", other)):
        r = back.read_face(face_id)
        np.testing.assert_array_equal(r.basis.tables, m.basis.tables)
        np.testing.assert_array_equal(r.albedo, m.albedo)
    manifest = json.loads((tmp_path / "db" / DATABASE_MANIFEST).read_text())
    assert manifest["schema_version"] == 1 and manifest["faces"][0]["bundle"] == "faces/a01"
    # the references are relative: a moved database reads as before
    (tmp_path / "db").rename(tmp_path / "moved")
    np.testing.assert_array_equal(open_database(tmp_path / "moved").read_face("a02").albedo, other.albedo)


def test_a_lone_bundle_stays_self_contained(tmp_path, small_model):
    write_model(tmp_path / "lone", small_model)
    assert (tmp_path / "lone" / BASIS_FILE).is_file()
    assert "ref" not in json.loads((tmp_path / "lone" / "model.json").read_text())["basis"]


def test_a_changed_shared_basis_is_refused(tmp_path, small_model):
    db = open_database(tmp_path / "db", create=True)
    db.add_face("a01", small_model, traits={}, via="ground-truth")
    (file,) = (tmp_path / "db" / BASES_DIR).iterdir()
    other = small_model.basis.tables.copy()
    other[123, 0] += 0.25
    np.savez(file, tables=other, names=np.array(small_model.basis.names, dtype=np.str_),
             space=np.array(small_model.basis.space, dtype=np.str_))  # a valid basis file, other content
    with pytest.raises(FileFormatError, match="sha256") as e:
        db.read_face("a01")
    assert str(file.name) in str(e.value)
    file.unlink()
    with pytest.raises(MissingFileError, match="basis"):
        db.read_face("a01")


def test_resume_replace_and_bad_input(tmp_path, small_model):
    with pytest.raises(MissingFileError, match="database.json"):
        open_database(tmp_path / "none")
    db = open_database(tmp_path / "db", create=True)
    db.add_face("a01", small_model, traits={"age": 31}, via="ground-truth")
    assert "a01" in open_database(tmp_path / "db") and len(db) == 1
    db.add_face("a01", small_model, traits={"age": 32}, via="ground-truth")  # replaced, listed once
    back = open_database(tmp_path / "db")
    assert len(back) == 1 and back.records[0].traits == {"age": 32}
    with pytest.raises(InputError, match="face id"):
        db.add_face("../x", small_model, traits={}, via="ground-truth")
    with pytest.raises(InputError, match="via"):
        db.add_face("a02", small_model, traits={}, via="guess")
    with pytest.raises(InputError):
        db.add_face("a02", small_model, traits={"bad": object()}, via="ground-truth")
    assert not (tmp_path / "db" / "faces" / "a02").exists()  # nothing written for a refused face
    # a bundle without its record (a build killed between the two writes) is not a face
    write_model(tmp_path / "db" / "faces" / "a03", small_model, basis_store=tmp_path / "db" / BASES_DIR)
    assert "a03" not in open_database(tmp_path / "db")
    m = json.loads((tmp_path / "db" / DATABASE_MANIFEST).read_text())
    m["schema_version"] = 9
    (tmp_path / "db" / DATABASE_MANIFEST).write_text(json.dumps(m))
    with pytest.raises(SchemaVersionError, match="database.json"):
        open_database(tmp_path / "db")
    m["schema_version"] = 1
    m["faces"].append(dict(m["faces"][0]))
    (tmp_path / "db" / DATABASE_MANIFEST).write_text(json.dumps(m))
    with pytest.raises(FileFormatError, match="twice"):
        open_database(tmp_path / "db")
    m["faces"] = [{**m["faces"][0], "bundle": "faces/gone"}]
    (tmp_path / "db" / DATABASE_MANIFEST).write_text(json.dumps(m))
    with pytest.raises(FileFormatError, match="not complete"):
        open_database(tmp_path / "db")
