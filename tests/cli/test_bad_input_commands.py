"""Issue 18 §5: the bad-input suite over the newer commands (population build, analyze, edit, register, view, export).

Per command: missing, wrong-kind and corrupted inputs, bad arguments, the
output being the input (or holding it), an existing folder that is not the
command's own kind, an output through a file and an unwritable one. Each case
must end in exactly one ``faceskin: error:`` line with status 2, write no
output and leave every byte under the test's folder as it was (hashed before
and after). ``view`` never starts serving on a bad case (its server's
``__enter__`` fails the test). Unwritable folders are simulated through
``os.access`` (the suite may run as root, which ignores permissions).

The controls (``test_*_control``) check that the valid neighbour of the cases
still works: ``analyze DB DB/analysis`` (where ``faceskin edit`` keeps it, made
by the fixture), re-running it there, and an edit of the same inputs.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest

from faceskin.cli.main import EXIT_USER_ERROR, main

from ..databases import small_subject  # the first 8 BRDFs of the default basis (not all zero on these faces)


def _small_subject(traits, seed: int):
    return small_subject(traits, seed, 16)


@pytest.fixture(scope="module")
def world(tmp_path_factory) -> Path:
    """A folder holding every input the cases use (read-only to them): a model, a two-face database with its
    analysis (made by ``faceskin analyze DB DB/analysis``), a capture-like bundle, a user's folder, a plain
    file, a corrupt model, a corrupt database, a feature-point file."""
    from faceskin.io.database import open_database
    from faceskin.io.model_bundle import write_model
    from faceskin.synth.traits import Traits

    w = tmp_path_factory.mktemp("bad_input_commands")
    write_model(w / "model", _small_subject(Traits(31, "male", "II"), 0))
    db = open_database(w / "db", create=True)
    for i, (gender, skin) in enumerate((("male", "I"), ("female", "VI"))):
        t = Traits(30 + 10 * i, gender, skin)
        db.add_face(f"f{i}", _small_subject(t, i + 1), traits=t.to_dict(), via="ground-truth", seeds={"subject": i})
    code = main(["analyze", str(w / "db"), str(w / "db" / "analysis"), "--points", "200"])
    assert code == 0 and (w / "db" / "analysis" / "traits.npz").is_file()
    (w / "capture").mkdir()
    (w / "capture" / "rig.json").write_text('{"schema_version": 1}')
    (w / "user").mkdir()
    (w / "user" / "thesis.txt").write_text("four years of work")
    (w / "afile.txt").write_text("not a folder")
    (w / "badmodel").mkdir()
    (w / "badmodel" / "model.json").write_text("{oops")
    (w / "baddb").mkdir()
    (w / "baddb" / "database.json").write_text("{oops")
    (w / "landmarks.json").write_text(json.dumps({"points": {"nose_tip": 0}}))
    (w / "bad.glb").write_bytes(b"glTF" + bytes(7))
    return w


def _tree(root: Path) -> dict[str, tuple]:
    """Relative path -> (size, mtime, inode) of every file under ``root``, and the sha256 of the small ones.

    The stat triple changes on any write (faceskin writes replace files: a new inode); hashing the
    bases' 47 MB on each of the hundred cases would cost a second each."""
    def sig(p: Path) -> tuple:
        st = p.stat()
        small = st.st_size < 1 << 20
        return st.st_size, st.st_mtime_ns, st.st_ino, hashlib.sha256(p.read_bytes()).hexdigest() if small else ""

    return {os.path.relpath(p, root): sig(p) for p in sorted(root.rglob("*")) if p.is_file()}


