"""SkinModel bundles (faceskin.io.model_bundle) and the atomic writes under them (faceskin.io.atomic)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import faceskin.io.atomic as atomic
import faceskin.io.model_bundle as mb
from faceskin.errors import FileFormatError, InputError, MapError, MissingFileError, SchemaVersionError
from faceskin.io.exr import read_exr, write_channels
from faceskin.io.model_bundle import MissingMapError, read_model, write_model
from faceskin.model.brdf import N_SAMPLES, BRDFBasis
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SCHEMA_VERSION, SkinModel

SIZE = 32
K = 3


def make_model(seed: int = 0, *, size: int = SIZE, k: int = K) -> SkinModel:
    rng = np.random.default_rng(seed)
    n = rng.normal(size=(size, size, 3))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    n[0, 0] = 0.0  # a texel outside every chart
    verts = rng.normal(scale=60.0, size=(200, 3))
    faces = rng.integers(0, 200, size=(300, 3))
    uvs = rng.random((200, 2))
    uvs[:20, 1] = 0.1 + rng.random(20) * 1e-3  # v that 1 - (1 - v) does not restore
    tables = rng.random((N_SAMPLES, k), dtype=np.float32)
    return SkinModel(
        mesh=TriMesh(verts, faces, uvs, name="head"),
        albedo=(rng.random((size, size, 3)) * 0.999).astype(np.float32),
        translucency=(0.5 + 2.0 * rng.random((size, size, 3))).astype(np.float32),
        normal=n.astype(np.float32),
        coeffs=rng.random((size, size, k)).astype(np.float32) * (np.arange(1, k + 1, dtype=np.float32) % 3),  # one all-zero map
        basis=BRDFBasis(tables, tuple(f"merl_{j}" for j in range(k)), "cube-root", {"generator": "test", "seed": seed}),
        eta=1.3 + seed * 1e-3,
        provenance={"made_by": "test_model_bundle", "seed": seed, "nested": {"list": [1, 2.5, "x"]}},
    )


def assert_same_model(a: SkinModel, b: SkinModel) -> None:
    for name in ("albedo", "translucency", "normal", "coeffs"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype == np.float32 and x.shape == y.shape, name
        np.testing.assert_array_equal(x.view(np.uint32), y.view(np.uint32), err_msg=name)
    assert a.mesh.vertices.dtype == b.mesh.vertices.dtype == np.float64
    np.testing.assert_array_equal(a.mesh.vertices.view(np.uint64), b.mesh.vertices.view(np.uint64))
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    np.testing.assert_array_equal(a.mesh.uvs.view(np.uint64), b.mesh.uvs.view(np.uint64))
    assert a.mesh.name == b.mesh.name
    assert a.basis.tables.dtype == b.basis.tables.dtype == np.float32
    np.testing.assert_array_equal(np.asarray(a.basis.tables).view(np.uint32), np.asarray(b.basis.tables).view(np.uint32))
    assert (a.basis.names, a.basis.space, a.basis.metadata) == (b.basis.names, b.basis.space, b.basis.metadata)
    assert a.eta == b.eta and a.provenance == b.provenance


@pytest.fixture(scope="module")
def model() -> SkinModel:
    return make_model(0)


@pytest.fixture()
def bundle(tmp_path, model) -> Path:
    p = tmp_path / "model"
    write_model(p, model)
    return p


def _siblings(p: Path) -> list[str]:
    return sorted(x for x in os.listdir(p.parent) if x != p.name)


# --- round trip -------------------------------------------------------------------


def test_round_trip_is_bit_exact(bundle, model):
    assert sorted(os.listdir(bundle)) == sorted(
        ["model.json", "mesh.ply", "albedo.exr", "translucency.exr", "normal.exr", "coeffs.exr", "basis.npz"]
    )
    back = read_model(bundle)
    assert_same_model(model, back)
    assert back.fit_space == "cube-root" and back.size == SIZE
    assert _siblings(bundle) == []  # no temporaries left


def test_manifest_contents(bundle):
    d = json.loads((bundle / "model.json").read_text())
    assert d["schema_version"] == SCHEMA_VERSION and d["units"] == "mm" and d["fit_space"] == "cube-root"
    assert d["basis"]["names"] == ["merl_0", "merl_1", "merl_2"] and d["basis"]["n_samples"] == N_SAMPLES
    maps = {m["name"]: m for m in d["maps"]}
    assert maps["coeffs"]["channels"] == ["c0", "c1", "c2"] and maps["normal"]["channels"] == ["X", "Y", "Z"]
    assert maps["translucency"]["units"] == "mm"
    assert all(m["size"] == [SIZE, SIZE] for m in maps.values())
    assert sorted(read_exr(bundle / "coeffs.exr")) == ["c0", "c1", "c2"]
    with np.load(bundle / "basis.npz") as z:
        assert z["tables"].shape == (N_SAMPLES, K) and z["tables"].dtype == np.float32
    # np.savez: stored, not compressed (so the tables can be memory-mapped)
    assert (bundle / "basis.npz").stat().st_size > N_SAMPLES * K * 4


def test_memory_mapped_basis(bundle, model):
    back = read_model(bundle, load_basis=False)
    t = back.basis.tables
    assert not t.flags.writeable and not t.flags.owndata  # a read-only view of the file
    np.testing.assert_array_equal(t, model.basis.tables)


def test_rewrite_replaces_the_bundle(tmp_path, model, monkeypatch):
    p = tmp_path / "m"
    write_model(p, model)
    other = make_model(1)
    write_model(p, other)  # renameat2 exchange where available
    assert_same_model(other, read_model(p))
    monkeypatch.setattr(atomic, "exchange_paths", lambda a, b: False)  # the two-rename path
    write_model(p, model)
    assert_same_model(model, read_model(p))
    assert _siblings(p) == []


# --- validation on write ---------------------------------------------------------------


def _with(model: SkinModel, **changes) -> SkinModel:
    fields = {k: getattr(model, k) for k in ("mesh", "albedo", "translucency", "normal", "coeffs", "basis", "eta", "provenance")}
    fields.update(changes)
    return SkinModel(**fields)


def _poke(a: np.ndarray, value, at=(3, 4, 1)) -> np.ndarray:
    a = a.copy()
    a[at] = value
    return a


@pytest.mark.parametrize(
    ("change", "file", "problem"),
    [
        (lambda m: {"albedo": _poke(m.albedo, np.nan)}, "albedo.exr", r"1 NaN/Inf values \(first at row, col, channel \(3, 4, 1\)\)"),
        (lambda m: {"coeffs": _poke(m.coeffs, np.inf)}, "coeffs.exr", "NaN/Inf"),
        (lambda m: {"translucency": _poke(m.translucency, -np.inf)}, "translucency.exr", "NaN/Inf"),
        (lambda m: {"albedo": _poke(m.albedo, 1.0)}, "albedo.exr", r"\[0, 1\)"),
        (lambda m: {"albedo": _poke(m.albedo, -0.01)}, "albedo.exr", r"\[0, 1\)"),
        (lambda m: {"translucency": _poke(m.translucency, 0.0)}, "translucency.exr", "> 0 mm"),
        (lambda m: {"coeffs": _poke(m.coeffs, -1e-6)}, "coeffs.exr", ">= 0"),
        (lambda m: {"normal": _poke(m.normal, 0.5, at=(2, 2, slice(None)))}, "normal.exr", "unit length"),
        (lambda m: {"normal": m.normal[:16, :16]}, "normal.exr", "differs from the albedo's 32x32"),
        (lambda m: {"albedo": m.albedo[:, :30], "translucency": m.translucency[:, :30]}, "albedo.exr", "square"),
        (lambda m: {"coeffs": m.coeffs[:, :, :2]}, "basis.npz", "3 BRDFs but the coefficient map has 2 channels"),
        (lambda m: {"eta": float("nan")}, "model.json", "eta"),
    ],
)
def test_write_rejects_bad_models(tmp_path, model, change, file, problem):
    p = tmp_path / "bad"
    bad = _with(model, **change(model))
    with pytest.raises(FileFormatError, match=rf"bad/{file}: .*{problem}"):
        write_model(p, bad)
    assert not p.exists() and _siblings(p) == []


def test_write_error_types(tmp_path, model):
    with pytest.raises(MapError):
        write_model(tmp_path / "a", _with(model, albedo=_poke(model.albedo, np.nan)))
    basis2 = BRDFBasis(model.basis.tables[:, :2], ("a", "b"), "linear")
    with pytest.raises(FileFormatError, match="basis.npz") as err:
        write_model(tmp_path / "b", _with(model, basis=basis2))
    assert not isinstance(err.value, MapError)


@pytest.mark.parametrize("value, says", [(np.nan, "NaN/Inf"), (-1.0, "negative")])
def test_a_bad_basis_on_write_is_not_blamed_on_the_file(tmp_path, model, value, says):
    """Issue 18: a NaN basis (from a damaged basis cache, or a caller) was reported as 'OUT/basis.npz: basis tables
    have NaN/Inf values', as if the output's file were damaged. The message says the tables are the caller's."""
    tables = model.basis.tables.copy()
    tables[1000, 1] = value
    bad = _with(model, basis=BRDFBasis(tables, model.basis.names, model.basis.space))
    with pytest.raises(FileFormatError, match=f"the basis tables to write have {says} values .*nothing written "
                                              r"\(the bad values come from the model's basis in memory") as err:
        write_model(tmp_path / "out", bad)
    assert str(err.value).startswith(str(tmp_path / "out" / "basis.npz")) and not (tmp_path / "out").exists()


