"""Issue 18 §5: seeded mutations of valid files end in a ``FaceskinError`` or a correct read, never another exception.

Per parser (rig.json, sensor.json, model.json, OBJ, PLY, EXR): truncations,
bit flips, and for the JSON manifests edits of one value to an extreme
(huge, tiny, negative, NaN-like text, a wrong type). A few hundred cases
each, seeded, so that a failure reproduces; a case that reads must read
back a value the validators accept (no exception is the only requirement
here; the plausibility of what reads is :mod:`tests.io.test_bad_input`'s).
"""

from __future__ import annotations

import collections
import copy
import json
import os
from pathlib import Path

import numpy as np
import pytest

from faceskin.errors import FaceskinError

FUZZ_SCALE = int(os.environ.get("FACESKIN_FUZZ_SCALE", "1"))
"""Multiplies the number of mutations (``benchmarks/bad_input_tally.py --fuzz-scale N``: the longer run)."""
N_BYTE_CASES = 200 * FUZZ_SCALE
N_VALUE_CASES = 300 * FUZZ_SCALE
TALLY: collections.Counter = collections.Counter()
"""(file name, "error" | "read") -> mutations, over the session (read by benchmarks/bad_input_tally.py)."""
EXTREMES = [1e308, -1e308, 1e-300, -1.0, 0, 2 ** 63, True, None, "abc", [], {}, [[[[1]]]], 0.5, 1e38, 3]


def _byte_mutations(data: bytes, rng: np.random.Generator):
    """Truncations, bit flips and overwritten runs of ``data``."""
    for i in range(N_BYTE_CASES):
        kind = i % 3
        if kind == 0:
            yield data[: int(rng.integers(0, len(data)))]
        elif kind == 1:
            b = bytearray(data)
            for _ in range(int(rng.integers(1, 4))):
                j = int(rng.integers(0, len(b)))
                b[j] ^= 1 << int(rng.integers(0, 8))
            yield bytes(b)
        else:
            b = bytearray(data)
            j = int(rng.integers(0, len(b)))
            b[j:j + 8] = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
            yield bytes(b)


def _leaves(obj, path=()):
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, path + (k,))
    elif isinstance(obj, list) and obj:
        for k, v in enumerate(obj):
            yield from _leaves(v, path + (k,))
    else:
        yield path


def _value_mutations(d: dict, rng: np.random.Generator):
    """``d`` with one leaf (a number, string, ...) replaced by an extreme value."""
    leaves = list(_leaves(d))
    for _ in range(N_VALUE_CASES):
        path = leaves[int(rng.integers(0, len(leaves)))]
        e = copy.deepcopy(d)
        node = e
        for k in path[:-1]:
            node = node[k]
        node[path[-1]] = EXTREMES[int(rng.integers(0, len(EXTREMES)))]
        yield e


def _must_be_clean(read, path: Path, content: bytes):
    path.write_bytes(content)
    try:
        read(path)
    except FaceskinError:
        TALLY[path.name, "error"] += 1
    except Exception as exc:  # the failure: say which mutation, so it can be replayed
        (path.parent / "failing_case").write_bytes(content)
        raise AssertionError(f"{type(exc).__name__}: {exc} (case kept in {path.parent / 'failing_case'})") from exc
    else:
        TALLY[path.name, "read"] += 1


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """Valid examples of every format, written by faceskin's own writers."""
    from faceskin.io.capture_bundle import SensorProfile, write_sensor
    from faceskin.io.exr import write_rgb
    from faceskin.io.mesh import write_mesh
    from faceskin.io.rig_json import write_rig
    from faceskin.model.mesh import TriMesh
    from faceskin.rig.dome import make_dome

    root = tmp_path_factory.mktemp("fuzz_src")
    write_rig(root / "rig.json", make_dome(3, 2, 16))
    r = np.linspace(0.25, 7.0, 28)
    write_sensor(root / "sensor.json", [SensorProfile("cheek", np.zeros(3), np.array([0.0, 0.0, 1.0]), r,
                                                      np.exp(-r[:, None] * np.array([0.5, 1.0, 1.5])))])
    rng = np.random.default_rng(0)
    mesh = TriMesh(rng.random((6, 3)) * 100, [[0, 1, 2], [2, 3, 4], [3, 4, 5]], rng.random((6, 2)), name="m")
    write_mesh(root / "mesh.obj", mesh)
    write_mesh(root / "mesh.ply", mesh)
    for comp in ("none", "zip"):
        write_rgb(root / f"image_{comp}.exr", rng.random((16, 16, 3)).astype(np.float32), compression=comp)
    return root


