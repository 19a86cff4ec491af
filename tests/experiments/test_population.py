"""The paper's datasets (Table 1) and the inclusive one as face specs; `faceskin population build`."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from faceskin.cli.main import main
from faceskin.errors import InputError
from faceskin.experiments.population import TABLE1_B, dataset_specs, face_seed
from faceskin.synth.traits import CONDITIONS, SKIN_TYPES


def test_dataset_a_is_one_person_under_seven_conditions():
    specs = dataset_specs("A", seed=3)
    assert [s.traits.condition for s in specs] == list(CONDITIONS)
    assert len({s.seed for s in specs}) == 1  # one person
    assert {(s.traits.age, s.traits.gender, s.traits.skin_type) for s in specs} == {(31, "male", "caucasian")}


def test_dataset_b_follows_table1_and_subsets_are_stratified():
    specs = dataset_specs("B", seed=0)
    assert len(specs) == 87 == sum(r[0] for r in TABLE1_B)
    rows = Counter((s.traits.skin_type, s.traits.gender, s.traits.condition in ("lotion", "makeup")) for s in specs)
    assert rows[("caucasian", "male", False)] == 50 and rows[("asian", "male", False)] == 20
    assert rows[("caucasian", "female", True)] == 6 and rows[("asian", "female", True)] == 2
    for s in specs:  # ages inside their row's range
        row = next(r for r in TABLE1_B if r[2] == s.traits.skin_type and r[3] == s.traits.gender
                   and s.traits.condition in r[1])
        assert row[4][0] <= s.traits.age <= row[4][1]
    sub = dataset_specs("B", 24, seed=0)
    counts = Counter((s.traits.skin_type, s.traits.gender, s.traits.condition == "normal") for s in sub)
    assert len(sub) == 24 and len(counts) == 6  # every row of Table 1 kept
    assert counts[("caucasian", "male", True)] == 14  # 24 x 50/87 = 13.8
    assert len({s.seed for s in specs}) == 87 and len({s.face_id for s in specs}) == 87


def test_inclusive_is_balanced_and_seeds_are_reproducible():
    specs = dataset_specs("inclusive", 42, seed=1)
    types = Counter(s.traits.skin_type for s in specs)
    assert all(types[t] == 7 for t in SKIN_TYPES)
    for t in SKIN_TYPES:  # every condition and both genders within each type
        mine = [s.traits for s in specs if s.traits.skin_type == t]
        assert {x.condition for x in mine} == set(CONDITIONS) and {x.gender for x in mine} == {"male", "female"}
    assert all(13 <= s.traits.age <= 80 for s in specs)
    assert dataset_specs("inclusive", 42, seed=1) == specs and dataset_specs("inclusive", 42, seed=2) != specs
    assert face_seed(1, 5) == specs[5].seed
    with pytest.raises(InputError, match="dataset"):
        dataset_specs("C")
    with pytest.raises(InputError, match="at most 87"):
        dataset_specs("B", 88)


def test_cli_builds_resumes_and_reports_bad_input(tmp_path, capsys):
    db = tmp_path / "db"
    assert main(["population", "build", str(db), "--dataset", "A", "--faces", "2", "--size", "32"]) == 0
    first = capsys.readouterr().out
    assert "2 built" in first and "a-normal" in first
    man = json.loads((db / "database.json").read_text())
    assert [f["id"] for f in man["faces"]] == ["a-normal", "a-cold"]
    assert {f["made"]["via"] for f in man["faces"]} == {"ground-truth"}
    stamp = (db / "faces/a-normal/model.json").stat().st_mtime_ns
    assert main(["population", "build", str(db), "--dataset", "A", "--faces", "2", "--size", "32"]) == 0
    again = capsys.readouterr().out
    assert "already built, skipped" in again and "0 built, 2 already there" in again
    assert (db / "faces/a-normal/model.json").stat().st_mtime_ns == stamp
    assert main(["population", "build", str(db), "--dataset", "Z"]) == 2
    assert "dataset must be one of" in capsys.readouterr().err
    assert main(["population", "build", str(db), "--via", "photo", "--size", "32"]) == 2


def test_a_local_cluster_builds_the_same_database_byte_for_byte(tmp_path):
    import filecmp

    from faceskin.experiments.faces import FaceBuildOptions
    from faceskin.experiments.population import build_population

    opts = FaceBuildOptions(subject_size=32, via="ground-truth")
    build_population(tmp_path / "here", "inclusive", n_faces=3, options=opts, seed=5, progress=False)
    build_population(tmp_path / "there", "inclusive", n_faces=3, options=opts, seed=5, scheduler="processes:2",
                     progress=False)
    files = sorted(p.relative_to(tmp_path / "here") for p in (tmp_path / "here").rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "there") for p in (tmp_path / "there").rglob("*") if p.is_file())
    assert len(files) > 10 and all(filecmp.cmp(tmp_path / "here" / f, tmp_path / "there" / f, shallow=False)
                                   for f in files)


def test_a_users_folder_is_not_made_into_a_database(tmp_path, capsys):
    folder = tmp_path / "thesis"
    folder.mkdir()
    (folder / "thesis.txt").write_text("years of work")
    assert main(["population", "build", str(folder), "--dataset", "A", "--faces", "1", "--size", "32"]) == 2
    assert "no database.json" in capsys.readouterr().err
    assert sorted(p.name for p in folder.iterdir()) == ["thesis.txt"]