M, DB, OUT = "{w}/model", "{w}/db", "{w}/out"
TRAIT = ["--trait", "female=0.5"]
LM = ["--landmarks", "{w}/landmarks.json"]
FMT = ["--format", "gltf"]
SERVE = ["--no-browser", "--port", "0"]
CASES = [
    # -- population build
    ("population-dataset", ["population", "build", "{w}/newdb", "--dataset", "Z"], "dataset must be one of"),
    ("population-faces-0", ["population", "build", "{w}/newdb", "--dataset", "A", "--faces", "0"], "number of faces"),
    ("population-size-0", ["population", "build", "{w}/newdb", "--size", "0"], "subject_size"),
    ("population-via", ["population", "build", "{w}/newdb", "--via", "photo"], "photo"),
    ("population-lights-abc", ["population", "build", "{w}/newdb", "--lights", "abc"], "'--lights'"),
    ("population-scheduler", ["population", "build", "{w}/newdb", "--faces", "1", "--scheduler", "bogus"],
     "not a scheduler address"),
    ("population-user-folder", ["population", "build", "{w}/user", "--dataset", "A", "--faces", "1"],
     "no database.json"),
    ("population-model-bundle", ["population", "build", M, "--dataset", "A", "--faces", "1"], "no database.json"),
    ("population-corrupt-db", ["population", "build", "{w}/baddb", "--dataset", "A", "--faces", "1"],
     "database.json: not valid JSON"),
    ("population-through-file", ["population", "build", "{w}/afile.txt/db", "--dataset", "A", "--faces", "1"],
     "is not a folder"),
    ("population-unwritable", ["population", "build", "{w}/ro/db", "--dataset", "A", "--faces", "1"],
     "not writable"),
    # -- analyze
    ("analyze-missing-db", ["analyze", "{w}/nodb", OUT], "database.json is missing"),
    ("analyze-db-is-a-model", ["analyze", M, OUT], "database.json is missing"),
    ("analyze-db-is-a-file", ["analyze", "{w}/afile.txt", OUT], "afile.txt"),
    ("analyze-corrupt-db", ["analyze", "{w}/baddb", OUT], "not valid JSON"),
    ("analyze-out-is-db", ["analyze", DB, DB], "is this command's input"),
    ("analyze-out-holds-db", ["analyze", DB, "{w}"], "holds this command's input"),
    ("analyze-out-user-folder", ["analyze", DB, "{w}/user"], "not an analysis folder"),
    ("analyze-out-model", ["analyze", DB, M], "is a model bundle"),
    ("analyze-out-through-file", ["analyze", DB, "{w}/afile.txt/out"], "is not a folder"),
    ("analyze-out-unwritable", ["analyze", DB, "{w}/ro/out"], "not writable"),
    ("analyze-height-0", ["analyze", DB, OUT, "--height", "0"], "height must be >= 1"),
    ("analyze-points-0", ["analyze", DB, OUT, "--points", "0"], "points_per_face"),
    ("analyze-face-unknown", ["analyze", DB, OUT, "--face", "nope"], "'nope'"),
    ("analyze-compare-missing", ["analyze", DB, OUT, "--compare", "{w}/nodb"], "nodb"),
    ("analyze-compare-is-out", ["analyze", DB, OUT, "--compare", OUT], "is this command's input"),
    # -- edit
    ("edit-missing-model", ["edit", "{w}/nomodel", OUT, "--db", DB, *TRAIT], "nomodel"),
    ("edit-model-is-a-db", ["edit", DB, OUT, "--db", DB, *TRAIT], "model.json is missing"),
    ("edit-corrupt-model", ["edit", "{w}/badmodel", OUT, "--db", DB, *TRAIT], "not valid JSON"),
    ("edit-missing-db", ["edit", M, OUT, "--db", "{w}/nodb", *TRAIT], "database.json is missing"),
    ("edit-corrupt-db", ["edit", M, OUT, "--db", "{w}/baddb", *TRAIT], "not valid JSON"),
    ("edit-out-is-model", ["edit", M, M, "--db", DB, *TRAIT], "is this command's input"),
    ("edit-out-inside-model", ["edit", M, "{w}/model/sub", "--db", DB, *TRAIT], "is inside this command's input"),
    ("edit-out-is-db", ["edit", M, DB, "--db", DB, *TRAIT], "is this command's input"),
    ("edit-out-user-folder", ["edit", M, "{w}/user", "--db", DB, *TRAIT], "not a model bundle"),
    ("edit-out-capture", ["edit", M, "{w}/capture", "--db", DB, *TRAIT], "is a capture bundle"),
    ("edit-out-existing-model", ["edit", "{w}/db/faces/f0", M, "--db", DB, *TRAIT], "pass --overwrite"),
    ("edit-out-through-file", ["edit", M, "{w}/afile.txt/out", "--db", DB, *TRAIT], "is not a folder"),
    ("edit-out-unwritable", ["edit", M, "{w}/ro/out", "--db", DB, *TRAIT], "not writable"),
    ("edit-trait-abc", ["edit", M, OUT, "--db", DB, "--trait", "female=abc"], "must be a number"),
    ("edit-trait-unknown", ["edit", M, OUT, "--db", DB, "--trait", "asian=0.5"], "unknown trait 'asian'"),
    ("edit-trait-too-big", ["edit", M, OUT, "--db", DB, "--trait", "female=1.5"], "outside [-1, 1]"),
    ("edit-region", ["edit", M, OUT, "--db", DB, *TRAIT, "--region", "ears"], "regions: all"),
    ("edit-translucency", ["edit", M, OUT, "--db", DB, "--translucency", "1,-2,1"], "three positive numbers"),
    ("edit-features", ["edit", M, OUT, "--db", DB, "--add", "warts=3"], "features: freckles=N"),
    ("edit-no-out", ["edit", M, "--db", DB, *TRAIT], "needs MODEL and OUT"),
    ("edit-seed-abc", ["edit", M, OUT, "--db", DB, "--seed", "abc"], "'--seed'"),
    # -- register
    ("register-missing-model", ["register", "{w}/nomodel", OUT, *LM], "nomodel"),
    ("register-model-is-a-db", ["register", DB, OUT, *LM], "model.json is missing"),
    ("register-corrupt-model", ["register", "{w}/badmodel", OUT, *LM], "not valid JSON"),
    ("register-missing-landmarks", ["register", M, OUT, "--landmarks", "{w}/none.json"], "none.json"),
    ("register-landmarks-not-json", ["register", M, OUT, "--landmarks", "{w}/afile.txt"], "not valid JSON"),
    ("register-landmarks-too-few", ["register", M, OUT, *LM], "landmarks.json"),
    ("register-no-landmarks", ["register", M, OUT], "'--landmarks'"),
    ("register-out-is-model", ["register", M, M, *LM], "is this command's input"),
    ("register-out-is-landmarks", ["register", M, "{w}/landmarks.json", *LM], "is this command's input"),
    ("register-out-user-folder", ["register", M, "{w}/user", *LM], "not a model bundle"),
    ("register-out-db", ["register", M, DB, *LM], "is a face database"),
    ("register-out-existing-model", ["register", "{w}/db/faces/f0", M, *LM], "pass --overwrite"),
    ("register-out-through-file", ["register", M, "{w}/afile.txt/out", *LM], "is not a folder"),
    ("register-out-unwritable", ["register", M, "{w}/ro/out", *LM], "not writable"),
    ("register-modes", ["register", M, OUT, *LM, "--modes", "-1"], "--modes must be >= 0"),
    ("register-sigma", ["register", M, OUT, *LM, "--sigma", "0"], "--sigma must be > 0"),
    ("register-smoothing-nan", ["register", M, OUT, *LM, "--smoothing", "nan"], "--smoothing must be >= 0"),
    ("register-max-distance", ["register", M, OUT, *LM, "--max-distance", "-1"], "--max-distance must be > 0"),
    ("register-size", ["register", M, OUT, *LM, "--size", "0"], "--size must be in 4..16384"),
    ("register-refine", ["register", M, OUT, *LM, "--refine", "-2"], "--refine must be >= 0"),
    # -- view (a bad case must fail before serving)
    ("view-missing", ["view", "{w}/nomodel", *SERVE], "nomodel"),
    ("view-db", ["view", DB, *SERVE], "model.json is missing"),
    ("view-capture", ["view", "{w}/capture", *SERVE], "model.json"),
    ("view-corrupt", ["view", "{w}/badmodel", *SERVE], "not valid JSON"),
    ("view-a-file", ["view", "{w}/afile.txt", *SERVE], "afile.txt"),
    ("view-nan-map", ["view", "{w}/nanmodel", *SERVE], "albedo.exr"),
    ("view-glb-missing", ["view", "{w}/none.glb", *SERVE], "no such .glb file"),
    ("view-glb-garbage", ["view", "{w}/bad.glb", *SERVE], "bad.glb"),
    ("view-port-negative", ["view", M, "--no-browser", "--port", "-1"], "port must be an integer"),
    ("view-port-big", ["view", M, "--no-browser", "--port", "70000"], "port must be an integer"),
    ("view-port-abc", ["view", M, "--no-browser", "--port", "abc"], "'--port'"),
    # -- export
    ("export-missing", ["export", "{w}/nomodel", OUT, *FMT], "nomodel"),
    ("export-db", ["export", DB, OUT, *FMT], "model.json is missing"),
    ("export-corrupt", ["export", "{w}/badmodel", OUT, *FMT], "not valid JSON"),
    ("export-nan-map", ["export", "{w}/nanmodel", OUT, *FMT], "albedo.exr"),
    ("export-out-is-model", ["export", M, M, *FMT], "is this command's input"),
    ("export-out-inside-model", ["export", M, "{w}/model/x", *FMT], "is inside this command's input"),
    ("export-out-user-folder", ["export", M, "{w}/user", *FMT], "not a bundle with export.json"),
    ("export-out-other-model", ["export", M, "{w}/db/faces/f0", *FMT], "is a model bundle"),
    ("export-out-a-file", ["export", M, "{w}/afile.txt", *FMT], "is not a folder"),
    ("export-out-through-file", ["export", M, "{w}/afile.txt/out", *FMT], "is not a folder"),
    ("export-out-unwritable", ["export", M, "{w}/ro/out", *FMT], "not writable"),
    ("export-format", ["export", M, OUT, "--format", "obj"], "gltf, blender, mitsuba, pbrt"),
    ("export-no-format", ["export", M, OUT], "'--format'"),
    ("export-size-0", ["export", M, OUT, *FMT, "--size", "0"], "--size and --spp must be >= 1"),
    ("export-thickness-0", ["export", M, OUT, *FMT, "--thickness", "0"], "--thickness > 0"),
    ("export-camera-text", ["export", M, OUT, *FMT, "--camera", "a,b"], "--camera"),
    ("export-camera-inside", ["export", M, OUT, *FMT, "--camera", "0,0,0"], "no skin faces the point"),
    ("export-light-text", ["export", M, OUT, *FMT, "--light", "1,2"], "--light"),
    ("export-light-inside", ["export", M, OUT, *FMT, "--light", "0,0,0"], "no skin faces the point"),
]


