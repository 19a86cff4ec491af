"""Issue 18 §1: a command replaces only a bundle of its own kind, never its input, never a folder holding anything else.

Every refusal must be one ``faceskin: error:`` line naming the output path,
exit status 2, and leave every byte of what was there (the user's file, the
input bundle) as it was. The library writers refuse the same at commit time,
so a caller that skips the CLI's early check loses nothing either.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

from faceskin.cli.main import EXIT_USER_ERROR, main
from faceskin.errors import MissingFileError, OutputExistsError
from faceskin.io.atomic import atomic_dir, check_replaceable, is_temp_name, user_path
from faceskin.io.merl import load_basis, write_merl


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _tree(root: Path) -> dict[str, str]:
    """Relative path -> sha256 of every file under ``root`` (what must not change)."""
    return {os.path.relpath(p, root): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(Path(root).rglob("*")) if p.is_file()}


def _refused(code, err, out_path):
    lines = err.strip().splitlines()
    assert code == EXIT_USER_ERROR, err
    assert len(lines) == 1 and lines[0].startswith("faceskin: error:"), err
    assert str(Path(out_path)) in lines[0]
    assert "Traceback" not in err
    return lines[0]


def _user_folder(tmp_path: Path) -> Path:
    d = tmp_path / "thesis_folder"
    d.mkdir()
    (d / "thesis.txt").write_text("four years of work")
    return d


def _fake_capture(tmp_path: Path) -> Path:
    """A folder that is a capture bundle by its manifest (the guard reads nothing else)."""
    cap = tmp_path / "cap"
    (cap / "images").mkdir(parents=True)
    (cap / "rig.json").write_text('{"schema_version": 1}')
    (cap / "images" / "cam00_light000.exr").write_bytes(b"a dome capture that cannot be taken again")
    return cap


def test_synth_into_a_users_folder_is_refused_and_the_file_kept(tmp_path, capsys):
    d = _user_folder(tmp_path)
    code, _, err = _run(["synth", "subject", d, "--size", "16"], capsys)
    line = _refused(code, err, d)
    assert "thesis.txt" in line and "not a model bundle" in line
    assert (d / "thesis.txt").read_text() == "four years of work" and os.listdir(d) == ["thesis.txt"]
    # --overwrite replaces a bundle of the command's kind only, never a user's folder
    code, _, err = _run(["synth", "subject", d, "--size", "16", "--overwrite"], capsys)
    _refused(code, err, d)
    assert (d / "thesis.txt").read_text() == "four years of work"


def test_capture_into_a_users_folder_is_refused(tmp_path, capsys, subject):
    d = _user_folder(tmp_path)
    before = _tree(subject)
    code, _, err = _run(["capture", subject, d, "--image-size", "8", "--lights", "1", "--cameras", "1"], capsys)
    _refused(code, err, d)
    assert _tree(d) == {"thesis.txt": hashlib.sha256(b"four years of work").hexdigest()}
    assert _tree(subject) == before


@pytest.mark.parametrize("variant", ["same", "dot-slash", "trailing-slash", "symlink", "dotdot"])
def test_capture_onto_its_own_subject_is_refused(tmp_path, capsys, subject, monkeypatch, variant):
    monkeypatch.chdir(subject.parent)
    link = tmp_path / "link"
    link.symlink_to(subject)
    out = {"same": subject, "dot-slash": f"./{subject.name}", "trailing-slash": f"{subject}/",
           "symlink": link, "dotdot": subject / ".." / subject.name}[variant]
    before = _tree(subject)
    code, _, err = _run(["capture", subject, out, "--image-size", "8", "--lights", "1", "--cameras", "1",
                         "--overwrite"], capsys)
    line = _refused(code, err, out)
    assert "input" in line
    assert _tree(subject) == before


@pytest.mark.parametrize("variant", ["same", "symlink", "relative"])
def test_fit_onto_its_own_capture_is_refused(tmp_path, capsys, monkeypatch, variant):
    cap = _fake_capture(tmp_path)
    link = tmp_path / "caplink"
    link.symlink_to(cap)
    monkeypatch.chdir(tmp_path)
    out = {"same": cap, "symlink": link, "relative": "cap"}[variant]
    before = _tree(cap)
    code, _, err = _run(["fit", cap, out, "--overwrite"], capsys)
    line = _refused(code, err, out)
    assert "input" in line
    assert _tree(cap) == before


def test_capture_onto_a_model_bundle_is_refused(tmp_path, capsys, subject):
    from faceskin.io.model_bundle import write_model
    from faceskin.io.model_bundle import read_model

    other = tmp_path / "model"
    write_model(other, read_model(subject))
    before = _tree(other)
    for extra in ([], ["--overwrite"]):
        code, _, err = _run(["capture", subject, other, "--image-size", "8", "--lights", "1", "--cameras", "1",
                             *extra], capsys)
        line = _refused(code, err, other)
        assert "is a model bundle, not a capture bundle" in line
    assert _tree(other) == before


def test_fit_onto_a_capture_bundle_is_refused(tmp_path, capsys):
    cap = _fake_capture(tmp_path)
    before = _tree(cap)
    code, _, err = _run(["fit", tmp_path / "another_capture", cap, "--overwrite"], capsys)
    line = _refused(code, err, cap)
    assert "is a capture bundle, not a model bundle" in line
    assert _tree(cap) == before


def test_an_existing_capture_needs_overwrite(tmp_path, capsys, subject):
    out = tmp_path / "cap"
    args = ["capture", subject, out, "--image-size", "8", "--lights", "1", "--cameras", "1"]
    code, _, err = _run(args, capsys)
    assert code == 0, err
    first = _tree(out)
    code, _, err = _run(args + ["--seed", "1"], capsys)
    line = _refused(code, err, out)
    assert "--overwrite" in line
    assert _tree(out) == first
    code, _, err = _run(args + ["--seed", "1", "--overwrite"], capsys)
    assert code == 0, err
    assert _tree(out) != first and not [p for p in os.listdir(tmp_path) if is_temp_name(p)]


@pytest.mark.control
def test_an_empty_folder_may_be_written(tmp_path):
    """Nothing is lost by replacing an empty folder (``mkdir out`` first is common), so it is allowed."""
    (tmp_path / "empty").mkdir()
    check_replaceable(tmp_path / "empty", manifest="model.json", overwrite=False)


def test_the_commit_itself_refuses_a_folder_that_appeared_meanwhile(tmp_path):
    """The check runs again just before the swap: a folder created during a long write is not removed."""
    out = tmp_path / "out"
    with pytest.raises(OutputExistsError, match="thesis.txt"):
        with atomic_dir(out, manifest="model.json") as tmp:
            (tmp / "model.json").write_text("{}")
            out.mkdir()
            (out / "thesis.txt").write_text("written while the fit ran")
    assert os.listdir(out) == ["thesis.txt"]
    assert not [p for p in os.listdir(tmp_path) if is_temp_name(p)]


def test_the_library_writer_refuses_a_users_folder(tmp_path, subject):
    from faceskin.io.model_bundle import read_model, write_model

    d = _user_folder(tmp_path)
    with pytest.raises(OutputExistsError, match="not a model bundle"):
        write_model(d, read_model(subject))
    assert os.listdir(d) == ["thesis.txt"]
    with pytest.raises(OutputExistsError, match="--overwrite"):
        write_model(subject, read_model(subject), overwrite=False)


@pytest.mark.control
def test_user_path_hides_the_temporary_names(tmp_path):
    from faceskin.io.atomic import temp_sibling

    tmp = temp_sibling(tmp_path / "subj")
    assert user_path(tmp / "albedo.exr") == str(tmp_path / "subj" / "albedo.exr")
    assert user_path(tmp_path / "plain") == str(tmp_path / "plain")


# --- basis folders --------------------------------------------------------------------------------------------

def _merl_dir(tmp_path: Path, n: int = 2) -> Path:
    d = tmp_path / "merl"
    d.mkdir()
    for i in range(n):
        write_merl(d / f"b{i}.binary", np.full((1458000, 3), 0.1 * (i + 1)))
    return d


def test_basis_write_refuses_a_users_folder(tmp_path, capsys):
    d = _user_folder(tmp_path)
    code, _, err = _run(["basis", "write", d], capsys)
    _refused(code, err, d)
    assert os.listdir(d) == ["thesis.txt"]


def test_a_basis_reader_skips_temporaries_and_refuses_an_incomplete_folder(tmp_path):
    from faceskin.io.atomic import temp_sibling
    from faceskin.io.manifest import write_json

    d = _merl_dir(tmp_path, 2)
    # a hidden temporary a killed writer left (suffix .binary, as atomic_file names it) is not a basis file
    (temp_sibling(d / "b1.binary", suffix=".binary")).write_bytes(b"half a file")
    assert load_basis(d).names == ("b0", "b1")
    # a folder whose manifest lists a file that is not there is an incomplete copy: refused, never used short
    write_json(d / "basis.json", {"format": "faceskin.basis-merl", "schema_version": 1, "units": "mm",
                                  "n_basis": 3, "files": ["b0.binary", "b1.binary", "b2.binary"]})
    with pytest.raises(MissingFileError, match=r"b2\.binary.*incomplete \(1 of 3"):
        load_basis(d)


def test_a_broken_link_in_a_basis_folder_is_an_error(tmp_path):
    d = _merl_dir(tmp_path, 1)
    (d / "gone.binary").symlink_to(tmp_path / "nowhere.binary")
    with pytest.raises(MissingFileError, match="broken link"):
        load_basis(d)


def test_basis_write_is_atomic_and_lists_its_files(tmp_path, monkeypatch):
    """A writer killed half-way leaves no folder under the name; a complete one carries basis.json."""
    import faceskin.io.merl as merl
    from faceskin.model.brdf import BRDFBasis

    tables = np.full((1458000, 3), 0.2, dtype=np.float32)
    basis = BRDFBasis(tables, ("a", "b", "c"), "linear", {})
    calls = []
    real = merl.write_merl

    def dies_on_the_third(path, rgb):
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        real(path, rgb)

    monkeypatch.setattr(merl, "write_merl", dies_on_the_third)
    with pytest.raises(KeyboardInterrupt):
        merl.write_basis_merl(basis, tmp_path / "basis")
    assert os.listdir(tmp_path) == []  # neither the 2 files written nor a temporary
    monkeypatch.setattr(merl, "write_merl", real)
    paths = merl.write_basis_merl(basis, tmp_path / "basis")
    assert sorted(os.listdir(tmp_path / "basis")) == ["a.binary", "b.binary", "basis.json", "c.binary"]
    assert [p.name for p in paths] == ["a.binary", "b.binary", "c.binary"]
    assert load_basis(tmp_path / "basis").names == ("a", "b", "c")
    with pytest.raises(OutputExistsError, match="existing basis folder"):
        merl.write_basis_merl(basis, tmp_path / "basis", overwrite=False)


def test_an_output_that_is_a_symlink_is_refused_even_with_overwrite(tmp_path):
    """Replacing a link would delete the link, or (followed) a bundle elsewhere that the user did not name."""
    target = tmp_path / "elsewhere"
    target.mkdir()
    (target / "model.json").write_text("{}")
    link = tmp_path / "link"
    link.symlink_to(target)
    with pytest.raises(OutputExistsError, match="symbolic link"):
        check_replaceable(link, manifest="model.json", overwrite=True)
    assert link.is_symlink() and (target / "model.json").read_text() == "{}"


@pytest.mark.parametrize("what", ["user-folder", "model-bundle", "a-file"])
def test_demo_into_a_folder_it_did_not_write_is_refused(tmp_path, capsys, subject, what):
    """``faceskin demo --out DIR`` writes a dozen named files and bundles into DIR: among a user's files (or into
    another bundle) it would replace those of the same names. Refused before any work; an earlier demo's folder
    (one holding report.html, basis/basis.json or subject/model.json) is its own to refresh."""
    from faceskin.experiments.demo import check_demo_output

    out = {"user-folder": lambda: _user_folder(tmp_path), "model-bundle": lambda: subject,
           "a-file": lambda: (tmp_path / "f.txt").write_text("x") and tmp_path / "f.txt"}[what]()
    before = _tree(out) if out.is_dir() else out.read_bytes()
    code, _, err = _run(["demo", "--out", out], capsys)
    _refused(code, err, out)
    assert (_tree(out) if out.is_dir() else out.read_bytes()) == before
    earlier = tmp_path / "earlier"
    (earlier / "basis").mkdir(parents=True)
    (earlier / "basis" / "basis.json").write_text("{}")
    check_demo_output(earlier)  # an interrupted earlier run: allowed
    check_demo_output(tmp_path / "new")
