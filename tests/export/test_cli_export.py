"""``faceskin export``: one-line errors for a bad format, a missing or bad model; an atomic output directory."""

import numpy as np
import pytest

from faceskin.cli.main import main


@pytest.fixture(scope="module")
def bundle(subject, tmp_path_factory):
    from faceskin.io.model_bundle import write_model

    path = tmp_path_factory.mktemp("model") / "face"
    write_model(path, subject)
    return path


def _one_line(capsys):
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("faceskin: error:"), err
    return err


def test_bad_format(bundle, tmp_path, capsys):
    assert main(["export", str(bundle), str(tmp_path / "out"), "--format", "obj"]) == 2
    assert "gltf, blender, mitsuba, pbrt" in _one_line(capsys)
    assert not (tmp_path / "out").exists()


def test_missing_model(tmp_path, capsys):
    assert main(["export", str(tmp_path / "none"), str(tmp_path / "out"), "--format", "gltf"]) == 2
    assert "none" in _one_line(capsys)


def test_nan_map_is_one_error(bundle, tmp_path, capsys):
    import shutil

    from faceskin.io.exr import read_channels, write_channels

    bad = tmp_path / "bad"
    shutil.copytree(bundle, bad, symlinks=True)
    a = read_channels(bad / "albedo.exr", ["R", "G", "B"])
    a[3, 3, 0] = np.nan
    write_channels(bad / "albedo.exr", a, ["R", "G", "B"])
    assert main(["export", str(bad), str(tmp_path / "out"), "--format", "mitsuba"]) == 2
    assert "albedo" in _one_line(capsys)
    assert not (tmp_path / "out").exists()


def test_export_writes_a_directory(bundle, tmp_path, capsys):
    out = tmp_path / "pbrt"
    assert main(["export", str(bundle), str(out), "--format", "pbrt", "--size", "32", "--spp", "4"]) == 0
    assert (out / "scene.pbrt").is_file() and (out / "export.json").is_file()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary sibling left