@pytest.mark.parametrize("name, reader", [
    ("rig.json", "faceskin.io.rig_json:read_rig"),
    ("sensor.json", "faceskin.io.capture_bundle:read_sensor"),
    ("mesh.obj", "faceskin.io.mesh:read_mesh"),
    ("mesh.ply", "faceskin.io.mesh:read_mesh"),
    ("image_none.exr", "faceskin.io.exr:read_rgb"),
    ("image_zip.exr", "faceskin.io.exr:read_rgb"),
])
def test_byte_mutations_end_cleanly(files, tmp_path, name, reader):
    import importlib

    module, func = reader.split(":")
    read = getattr(importlib.import_module(module), func)
    data = (files / name).read_bytes()
    rng = np.random.default_rng(sum(map(ord, name)))
    for content in _byte_mutations(data, rng):
        _must_be_clean(read, tmp_path / name, content)


@pytest.mark.parametrize("name, reader", [
    ("rig.json", "faceskin.io.rig_json:read_rig"),
    ("sensor.json", "faceskin.io.capture_bundle:read_sensor"),
])
def test_value_mutations_of_the_manifests_end_cleanly(files, tmp_path, name, reader):
    import importlib

    module, func = reader.split(":")
    read = getattr(importlib.import_module(module), func)
    d = json.loads((files / name).read_text())
    rng = np.random.default_rng(1 + sum(map(ord, name)))
    for e in _value_mutations(d, rng):
        _must_be_clean(read, tmp_path / name, json.dumps(e).encode())



def _tiny_model(rng):
    """A 4^2 SkinModel on two random triangles, one constant basis BRDF (the readers' checks pass)."""
    from faceskin.model.brdf import BRDFBasis
    from faceskin.model.mesh import TriMesh
    from faceskin.model.skin import SkinModel

    n = np.zeros((4, 4, 3), np.float32)
    n[..., 2] = 1.0
    return SkinModel(TriMesh(rng.random((5, 3)), [[0, 1, 2], [2, 3, 4]], rng.random((5, 2))),
                     np.full((4, 4, 3), 0.3, np.float32), np.ones((4, 4, 3), np.float32), n,
                     np.full((4, 4, 1), 0.5, np.float32),
                     BRDFBasis(np.full((1458000, 1), 0.1, np.float32), ("b0",), "linear"))

def test_value_mutations_of_model_json_end_cleanly(tmp_path):
    """model.json of a tiny bundle: each mutated manifest is read by read_model (maps and basis unchanged)."""
    from faceskin.io.model_bundle import read_model, write_model

    model = _tiny_model(np.random.default_rng(2))
    bundle = tmp_path / "m"
    write_model(bundle, model)
    d = json.loads((bundle / "model.json").read_text())
    for e in _value_mutations(d, np.random.default_rng(3)):
        _must_be_clean(lambda p: read_model(p.parent, load_basis=False), bundle / "model.json", json.dumps(e).encode())


def test_merl_mutations_end_cleanly(tmp_path):
    """MERL files are 35 MB: a dozen targeted mutations (header, length, NaN, extreme values) instead of hundreds."""
    from faceskin.io.merl import load_basis, write_merl

    good = tmp_path / "src.binary"
    write_merl(good, np.full((1458000, 3), 0.1))
    data = good.read_bytes()
    good.unlink()
    header = 12
    cases = [data[:0], data[:11], data[:header], data[:-8], data + b"\0" * 8,
             np.array([90, 90, 0], "<i4").tobytes() + data[header:],
             np.array([-90, -90, 180], "<i4").tobytes() + data[header:],
             np.array([180, 90, 90], "<i4").tobytes() + data[header:]]
    for value in (np.nan, np.inf, -1.0, 1e300):
        b = bytearray(data)
        b[header:header + 8 * 1000] = np.full(1000, value, "<f8").tobytes()
        cases.append(bytes(b))
    d = tmp_path / "merl"
    d.mkdir()
    for content in cases:
        _must_be_clean(lambda p: load_basis(p.parent), d / "x.binary", content)


def test_database_json_mutations_end_cleanly(tmp_path):
    """database.json of a one-face database: byte and value mutations, read by open_database."""
    from faceskin.io.database import open_database

    model = _tiny_model(np.random.default_rng(4))
    db = open_database(tmp_path / "db", create=True)
    db.add_face("F001", model, traits={"age": 31}, via="ground-truth")
    manifest = tmp_path / "db" / "database.json"
    data = manifest.read_bytes()
    for content in _byte_mutations(data, np.random.default_rng(5)):
        _must_be_clean(lambda p: open_database(p.parent), manifest, content)
    for e in _value_mutations(json.loads(data), np.random.default_rng(6)):
        _must_be_clean(lambda p: open_database(p.parent), manifest, json.dumps(e).encode())
