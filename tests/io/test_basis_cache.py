"""The on-disk cache of the generated default basis: location, file name and format, reuse, bad files."""

from pathlib import Path

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.io.basis_cache import cached_default_basis, default_cache_dir, read_cached_tables, write_cached_tables
from faceskin.model.brdf import N_SAMPLES
from faceskin.model.library import default_basis_key


def test_cache_directory(monkeypatch, tmp_path):
    monkeypatch.setenv("FACESKIN_CACHE_DIR", str(tmp_path / "explicit"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "explicit"
    monkeypatch.delenv("FACESKIN_CACHE_DIR")
    assert default_cache_dir() == tmp_path / "xdg" / "faceskin"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert default_cache_dir() == Path.home() / ".cache" / "faceskin"


def test_generated_once_then_read_back(tmp_path):
    fresh = cached_default_basis(cache_dir=tmp_path)
    path = tmp_path / f"basis-{default_basis_key()}.npy"
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # one file, no temporary left behind
    assert fresh.metadata["cache_key"] == default_basis_key() and fresh.space == "linear"
    stored = np.load(path, allow_pickle=False)  # the format: a plain .npy, (1458000, 59) float32, linear
    assert stored.shape == (N_SAMPLES, 59) and stored.dtype == np.float32
    np.testing.assert_array_equal(stored, fresh.tables)
    del stored, fresh
    # a valid file is read, not regenerated: replace it with a marker
    write_cached_tables(path, np.full((N_SAMPLES, 59), 0.125, np.float32))
    cube = cached_default_basis("cube-root", cache_dir=tmp_path)
    assert cube.space == "cube-root" and np.all(cube.tables == np.float32(0.5))
    path.unlink()  # (frees the 344 MB copy in pytest's kept tmp dirs)


def test_bad_files_are_ignored(tmp_path):
    path = tmp_path / "basis.npy"
    assert read_cached_tables(path, 59) is None  # missing
    path.write_bytes(b"not an npy file")
    assert read_cached_tables(path, 59) is None
    np.save(path, np.zeros((10, 59), np.float32))
    assert read_cached_tables(path, 59) is None
    np.save(path, np.zeros((N_SAMPLES, 2), np.float64))
    assert read_cached_tables(path, 2) is None
    np.save(path, np.zeros((N_SAMPLES, 2), np.float32))
    assert read_cached_tables(path, 2).shape == (N_SAMPLES, 2)
    for value in (np.nan, np.inf, -1.0):  # a damaged copy: regenerated, never passed on (issue 18)
        bad = np.zeros((N_SAMPLES, 2), np.float32)
        bad[123_456, 1] = value
        np.save(path, bad)
        assert read_cached_tables(path, 2) is None


def test_an_unwritable_cache_is_skipped(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    write_cached_tables(blocker / "basis.npy", np.zeros((N_SAMPLES, 1), np.float32))  # no error
    assert blocker.read_text() == "not a directory"


def test_unknown_space_fails_before_any_work(tmp_path):
    with pytest.raises(InputError, match="space must be one of"):
        cached_default_basis("log", cache_dir=tmp_path)
    assert not any(tmp_path.iterdir())
