"""Issue 18 §2-3: the CLI's exit statuses and one-line messages.

Ctrl-C exits 130 and writes nothing; an operating-system error exits 2 (the
README's promise) naming the user's path, never the hidden temporary; a full
disk (an ``OSError`` with no file name) names the path being written; typer's
own usage errors are one ``faceskin: error:`` line with status 2.
"""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from faceskin.cli.main import EXIT_INTERRUPTED, EXIT_OS_ERROR, EXIT_USER_ERROR, main
from faceskin.io.atomic import is_temp_name
from faceskin.model.brdf import BRDFBasis

SRC = str(Path(__file__).resolve().parents[2] / "src")


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("faceskin: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture()
def tiny_basis(monkeypatch):
    """``faceskin basis write`` with a 3-BRDF basis instead of the default 59 (same code path, 100 MB not 2 GB)."""
    import faceskin.cli.basis as cli_basis

    basis = BRDFBasis(np.full((1458000, 3), 0.2, dtype=np.float32), ("a", "b", "c"), "linear", {})
    monkeypatch.setattr(cli_basis, "_basis", lambda basis_dir: basis)
    return basis


@pytest.mark.control
def test_the_readme_and_the_code_agree_on_status_2():
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    assert EXIT_OS_ERROR == EXIT_USER_ERROR == 2
    assert "exit status 2" in readme and "130" in readme


def test_ctrl_c_in_a_command_exits_130_and_writes_nothing(tmp_path, capsys, tiny_basis, monkeypatch):
    import faceskin.io.merl as merl

    def interrupted(path, rgb):
        raise KeyboardInterrupt

    monkeypatch.setattr(merl, "write_merl", interrupted)
    code, _, err = _run(["basis", "write", tmp_path / "basis"], capsys)
    assert code == EXIT_INTERRUPTED == 130
    assert "interrupted" in _one_line(err)
    assert os.listdir(tmp_path) == []


def test_sigint_to_a_running_command_exits_130(tmp_path):
    """A real Ctrl-C (SIGINT) to ``faceskin synth subject`` while it works: status 130, one line, no bundle."""
    out = tmp_path / "subj"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from faceskin.cli.main import run; run()", "synth", "subject", str(out), "--size", "16",
         "--shape", "procedural"],  # the procedural face's marching cubes and SLIM: ~20 s (an ICT face: ~3 s)
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env={**os.environ, "PYTHONPATH": SRC},
        # a job started in the background (CI, `make test &`) inherits SIGINT ignored, and Python then keeps it
        # ignored: give the child the default disposition, as a terminal's Ctrl-C would find it
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        time.sleep(6.0)  # past the imports (about 1.5 s), inside make_subject
        assert proc.poll() is None, "synth finished before the interrupt: make the work longer"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()  # close the pipes whatever happened
    assert proc.returncode == 130, err
    assert "interrupted" in _one_line(err)
    assert not os.path.lexists(out) and not [p for p in os.listdir(tmp_path) if is_temp_name(p)]


def test_an_os_error_names_the_users_path_not_the_temporary(tmp_path, capsys, tiny_basis, monkeypatch):
    import faceskin.io.merl as merl

    def refused(path, rgb):  # the file system refuses a file inside the hidden temporary folder
        raise PermissionError(errno.EPERM, "Operation not permitted", str(path))

    monkeypatch.setattr(merl, "write_merl", refused)
    out = tmp_path / "basis"
    code, _, err = _run(["basis", "write", out], capsys)
    line = _one_line(err)
    assert code == EXIT_OS_ERROR == 2
    assert f"{out}{os.sep}a.binary: Operation not permitted" in line
    assert ".tmp-" not in line
    assert os.listdir(tmp_path) == []


def test_a_full_disk_names_the_path(tmp_path, capsys, tiny_basis, monkeypatch):
    """``write()`` on a full disk raises ENOSPC with no file name; the message still says where."""
    import faceskin.io.merl as merl

    def full(values, scale):  # inside write_merl's open file: what numpy's tofile raises on a full disk
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(merl, "_unscale", full)
    out = tmp_path / "basis"
    code, _, err = _run(["basis", "write", out], capsys)
    line = _one_line(err)
    assert code == 2 and "No space left on device" in line
    assert f"{out}{os.sep}a.binary" in line and ".tmp-" not in line
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("argv, says", [
    (["fit"], "Missing argument"),
    (["capture", "s", "c", "--image-size", "abc"], "--image-size"),
    (["synth", "subject", "out", "--no-such-option"], "No such option"),
    (["render", "m", "o.png", "--size", "1.5"], "--size"),
    (["no-such-command"], "No such command"),
])
def test_usage_errors_are_one_short_line(argv, says, capsys):
    code, out, err = _run(argv, capsys)
    line = _one_line(err)
    assert code == 2 and says in line and line.startswith("faceskin: error: faceskin")
    assert "╭" not in err and "Usage:" not in err and out == ""


@pytest.mark.control
def test_help_still_prints_and_exits_0(capsys):
    code, out, _ = _run(["fit", "--help"], capsys)
    assert code == 0 and "--overwrite" in out


def test_a_full_disk_while_writing_a_png_is_one_clean_error(tmp_path, monkeypatch, capfd):
    """Before: imageio's destructor raised a second OSError after the error line ("Exception ignored ...")."""
    import gc

    import faceskin.io.png as png

    class FullDisk:
        def __init__(self, *a, **k):
            pass

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def write(self, data):
            raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(png, "open", FullDisk, raising=False)
    out = tmp_path / "render.png"
    with pytest.raises(OSError) as info:
        png.write_png(out, np.full((8, 8, 3), 0.5, np.float32))
    gc.collect()
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(out)
    assert "Exception ignored" not in capfd.readouterr().err
    assert os.listdir(tmp_path) == []