# --- validation on read --------------------------------------------------------------


def _edit_manifest(bundle: Path, edit) -> None:
    p = bundle / "model.json"
    d = json.loads(p.read_text())
    edit(d)
    p.write_text(json.dumps(d))


def test_the_subsurface_option_is_recorded(tmp_path, model):
    import dataclasses

    p = tmp_path / "m"
    write_model(p, dataclasses.replace(model, subsurface="pbd", weighting="normalized", surface_fresnel=False))
    back = read_model(p, load_basis=False)
    assert (back.subsurface, back.weighting, back.surface_fresnel) == ("pbd", "normalized", False)
    assert json.loads((p / "model.json").read_text())["subsurface"] == {"model": "pbd", "weighting": "normalized"}
    _edit_manifest(p, lambda d: (d.pop("subsurface"), d.pop("surface_fresnel")))  # from before: the paper's model
    back = read_model(p, load_basis=False)
    assert (back.subsurface, back.weighting, back.surface_fresnel) == ("dipole", "paper", True)
    _edit_manifest(p, lambda d: d.update(subsurface={"model": "quantized"}))
    with pytest.raises(FileFormatError, match="model.json: subsurface.model must be one of"):
        read_model(p)
    with pytest.raises(InputError, match="choose one of"):
        write_model(tmp_path / "n", dataclasses.replace(model, subsurface="quantized"))


