"""Issue 18 §3-4 through the CLI: bad arguments are one ``faceskin: error:`` line with status 2, before any work.

Before: ``--traits age=abc`` was a ``ValueError`` traceback, ``--camera RIG.json:99``
an ``IndexError``, ``--camera RIG.json:-1`` silently the last camera, a light or
an eye inside the head a black image, ``render OUT.exr`` a PNG overwritten by
its own EXR, and a deeply nested rig.json a ``RecursionError`` in ``info``.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from faceskin.cli.main import EXIT_USER_ERROR, main


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _error(code, err) -> str:
    lines = err.strip().splitlines()
    assert code == EXIT_USER_ERROR, err
    assert len(lines) == 1 and lines[0].startswith("faceskin: error:") and "Traceback" not in err, err
    return lines[0]


@pytest.fixture(scope="module")
def rig_json(tmp_path_factory) -> Path:
    from faceskin.io.rig_json import write_rig
    from faceskin.rig.dome import make_dome

    p = tmp_path_factory.mktemp("rig") / "rig.json"
    write_rig(p, make_dome(2, 3, 16))
    return p


@pytest.mark.parametrize("age", ["abc", "31.5", ""])
def test_a_bad_age_is_one_line(tmp_path, capsys, age):
    code, _, err = _run(["synth", "subject", tmp_path / "s", "--size", "16", "--traits", f"age={age}"], capsys)
    line = _error(code, err)
    assert "age" in line and repr(age) in line
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("index, says", [("99", "'99'"), ("abc", "'abc'"), ("-1", "'-1'")])
def test_a_bad_rig_camera_index_is_one_line(tmp_path, capsys, subject, rig_json, index, says):
    code, _, err = _run(["render", subject, tmp_path / "o.png", "--camera", f"{rig_json}:{index}"], capsys)
    line = _error(code, err)
    assert "0..2" in line and says in line and str(rig_json) in line
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option, value, says", [
    ("--light", "300,250,700:abc", "--light intensity"),
    ("--light", "x,y,z", "--light position"),
    ("--light", "300,250,700:-5", "must be >= 0"),
    ("--light", "0,0,0", "inside or behind the head"),
    ("--camera", "0,0,0", "inside or behind the head"),
    ("--camera", "nan,0,700", "finite"),
])
def test_bad_lights_and_eyes_are_one_line(tmp_path, capsys, subject, option, value, says):
    code, _, err = _run(["render", subject, tmp_path / "o.png", "--size", "8", option, value], capsys)
    line = _error(code, err)
    assert says in line
    assert list(tmp_path.iterdir()) == []


def test_render_refuses_an_exr_output_name(tmp_path, capsys, subject):
    """``render OUT.exr`` wrote the PNG at OUT.exr, then the EXR over it: one of the two was lost, silently."""
    code, _, err = _run(["render", subject, tmp_path / "o.exr", "--size", "8"], capsys)
    assert ".png" in _error(code, err)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.control
def test_a_valid_render_still_works(tmp_path, capsys, subject, rig_json):
    """The control: the checks above refuse only what they should (a rig camera, a light outside the head)."""
    code, _, err = _run(["render", subject, tmp_path / "o.png", "--camera", f"{rig_json}:2",
                         "--light", "300,250,700", "--integrator", "none"], capsys)
    assert code == 0, err
    assert (tmp_path / "o.png").stat().st_size > 0 and (tmp_path / "o.exr").stat().st_size > 0


def test_info_on_a_deeply_nested_rig_is_one_line(tmp_path, capsys):
    cap = tmp_path / "cap"
    cap.mkdir()
    (cap / "rig.json").write_text('{"schema_version": ' + "[" * 100_000 + "]" * 100_000 + "}")
    code, _, err = _run(["info", cap], capsys)
    line = _error(code, err)
    assert "rig.json" in line and "nested too deeply" in line


def test_info_on_an_absurd_rig_is_one_line(tmp_path, capsys, rig_json):
    cap = tmp_path / "cap"
    cap.mkdir()
    d = json.loads(rig_json.read_text())
    d["lights"][0]["intensity"] = [1e308, 1e308, 1e308]
    (cap / "rig.json").write_text(json.dumps(d))
    code, _, err = _run(["info", cap], capsys)
    assert "beyond any light" in _error(code, err)


# --- checked before the work (issue 18 §4 "late checks") ---------------------------------------------------------

@pytest.mark.parametrize("args, says", [
    (["--size", "0"], "--size"),
    (["--k", "-1"], "--k"),
    (["--nmf-points", "0"], "--nmf-points"),
])
def test_fit_arguments_are_checked_before_the_capture_is_read(tmp_path, capsys, args, says):
    """The capture does not exist: the argument's error comes first, so it came before any work."""
    code, _, err = _run(["fit", tmp_path / "no_capture", tmp_path / "m", *args], capsys)
    assert says in _error(code, err)


