"""The ``faceskin`` command: help, info, basis, synth/render, and one-line errors with a non-zero exit."""

import json
import subprocess
import sys

import numpy as np

from faceskin.cli.main import EXIT_USER_ERROR, main
from faceskin.io.merl import MERL_FILE_SIZE, read_merl, write_merl


def _run(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_help_lists_the_commands(capsys):
    code, out, _ = _run(["--help"], capsys)
    assert code == 0
    for cmd in ("info", "basis", "synth", "capture", "render", "demo", "register", "population", "export"):
        assert cmd in out


def test_info_on_a_merl_file(tmp_path, capsys):
    rgb = np.full((1458000, 3), 0.25)
    write_merl(tmp_path / "grey.binary", rgb)
    code, out, _ = _run(["info", str(tmp_path / "grey.binary")], capsys)
    assert code == 0 and "1458000" in out and "0.25" in out


def test_truncated_merl_is_one_line_error(tmp_path, capsys):
    p = tmp_path / "bad.binary"
    write_merl(p, np.zeros((1458000, 3)))
    with open(p, "r+b") as fh:
        fh.truncate(MERL_FILE_SIZE - 100)
    code, out, err = _run(["info", str(p)], capsys)
    assert code == EXIT_USER_ERROR
    lines = err.strip().splitlines()
    assert len(lines) == 1 and str(p) in lines[0] and lines[0].startswith("faceskin: error:")


def test_missing_path_and_unknown_file(tmp_path, capsys):
    code, _, err = _run(["info", str(tmp_path / "nothing")], capsys)
    assert code == EXIT_USER_ERROR and "no such file" in err
    (tmp_path / "empty_dir").mkdir()
    code, _, err = _run(["info", str(tmp_path / "empty_dir")], capsys)
    assert code == EXIT_USER_ERROR and "empty_dir" in err


def test_bad_traits_and_usage_errors(tmp_path, capsys):
    code, _, err = _run(["synth", "subject", str(tmp_path / "s"), "--traits", "colour=blue"], capsys)
    assert code == EXIT_USER_ERROR and "unknown trait" in err
    code, _, _ = _run(["render"], capsys)  # missing arguments: click's usage error
    assert code == 2


def test_basis_plot_from_a_merl_directory(tmp_path, capsys):
    d = tmp_path / "merl"
    d.mkdir()
    wi = np.linspace(0.05, 0.3, 1458000)
    write_merl(d / "a.binary", np.stack([wi, wi, wi], 1))
    write_merl(d / "b.binary", np.full((1458000, 3), 0.3))
    code, out, _ = _run(["basis", "plot", str(tmp_path / "sheet.png"), "--basis", str(d)], capsys)
    assert code == 0
    assert (tmp_path / "sheet.png").stat().st_size > 1000


def test_bad_rig_in_a_capture_is_one_line_error(tmp_path, capsys):
    cap = tmp_path / "cap"
    cap.mkdir()
    rig = {"schema_version": 1, "units": "mm",
           "cameras": [{"name": "cam00", "K": [[500, 0, 8], [0, 500, 6], [0, 0, 1]],
                        "R": [[1, 0, 0], [0, 2, 0], [0, 0, 1]], "t": [0, 0, 500], "width": 16, "height": 12}],
           "lights": [{"name": "l0", "position": [0, 0, 1000], "intensity": [1, 1, 1], "radius": 0}],
           "exposures": [1.0], "full_well": None, "head_center": [0, 0, 0], "head_radius": 150, "metadata": {}}
    (cap / "rig.json").write_text(json.dumps(rig))
    code, _, err = _run(["info", str(cap)], capsys)
    assert code == EXIT_USER_ERROR
    assert "rig.json" in err and len(err.strip().splitlines()) == 1


def test_console_script_prints_no_traceback(tmp_path):
    p = tmp_path / "short.binary"
    p.write_bytes(b"\x00" * 64)
    proc = subprocess.run([sys.executable, "-c", "from faceskin.cli.main import run; run()", "info", str(p)],
                          capture_output=True, text=True)
    assert proc.returncode == EXIT_USER_ERROR
    assert "Traceback" not in proc.stderr and str(p) in proc.stderr


def test_basis_write_writes_59_merl_files(tmp_path, capsys):
    code, out, _ = _run(["basis", "write", str(tmp_path / "basis")], capsys)
    assert code == 0
    files = sorted((tmp_path / "basis").glob("*.binary"))
    assert len(files) == 59
    assert all(f.stat().st_size == MERL_FILE_SIZE for f in files)
    assert np.all(read_merl(files[0]) >= 0)


def test_an_unwritable_output_folder_is_one_line_error(tmp_path, capsys):
    """An output folder the file system refuses (here: a path through a file) is one line naming it, status 2."""
    from faceskin.cli.main import EXIT_OS_ERROR

    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    out = blocker / "demo_out"
    code, _, err = _run(["demo", "--quick", "--out", str(out)], capsys)
    lines = err.strip().splitlines()
    assert code == EXIT_OS_ERROR == 2
    assert len(lines) == 1 and lines[0].startswith("faceskin: error:") and str(out) in lines[0]
    assert blocker.read_text() == "not a folder"  # nothing written over it


def test_info_on_a_model_bundle_lists_its_parameters(tmp_path, capsys):
    """``faceskin info`` prints SkinModel.parameters(): every name, its range and the maps' channel means."""
    from faceskin.io.model_bundle import write_model
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    model = make_subject(Traits(), seed=0, size=16)
    write_model(tmp_path / "m", model)
    code, out, _ = _run(["info", str(tmp_path / "m")], capsys)
    assert code == 0
    for p in model.parameters():
        assert p.name in out and p.interval in out
    assert f"{model.albedo.reshape(-1, 3).mean(axis=0)[0]:.4g}" in out
    assert "dipole, paper weighting" in out and "Fr(eta, n.wi) fs" in out


def test_fit_refuses_an_unknown_surface_term(tmp_path, capsys):
    code, _, err = _run(["fit", str(tmp_path / "capture"), str(tmp_path / "out"), "--surface", "shiny"], capsys)
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--surface" in err and "shiny" in err


def test_render_with_an_adaptive_pass(tmp_path, capsys):
    """``--adaptive-spp`` / ``--irradiance-size`` reach the renderer: a small model rendered both ways."""
    from faceskin.io.exr import read_rgb
    from faceskin.io.model_bundle import write_model
    from faceskin.model.brdf import BRDFBasis
    from faceskin.model.skin import SkinModel
    from faceskin.synth.face import procedural_face

    mesh, _ = procedural_face(resolution_mm=4.0, seed=0, max_faces=8000)
    s = 32
    model = SkinModel(mesh=mesh, albedo=np.full((s, s, 3), 0.5, np.float32),
                      translucency=np.ones((s, s, 3), np.float32), normal=np.zeros((s, s, 3), np.float32),
                      coeffs=np.full((s, s, 1), 1.0, np.float32),
                      basis=BRDFBasis(np.full((1458000, 1), 0.05, np.float32), ("flat",)), eta=1.3)
    write_model(tmp_path / "m", model)
    one = tmp_path / "one.png"
    two = tmp_path / "two.png"
    base = ["render", str(tmp_path / "m"), "--size", "48", "--integrator", "texture", "--spp", "1"]
    assert _run(base + [str(one)], capsys)[0] == 0
    assert _run(base + [str(two), "--adaptive-spp", "16", "--irradiance-size", "64"], capsys)[0] == 0
    a, b = read_rgb(one.with_suffix(".exr")), read_rgb(two.with_suffix(".exr"))
    assert a.shape == b.shape == (48, 48, 3) and not np.array_equal(a, b)
    # the silhouette's pixels take fractional coverage in the adaptive pass: values between the face and black

    def dim(img):
        y = img.sum(axis=2)
        return np.count_nonzero((y > 0) & (y < 0.5 * np.median(y[y > 0])))

    assert dim(b) > dim(a)