def test_unknown_schema_version(bundle):
    _edit_manifest(bundle, lambda d: d.update(schema_version=SCHEMA_VERSION + 1))
    with pytest.raises(SchemaVersionError, match=rf"model.json: schema_version {SCHEMA_VERSION + 1} is not supported"):
        read_model(bundle)


def test_missing_map(bundle):
    (bundle / "translucency.exr").unlink()
    with pytest.raises(MissingMapError, match="translucency.exr: the translucency map is missing") as err:
        read_model(bundle)
    assert isinstance(err.value, MissingFileError) and isinstance(err.value, MapError)


def test_nan_and_inf_in_maps_on_disk(bundle, model):
    write_channels(bundle / "albedo.exr", _poke(model.albedo, np.nan, at=(5, 6, 2)), ["R", "G", "B"])
    with pytest.raises(MapError, match=r"albedo.exr: albedo map has 1 NaN/Inf values \(first at row, col, channel \(5, 6, 2\)\)"):
        read_model(bundle)
    write_channels(bundle / "albedo.exr", model.albedo, ["R", "G", "B"])
    write_channels(bundle / "coeffs.exr", _poke(model.coeffs, -np.inf), ["c0", "c1", "c2"])
    with pytest.raises(MapError, match="coeffs.exr: coeffs map has 1 NaN/Inf"):
        read_model(bundle)


@pytest.mark.parametrize(
    ("file", "names", "value", "problem"),
    [
        ("coeffs.exr", ["c0", "c1", "c2"], -0.5, "must be >= 0"),
        ("albedo.exr", ["R", "G", "B"], 1.5, r"\[0, 1\)"),
        ("translucency.exr", ["R", "G", "B"], -1.0, "must be > 0 mm"),
    ],
)
def test_out_of_range_maps_on_disk(bundle, model, file, names, value, problem):
    attr = {"coeffs.exr": "coeffs", "albedo.exr": "albedo", "translucency.exr": "translucency"}[file]
    write_channels(bundle / file, _poke(getattr(model, attr), value), names)
    with pytest.raises(MapError, match=f"{file}: .*{problem}"):
        read_model(bundle)


def test_mismatched_sizes_on_disk(bundle, model):
    small = model.normal[:16, :16]
    write_channels(bundle / "normal.exr", small, ["X", "Y", "Z"])
    with pytest.raises(MapError, match="normal.exr: normal map is 16x16 but model.json says 32x32"):
        read_model(bundle)
    # consistent manifest, inconsistent maps
    _edit_manifest(bundle, lambda d: [m.update(size=[16, 16]) for m in d["maps"] if m["name"] == "normal"])
    with pytest.raises(MapError, match="normal.exr: map size 16x16 differs from the albedo's 32x32"):
        read_model(bundle)