def test_an_output_through_a_file_is_refused_before_the_work(tmp_path, capsys):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    code, _, err = _run(["fit", tmp_path / "no_capture", blocker / "m"], capsys)
    line = _error(code, err)
    assert "cannot be created" in line and str(blocker) in line
    assert blocker.read_text() == "not a folder"


@pytest.fixture(scope="module")
def tiny_capture(tmp_path_factory, subject) -> Path:
    out = tmp_path_factory.mktemp("cap") / "cap"
    code = main(["capture", str(subject), str(out), "--image-size", "8", "--lights", "1", "--cameras", "1"])
    assert code == 0
    return out


def test_fit_k_beyond_the_basis_is_refused_before_the_fit(tmp_path, capsys, tiny_capture, monkeypatch):
    """Before the fix the error came after the lumitexels (34 s at the default size): now before fit_capture."""
    import faceskin.fit.pipeline as pipeline

    def no_fit(*args, **kwargs):
        raise AssertionError("fit_capture ran before --k was checked")

    monkeypatch.setattr(pipeline, "fit_capture", no_fit)
    code, _, err = _run(["fit", tiny_capture, tmp_path / "m", "--size", "16", "--k", "1000"], capsys)
    assert "--k 1000" in _error(code, err) and "59" in err
    assert not (tmp_path / "m").exists()


def test_a_tiny_full_well_is_one_line(tmp_path, capsys, tiny_capture):
    """A full_well far below the images' values (every pixel saturated). Before: ValueError (zero-size array)."""
    import shutil

    cap = tmp_path / "cap"
    shutil.copytree(tiny_capture, cap)
    d = json.loads((cap / "rig.json").read_text())
    d["full_well"] = 1e-9
    (cap / "rig.json").write_text(json.dumps(d))
    code, _, err = _run(["fit", cap, tmp_path / "m", "--size", "16", "--k", "1", "--nmf-points", "100"], capsys)
    line = _error(code, err)
    assert "full_well is 1e-09" in line and str(cap / "images") in line
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize("size", ["0", "-3", "100000"])
def test_synth_size_is_checked_before_the_subject_is_made(tmp_path, capsys, size):
    import time

    t0 = time.perf_counter()
    code, _, err = _run(["synth", "subject", tmp_path / "s", "--size", size], capsys)
    assert "--size" in _error(code, err) and time.perf_counter() - t0 < 5  # was: an error after 50 s


def test_info_reads_the_image_headers_of_a_capture(tmp_path, capsys, tiny_capture):
    """A 0-byte image was counted as present; now its header is read and it is an error naming it."""
    import shutil

    cap = tmp_path / "cap"
    shutil.copytree(tiny_capture, cap)
    code, out, err = _run(["info", cap], capsys)
    assert code == 0 and "1 of 1 present" in out, err
    image = next((cap / "images").rglob("*.exr"))
    image.write_bytes(b"")
    code, _, err = _run(["info", cap], capsys)
    assert str(image) in _error(code, err)