@pytest.fixture(scope="module")
def nan_model(world) -> Path:
    """A copy of the model whose albedo has one NaN texel (a corrupted map)."""
    import shutil

    from faceskin.io.exr import read_channels, write_channels

    bad = world / "nanmodel"
    shutil.copytree(world / "model", bad, symlinks=True)
    a = read_channels(bad / "albedo.exr", ["R", "G", "B"])
    a[3, 3, 0] = np.nan
    write_channels(bad / "albedo.exr", a, ["R", "G", "B"])
    return bad


@pytest.mark.parametrize("case, argv, says", CASES, ids=[c[0] for c in CASES])
def test_a_bad_input_is_one_line_and_destroys_nothing(world, nan_model, capsys, monkeypatch, case, argv, says):
    import faceskin.cli.outputs as outputs
    from faceskin.viewer.server import ViewerServer

    ro = world / "ro"
    ro.mkdir(exist_ok=True)
    real_access = os.access
    monkeypatch.setattr(outputs.os, "access",
                        lambda p, mode, **k: False if Path(p) == ro else real_access(p, mode, **k))
    monkeypatch.setattr(ViewerServer, "__enter__", lambda self: pytest.fail("a bad case started serving"))
    before = _tree(world)
    args = [a.format(w=world) for a in argv]
    code = main(args)
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == EXIT_USER_ERROR, (case, err)
    assert len(lines) == 1 and lines[0].startswith("faceskin: error:") and "Traceback" not in err, (case, err)
    assert says in lines[0], (case, lines[0])
    assert _tree(world) == before, case  # nothing changed, nothing destroyed
    for fresh in ("out", "newdb", "ro/out", "ro/db", "model/sub", "model/x"):
        assert not (world / fresh).exists(), (case, fresh)
    assert not [p.name for p in world.iterdir() if p.name.startswith(".")], case  # no temporary left


@pytest.mark.control
def test_analyze_into_the_database_again_control(world, capsys):
    """The valid neighbour: ``analyze DB DB/analysis`` (made by the fixture) may run again there: it refreshes its
    own analysis, the only folder kind it replaces."""
    before = (world / "db" / "analysis" / "analysis.json").stat().st_mtime_ns
    assert main(["analyze", str(world / "db"), str(world / "db" / "analysis"), "--points", "200"]) == 0
    assert (world / "db" / "analysis" / "analysis.json").stat().st_mtime_ns != before
    assert not [p for p in (world / "db").iterdir() if p.name.startswith(".")]
    capsys.readouterr()


@pytest.mark.control
def test_an_edit_of_the_same_inputs_control(world, tmp_path, capsys):
    from faceskin.io.model_bundle import read_model

    out = tmp_path / "edited"
    assert main(["edit", str(world / "model"), str(out), "--db", str(world / "db"), *TRAIT]) == 0, \
        capsys.readouterr().err
    assert read_model(out).provenance["edit"]["traits"] == {"female": 0.5}