def test_wrong_channels_on_disk(bundle, model):
    write_channels(bundle / "albedo.exr", model.albedo, ["X", "Y", "Z"])
    with pytest.raises(MapError, match=r"albedo.exr: albedo map has channels \['X', 'Y', 'Z'\]"):
        read_model(bundle)


def test_basis_disagrees_with_coeffs(bundle, model):
    np.savez(bundle / "basis.npz", tables=model.basis.tables[:, :2], names=np.array(["merl_0", "merl_1"]), space=np.array("cube-root"))
    with pytest.raises(FileFormatError, match="basis.npz: basis has 2 BRDFs but the coefficient map has 3 channels"):
        read_model(bundle)


def test_basis_problems(bundle, model):
    tables = model.basis.tables.copy()
    tables[10, 1] = np.nan
    np.savez(bundle / "basis.npz", tables=tables, names=np.array(model.basis.names), space=np.array("cube-root"))
    with pytest.raises(FileFormatError, match=r"basis.npz: basis tables have NaN/Inf values \(basis BRDFs \['merl_1'\]\)"):
        read_model(bundle)
    read_model(bundle, load_basis=False)  # values are not checked when memory-mapping
    np.savez(bundle / "basis.npz", tables=model.basis.tables, names=np.array(model.basis.names), space=np.array("linear"))
    with pytest.raises(FileFormatError, match="basis.npz: fit space 'linear' disagrees"):
        read_model(bundle)
    np.savez(bundle / "basis.npz", tables=model.basis.tables, names=np.array(["a", "b", "c"]), space=np.array("cube-root"))
    with pytest.raises(FileFormatError, match="basis.npz: basis names"):
        read_model(bundle)
    np.savez(bundle / "basis.npz", tables=model.basis.tables[:1000], names=np.array(model.basis.names), space=np.array("cube-root"))
    with pytest.raises(FileFormatError, match=rf"basis.npz: basis tables must be \[{N_SAMPLES}, n_basis\]"):
        read_model(bundle)