@pytest.mark.parametrize("value", [float("nan"), -1.0])
def test_info_refuses_a_basis_that_render_would(tmp_path, capsys, value):
    """``info`` skipped the basis tables and exited 0 on NaN or negative values that ``render`` refuses."""
    import numpy as np

    from faceskin.io.model_bundle import write_model
    from faceskin.model.brdf import BRDFBasis
    from faceskin.model.mesh import TriMesh
    from faceskin.model.skin import SkinModel

    rng = np.random.default_rng(0)
    n = np.zeros((4, 4, 3), np.float32)
    n[..., 2] = 1.0
    tables = np.full((1458000, 1), 0.1, np.float32)
    write_model(tmp_path / "m", SkinModel(TriMesh(rng.random((5, 3)), [[0, 1, 2], [2, 3, 4]], rng.random((5, 2))),
                                          np.full((4, 4, 3), 0.3, np.float32), np.ones((4, 4, 3), np.float32), n,
                                          np.full((4, 4, 1), 0.5, np.float32), BRDFBasis(tables, ("b0",), "linear")))
    code, _, err = _run(["info", tmp_path / "m"], capsys)
    assert code == 0, err
    tables[1000, 0] = value
    np.savez(tmp_path / "m" / "basis.npz", tables=tables, names=np.array(["b0"]), space=np.array("linear"))
    code, _, err = _run(["info", tmp_path / "m"], capsys)
    assert str(tmp_path / "m" / "basis.npz") in _error(code, err)


def test_fit_strict_turns_the_input_warnings_into_an_error(tmp_path, capsys, tiny_capture, monkeypatch):
    """A warning a user may mean (missing images) exits 0 by default; under --strict it is status 2, nothing written."""
    from types import SimpleNamespace

    import faceskin.fit.pipeline as pipeline

    monkeypatch.setattr(pipeline, "fit_capture", lambda *a, **k: SimpleNamespace(
        warnings=["3 of 300 images missing; their samples are left out"]))
    code, _, err = _run(["fit", tiny_capture, tmp_path / "m", "--size", "16", "--k", "1", "--strict"], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and lines[0].startswith("warning: 3 of 300 images missing")
    assert lines[-1].startswith("faceskin: error:") and "--strict" in lines[-1] and "nothing written" in lines[-1]
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize("what", ["lights", "cameras"])
def test_a_rig_with_more_lights_or_cameras_than_images_is_an_error(tmp_path, capsys, tiny_capture, monkeypatch, what):
    """Issue 18: rig.json with more lights than images was fitted ('nothing useful') with exit 0. A light (camera)
    with no image at all means rig.json does not describe the images: an error before the fit, saying what to do.
    (A single missing image stays a warning, an error under --strict: the test above.)"""
    import shutil

    import faceskin.fit.pipeline as pipeline

    cap = tmp_path / "cap"
    shutil.copytree(tiny_capture, cap)
    d = json.loads((cap / "rig.json").read_text())
    for i in range(1, 4):
        extra = json.loads(json.dumps(d[what][0]))
        extra["name"] = f"extra{i}"
        d[what].append(extra)
    (cap / "rig.json").write_text(json.dumps(d))
    monkeypatch.setattr(pipeline, "fit_capture", lambda *a, **k: pytest.fail("the fit ran"))
    code, _, err = _run(["fit", cap, tmp_path / "m", "--size", "16", "--k", "1"], capsys)
    line = _error(code, err)
    assert f"3 of its 4 {what} have no image" in line and "'extra1'" in line and "List only the captured" in line
    assert str(cap) in line and not (tmp_path / "m").exists()


def test_render_with_the_studio_and_a_shipped_environment(tmp_path, capsys, subject):
    code, _, _ = _run(["render", subject, tmp_path / "o.png", "--size", "16", "--spp", "1", "--studio",
                       "--env", "courtyard", "--env-samples", "4", "--env-rotate", "90"], capsys)
    assert code == 0 and (tmp_path / "o.png").is_file() and (tmp_path / "o.exr").is_file()


def test_a_broken_environment_map_is_one_line(tmp_path, capsys, subject):
    import numpy as np

    from faceskin.io.exr import write_rgb

    bad = tmp_path / "env.exr"
    env = np.full((4, 8, 3), 0.5, np.float32)
    env[0, 0, 0] = np.nan
    write_rgb(bad, env)
    code, _, err = _run(["render", subject, tmp_path / "o.png", "--size", "8", "--env", str(bad)], capsys)
    line = _error(code, err)
    assert "env.exr" in line and "NaN" in line
    assert not (tmp_path / "o.png").exists()