def test_damaged_basis_file(bundle, model):
    data = bytearray((bundle / "basis.npz").read_bytes())
    data[len(data) // 2] ^= 0xFF  # inside the tables: the zip CRC catches it
    (bundle / "basis.npz").write_bytes(bytes(data))
    with pytest.raises(FileFormatError, match="basis.npz: basis tables fail the zip CRC-32 check"):
        read_model(bundle)
    (bundle / "basis.npz").write_bytes(bytes(data[:1000]))
    with pytest.raises(FileFormatError, match="basis.npz"):
        read_model(bundle)
    with pytest.raises(FileFormatError, match="basis.npz"):
        read_model(bundle, load_basis=False)


def test_basis_written_by_numpy_compressed_or_fortran(tmp_path):
    """Bases written by other code: compressed members and Fortran order still read exactly."""
    model = make_model(5, k=1)
    bundle = tmp_path / "k1"
    write_model(bundle, model)
    np.savez_compressed(bundle / "basis.npz", tables=model.basis.tables, names=np.array(model.basis.names), space=np.array("cube-root"))
    np.testing.assert_array_equal(read_model(bundle).basis.tables, model.basis.tables)
    np.testing.assert_array_equal(read_model(bundle, load_basis=False).basis.tables, model.basis.tables)
    np.savez(bundle / "basis.npz", tables=np.asfortranarray(model.basis.tables), names=np.array(model.basis.names), space=np.array("cube-root"))
    back = read_model(bundle)
    np.testing.assert_array_equal(back.basis.tables, model.basis.tables)
    assert back.basis.tables.flags.c_contiguous


def test_incomplete_or_absent_bundles(tmp_path, bundle):
    with pytest.raises(MissingFileError, match="nothing: no such model bundle"):
        read_model(tmp_path / "nothing")
    (bundle / "model.json").unlink()
    with pytest.raises(MissingFileError, match="model.json: not a complete model bundle"):
        read_model(bundle)


def test_bad_manifest(bundle):
    (bundle / "model.json").write_text("{not json")
    with pytest.raises(FileFormatError, match=r"model.json: not valid JSON \(line 1"):
        read_model(bundle)
    (bundle / "model.json").write_text('{"schema_version": 1, "units": "mm", "eta": NaN}')
    with pytest.raises(FileFormatError, match="model.json: non-finite number NaN"):
        read_model(bundle)
    (bundle / "model.json").write_text('{"schema_version": 1, "units": "mm", "eta": 1.3}')
    with pytest.raises(FileFormatError, match="model.json: missing key 'fit_space'"):
        read_model(bundle)


# --- atomicity --------------------------------------------------------------------------


def test_failed_write_keeps_the_previous_bundle(tmp_path, model, monkeypatch):
    p = tmp_path / "m"
    write_model(p, model)
    before = {f: (p / f).read_bytes() for f in os.listdir(p)}
    calls = []

    def failing(path, *args, **kwargs):
        calls.append(path)
        if len(calls) == 3:  # after albedo and translucency: the third map fails midway
            Path(path).write_bytes(b"partial")
            raise OSError("disk full")
        return write_channels(path, *args, **kwargs)

    monkeypatch.setattr(mb, "write_channels", failing)
    with pytest.raises(OSError, match="disk full"):
        write_model(p, make_model(1))
    monkeypatch.undo()
    assert {f: (p / f).read_bytes() for f in os.listdir(p)} == before
    assert_same_model(model, read_model(p))
    assert _siblings(p) == []


_CHILD = r"""
import os, sys, types
import faceskin.io.atomic as at
import faceskin.io.model_bundle as mb
src, dst, mode = sys.argv[1:4]
model = mb.read_model(src)
if mode == "midway":             # killed while writing the maps
    real, n = mb.write_channels, [0]
    def dying(*a, **k):
        n[0] += 1
        if n[0] == 3:
            os._exit(9)
        return real(*a, **k)
    mb.write_channels = dying
elif mode == "window":           # killed between the two renames of the fallback commit
    at.exchange_paths = lambda a, b: False
    real_rename = os.rename
    def rename(a, b):
        real_rename(a, b)
        if ".old-" in os.fspath(b):
            os._exit(9)
    at.os = types.SimpleNamespace(**{**vars(os), "rename": rename})
elif mode == "cleanup":          # killed after the commit, before deleting the old bundle
    at.shutil = types.SimpleNamespace(rmtree=lambda *a, **k: os._exit(9))
mb.write_model(dst, model)
os._exit(0)
"""


@pytest.mark.parametrize(("mode", "expect"), [("midway", "old"), ("window", "old"), ("cleanup", "new")])
def test_killed_writer(tmp_path, model, mode, expect):
    """A writer process killed at any point leaves a bundle that reads whole (old or new)."""
    new_src = tmp_path / "new_src"
    write_model(new_src, make_model(2))
    p = tmp_path / "m"
    write_model(p, model)
    run = subprocess.run([sys.executable, "-c", _CHILD, str(new_src), str(p), mode], capture_output=True, text=True, timeout=120)
    assert run.returncode == 9, run.stderr
    leftovers = [x for x in os.listdir(tmp_path) if atomic.is_temp_name(x)]
    assert leftovers, "the killed writer should have left its temporary behind"
    if mode == "window":
        assert not p.exists()  # killed inside the documented window
    # a stale temporary is never read as the bundle; reading recovers / cleans up
    with pytest.raises(FileFormatError, match="temporary directory of an interrupted write"):
        read_model(tmp_path / leftovers[0])
    back = read_model(p)
    assert_same_model(model if expect == "old" else make_model(2), back)
    assert [x for x in os.listdir(tmp_path) if atomic.is_temp_name(x)] == []
    write_model(p, make_model(3))  # and the next write works
    assert_same_model(make_model(3), read_model(p))


def test_live_writers_temporaries_are_left_alone(tmp_path, model):
    p = tmp_path / "m"
    write_model(p, model)
    live = atomic.temp_sibling(p)  # this process: alive
    live.mkdir()
    other_host = tmp_path / f".m.tmp-otherhost-1-0123abcd"
    other_host.mkdir()
    write_model(p, model)
    read_model(p)
    assert live.is_dir() and other_host.is_dir()


def test_atomic_file_keeps_old_content_on_error(tmp_path):
    p = tmp_path / "f.txt"
    p.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic.atomic_file(p) as tmp:
            tmp.write_text("new, half written")
            raise RuntimeError("killed")
    assert p.read_text() == "old" and os.listdir(tmp_path) == ["f.txt"]
    with atomic.atomic_file(p, durable=True) as tmp:
        tmp.write_text("new")
    assert p.read_text() == "new" and os.listdir(tmp_path) == ["f.txt"]


def test_atomic_dir_requires_its_manifest(tmp_path):
    p = tmp_path / "b"
    with pytest.raises(FileFormatError, match="without its manifest"):
        with atomic.atomic_dir(p, manifest="model.json") as tmp:
            (tmp / "data").write_text("x")
    assert os.listdir(tmp_path) == []
    with atomic.atomic_dir(p, manifest="model.json", durable=True) as tmp:
        (tmp / "model.json").write_text("{}")
    assert os.listdir(p) == ["model.json"]
