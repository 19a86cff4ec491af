"""Capture bundles (faceskin.io.capture_bundle) and rig.json (faceskin.io.rig_json)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from faceskin.errors import CalibrationError, FileFormatError, InputError, MissingFileError, SchemaVersionError
from faceskin.io.capture_bundle import (
    CaptureBundle,
    CaptureWriter,
    ImageStore,
    SensorProfile,
    image_relpath,
    read_capture,
    read_sensor,
    write_capture,
    write_sensor,
)
from faceskin.io.exr import write_exr, write_rgb
from faceskin.io.model_bundle import read_model
from faceskin.io.rig_json import read_rig, write_rig
from faceskin.model.brdf import N_SAMPLES, BRDFBasis
from faceskin.model.calibration import Camera, Light, Rig
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel

W, H = 16, 12
N_CAM, N_LIGHT = 2, 3
HEAD_RADIUS = 150.0


def look_at(eye, target=(0.0, 0.0, 0.0), up=(0.0, 1.0, 0.0)):
    """OpenCV world-to-camera (R, t) of a camera at ``eye`` looking at ``target`` (y down in the image)."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ eye


def make_rig(rng) -> Rig:
    cams = []
    for i in range(N_CAM):
        angle = (i - 0.5) * 0.6
        R, t = look_at([700 * np.sin(angle), 30.0, 700 * np.cos(angle)])
        f = 20.0 + rng.random()
        K = np.array([[f, 0.1 * i, W / 2 + rng.random()], [0, f * 1.01, H / 2], [0, 0, 1]])
        cams.append(Camera(K, R, t, W, H, name=f"cam{i:02d}"))
    lights = []
    for j in range(N_LIGHT):
        d = rng.normal(size=3)
        d[2] = abs(d[2])
        d /= np.linalg.norm(d)
        lights.append(Light(d * 450.0, rng.random(3) * 1e4, radius=2.5 + j, name=f"light{j:03d}"))
    return Rig(cams, lights, exposures=[1.0, 1 / 16], full_well=4.0, head_center=np.array([0.0, 10.0, 0.0]),
               head_radius=HEAD_RADIUS, metadata={"dome": "test", "rings": [1, 2]})


def make_sensor(rng) -> list[SensorProfile]:
    out = []
    r = np.sort(rng.random(28)) * 9.0 + 0.2
    for loc in ("forehead", "cheek", "chin"):
        n = rng.normal(size=3)
        out.append(
            SensorProfile(
                location=loc,
                position=rng.normal(scale=50, size=3),
                normal=n / np.linalg.norm(n),
                distances_mm=r,
                values=np.exp(-r[:, None] * np.array([0.5, 1.0, 1.5])) / (2 * np.pi) * rng.random(3),
                source_radius_mm=0.3,
                metadata={"exposure_s": 0.01},
            )
        )
    return out


def make_capture(seed=0) -> CaptureBundle:
    rng = np.random.default_rng(seed)
    images = {}
    for c in range(N_CAM):
        for l in range(N_LIGHT):
            img = (rng.random((H, W, 3)) * 5.0).astype(np.float32)
            img[0, 0] = -0.01  # noise below zero is data, not an error
            images[(c, l)] = img
    mesh = TriMesh(rng.normal(scale=60, size=(30, 3)), rng.integers(0, 30, (40, 3)), rng.random((30, 2)), name="scan")
    return CaptureBundle(make_rig(rng), mesh, images, make_sensor(rng), None, {"subject": "S001", "seed": seed})


def small_model(seed=0) -> SkinModel:
    rng = np.random.default_rng(seed)
    n = np.zeros((8, 8, 3), np.float32)
    n[..., 2] = 1.0
    return SkinModel(
        TriMesh(rng.random((5, 3)), [[0, 1, 2], [2, 3, 4]], rng.random((5, 2))),
        (rng.random((8, 8, 3)) * 0.5).astype(np.float32),
        np.ones((8, 8, 3), np.float32),
        n,
        rng.random((8, 8, 1)).astype(np.float32),
        BRDFBasis(rng.random((N_SAMPLES, 1), dtype=np.float32), ("b0",), "linear"),
    )


def assert_same_rig(a: Rig, b: Rig):
    assert len(a.cameras) == len(b.cameras) and len(a.lights) == len(b.lights)
    for x, y in zip(a.cameras, b.cameras):
        for k in ("K", "R", "t"):
            np.testing.assert_array_equal(getattr(x, k), getattr(y, k))
        assert (x.width, x.height, x.name) == (y.width, y.height, y.name)
    for x, y in zip(a.lights, b.lights):
        np.testing.assert_array_equal(x.position, y.position)
        np.testing.assert_array_equal(x.intensity, y.intensity)
        assert (x.radius, x.name) == (y.radius, y.name)
    assert a.exposures == b.exposures and a.full_well == b.full_well and a.head_radius == b.head_radius
    np.testing.assert_array_equal(a.head_center, b.head_center)
    assert a.metadata == b.metadata


def assert_same_sensor(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert (x.location, x.source_radius_mm, x.metadata) == (y.location, y.source_radius_mm, y.metadata)
        for k in ("position", "normal", "distances_mm", "values"):
            np.testing.assert_array_equal(getattr(x, k), getattr(y, k))
            assert getattr(y, k).dtype == np.float64


@pytest.fixture()
def capture():
    return make_capture(0)


@pytest.fixture()
def bundle(tmp_path, capture) -> Path:
    p = tmp_path / "capture"
    write_capture(p, capture)
    return p


# --- round trip -------------------------------------------------------------------------


def test_round_trip_is_bit_exact(bundle, capture):
    files = sorted(str(p.relative_to(bundle)) for p in bundle.rglob("*") if p.is_file())
    assert files == sorted(["rig.json", "mesh.ply", "sensor.json"] + [str(image_relpath(c, l)) for c, l in capture.images])
    assert "images/cam01/light002.exr" in files
    back = read_capture(bundle)
    assert_same_rig(capture.rig, back.rig)
    assert_same_sensor(capture.sensor, back.sensor)
    assert isinstance(back.images, ImageStore)
    assert sorted(back.images.keys()) == sorted(capture.images) and len(back.images) == N_CAM * N_LIGHT
    for key, img in capture.images.items():
        got = back.images[key]
        assert got.dtype == np.float32 and got.shape == (H, W, 3)
        np.testing.assert_array_equal(got.view(np.uint32), img.view(np.uint32))
    np.testing.assert_array_equal(back.mesh.vertices, capture.mesh.vertices)
    np.testing.assert_array_equal(back.mesh.uvs, capture.mesh.uvs)
    assert back.mesh.name == "scan"
    assert back.metadata == capture.metadata and back.ground_truth_path is None
    assert back.images.missing() == []


def test_rig_json_layout(bundle, capture):
    d = json.loads((bundle / "rig.json").read_text())
    assert d["schema_version"] == 1 and d["units"] == "mm"
    assert [c["name"] for c in d["cameras"]] == ["cam00", "cam01"]
    assert d["cameras"][0]["width"] == W and d["cameras"][0]["height"] == H
    assert set(d["lights"][0]) == {"name", "position", "intensity", "radius"}
    assert d["exposures"] == [1.0, 0.0625] and d["full_well"] == 4.0 and d["head_radius"] == HEAD_RADIUS


def test_infinite_full_well_and_standalone_rig(tmp_path, capture):
    rig = capture.rig
    rig.full_well = float("inf")
    write_rig(tmp_path / "rig.json", rig)
    assert json.loads((tmp_path / "rig.json").read_text())["full_well"] is None  # standard JSON has no Infinity
    assert_same_rig(rig, read_rig(tmp_path / "rig.json"))


def test_ground_truth_model_and_copy(tmp_path, capture):
    truth = small_model(1)
    with CaptureWriter(tmp_path / "a", capture.rig, capture.mesh, sensor=capture.sensor, ground_truth=truth) as w:
        w.add_image(0, 0, capture.images[(0, 0)])
    a = read_capture(tmp_path / "a")
    assert a.ground_truth_path == tmp_path / "a" / "ground_truth"
    gt = read_model(a.ground_truth_path)
    np.testing.assert_array_equal(gt.albedo, truth.albedo)
    # re-writing a read capture copies its ground truth and images (read before the old bundle goes)
    write_capture(tmp_path / "a", a)
    again = read_capture(tmp_path / "a")
    np.testing.assert_array_equal(read_model(again.ground_truth_path).coeffs, truth.coeffs)
    np.testing.assert_array_equal(again.images[(0, 0)], capture.images[(0, 0)])
    assert again.images.missing() == [(c, l) for c in range(N_CAM) for l in range(N_LIGHT) if (c, l) != (0, 0)]


def test_half_images(tmp_path, capture):
    write_capture(tmp_path / "h", capture, half=True)
    back = read_capture(tmp_path / "h")
    np.testing.assert_array_equal(back.images[(1, 2)], capture.images[(1, 2)].astype(np.float16).astype(np.float32))


# --- the lazy image store ------------------------------------------------------------------


def test_missing_images_are_listed_not_errors(tmp_path, capture):
    p = tmp_path / "sparse"
    with CaptureWriter(p, capture.rig, capture.mesh, sensor=capture.sensor, metadata=capture.metadata) as w:
        for key in [(0, 0), (0, 2), (1, 1)]:
            w.add_image(*key, capture.images[key])
        assert w.images_written == [(0, 0), (0, 2), (1, 1)]
    store = read_capture(p).images
    assert list(store) == [(0, 0), (0, 2), (1, 1)] and len(store) == 3
    assert (0, 2) in store and (1, 0) not in store and (5, 0) not in store and "x" not in store
    assert store.missing() == [(0, 1), (1, 0), (1, 2)]
    with pytest.raises(KeyError):
        store[(1, 0)]
    with pytest.raises(KeyError):
        store[(0, 7)]
    np.testing.assert_array_equal(store.get((0, 2)), capture.images[(0, 2)])
    assert store.get((1, 0)) is None
    store.check_sizes()


def test_images_are_read_lazily(bundle):
    cap = read_capture(bundle)
    file = bundle / image_relpath(1, 1)
    file.unlink()  # after opening: the store still lists it, and reading it says what happened
    with pytest.raises(MissingFileError, match="cam01/light001.exr"):
        cap.images[(1, 1)]
    np.testing.assert_array_equal(cap.images[(1, 0)].shape, (H, W, 3))


def test_wrong_size_or_nan_image_on_disk(bundle, capture):
    write_rgb(bundle / image_relpath(0, 1), np.zeros((H, W + 1, 3)))
    write_rgb(bundle / image_relpath(1, 2), np.where(np.arange(W)[None, :, None] == 3, np.nan, capture.images[(1, 2)]))
    write_exr(bundle / image_relpath(0, 2), {"Y": np.zeros((H, W))})
    cap = read_capture(bundle)
    with pytest.raises(FileFormatError, match=r"cam00/light001.exr: image must be \(H, W, 3\) = \(12, 16, 3\)"):
        cap.images[(0, 1)]
    with pytest.raises(FileFormatError, match=r"cam00/light001.exr: image is 17x12 but camera 0"):
        cap.images.check_sizes()
    with pytest.raises(FileFormatError, match=r"cam01/light002.exr: image has 36 NaN/Inf values \(first at row, col, channel \(0, 3, 0\)\)"):
        cap.images[(1, 2)]
    with pytest.raises(FileFormatError, match="cam00/light002.exr: has no channel"):
        cap.images[(0, 2)]


def test_image_outside_the_rig(bundle, capture):
    write_rgb(bundle / "images" / "cam02" / "light000.exr", capture.images[(0, 0)])
    with pytest.raises(FileFormatError, match="cam02/light000.exr: camera index 2 is not in the rig"):
        read_capture(bundle)
    (bundle / "images" / "cam02" / "light000.exr").unlink()
    write_rgb(bundle / "images" / "cam00" / "light003.exr", capture.images[(0, 0)])
    with pytest.raises(FileFormatError, match="light003.exr: light index 3 is not in the rig"):
        read_capture(bundle)


def test_add_image_rejects_bad_images(tmp_path, capture):
    p = tmp_path / "x"
    with pytest.raises(InputError, match="cam00/light001.exr: image must be"):
        with CaptureWriter(p, capture.rig, capture.mesh) as w:
            w.add_image(0, 1, np.zeros((W, H, 3)))
    inf_image = capture.images[(1, 0)].copy()
    inf_image[4, 0, 2] = np.inf
    with pytest.raises(InputError, match=r"cam01/light000.exr: image has 1 NaN/Inf values \(first at row, col, channel \(4, 0, 2\)\)"):
        with CaptureWriter(p, capture.rig, capture.mesh) as w:
            w.add_image(1, 0, inf_image)
    with pytest.raises(InputError, match="outside the rig"):
        with CaptureWriter(p, capture.rig, capture.mesh) as w:
            w.add_image(2, 0, capture.images[(0, 0)])
    with pytest.raises(InputError, match="with-block"):
        CaptureWriter(p, capture.rig, capture.mesh).add_image(0, 0, capture.images[(0, 0)])
    assert not p.exists() and os.listdir(tmp_path) == []


def test_failed_capture_write_keeps_the_previous_one(bundle, capture):
    other = make_capture(1)
    with pytest.raises(RuntimeError, match="camera died"):
        with CaptureWriter(bundle, other.rig, other.mesh, sensor=other.sensor) as w:
            w.add_image(0, 0, other.images[(0, 0)])
            raise RuntimeError("camera died")
    back = read_capture(bundle)
    assert_same_rig(capture.rig, back.rig)
    np.testing.assert_array_equal(back.images[(0, 0)], capture.images[(0, 0)])
    assert sorted(os.listdir(bundle.parent)) == ["capture"]


# --- rig.json validation -------------------------------------------------------------------


def _edit_rig(bundle: Path, edit) -> None:
    p = bundle / "rig.json"
    d = json.loads(p.read_text())
    edit(d)
    p.write_text(json.dumps(d))


def _rot(deg):
    a = np.radians(deg)
    return [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]


RIG_FAULTS = [
    (lambda d: d["cameras"][1].update(R=(np.array(_rot(10)) * 1.001).tolist()), CalibrationError, r"camera 1 \('cam01'\): R is not orthonormal"),
    (lambda d: d["cameras"][0]["R"][0].__setitem__(1, d["cameras"][0]["R"][0][1] + 1e-4), CalibrationError, "R is not orthonormal"),
    (lambda d: d["cameras"][0].update(R=(-np.eye(3)).tolist()), CalibrationError, r"not a proper rotation \(det R = -1"),
    (lambda d: d["cameras"][0]["K"][2].__setitem__(0, 0.5), CalibrationError, "K is not upper triangular"),
    (lambda d: d["cameras"][0]["K"][1].__setitem__(1, -20.0), CalibrationError, "positive focal lengths"),
    (lambda d: d["cameras"][0]["K"][2].__setitem__(2, 2.0), CalibrationError, r"K\[2, 2\] must be 1"),
    (lambda d: d["cameras"][1].update(width=0), CalibrationError, "image size must be positive, got 0x12"),
    (lambda d: d["cameras"][1].update(height=12.5), CalibrationError, "'cameras\\[1\\].height' must be an integer"),
    (lambda d: d["lights"][2].update(position=[0.0, 60.0, 100.0]), CalibrationError, r"light 2 \('light002'\): inside the head sphere"),
    (lambda d: d.update(head_radius=500.0), CalibrationError, "inside the head sphere"),
    (lambda d: d["lights"][0].update(intensity=[1.0, -1.0, 1.0]), CalibrationError, "intensity must be finite and >= 0"),
    (lambda d: d.update(exposures=[1.0, 0.0]), CalibrationError, "exposures"),
    (lambda d: d["lights"][0].pop("position"), CalibrationError, "missing key 'lights\\[0\\].position'"),
    (lambda d: d.pop("cameras"), CalibrationError, "missing key 'cameras'"),
    (lambda d: d["cameras"][0].update(t=[1.0, 2.0]), CalibrationError, r"'cameras\[0\].t' must have shape \(3\)"),
    (lambda d: d["cameras"][0].update(t=[1.0, "2", 3.0]), CalibrationError, "must be a \\(nested\\) list of numbers"),
    (lambda d: d.update(units="m"), CalibrationError, "units must be 'mm'"),
    (lambda d: d.update(lights=[]), CalibrationError, "no lights"),
    (lambda d: d.update(schema_version=2), SchemaVersionError, "schema_version 2 is not supported"),
]


@pytest.mark.parametrize(("edit", "error", "problem"), RIG_FAULTS)
def test_rig_json_faults_on_read(bundle, edit, error, problem):
    _edit_rig(bundle, edit)
    with pytest.raises(error, match=rf"rig.json: .*{problem}"):
        read_capture(bundle)


def test_rig_json_non_finite_numbers(bundle):
    text = (bundle / "rig.json").read_text()
    (bundle / "rig.json").write_text(text.replace('"head_radius": 150.0', '"head_radius": NaN'))
    with pytest.raises(CalibrationError, match="rig.json: non-finite number NaN"):
        read_capture(bundle)
    (bundle / "rig.json").write_text(text.replace('"head_radius": 150.0', '"head_radius": 1e999'))
    with pytest.raises(CalibrationError, match="rig.json: 'head_radius' is not finite"):
        read_capture(bundle)


def test_rig_faults_on_write(tmp_path, capture):
    rig = capture.rig
    rig.cameras[0].R = np.array(_rot(30)) @ np.diag([1.0, 1.0, 1.00001])
    with pytest.raises(CalibrationError, match=r"new/rig.json: camera 0 \('cam00'\): R is not orthonormal"):
        write_capture(tmp_path / "new", capture)
    rig.cameras[0].R = np.array(_rot(30))
    rig.lights[1].position = rig.head_center + np.array([0.0, 0.0, HEAD_RADIUS])  # on the sphere: inside
    with pytest.raises(CalibrationError, match="light 1 .*inside the head sphere"):
        write_capture(tmp_path / "new", capture)
    assert os.listdir(tmp_path) == []


def test_rig_check_tolerance_is_tight_but_fair(tmp_path, capture):
    """Rotations from a float32 pipeline (errors ~1e-7) pass; 1e-5 does not."""
    rig = capture.rig
    rig.cameras[0].R = rig.cameras[0].R.astype(np.float32).astype(np.float64)
    write_rig(tmp_path / "rig.json", rig)
    rig.cameras[0].R = rig.cameras[0].R + 1e-5
    with pytest.raises(CalibrationError):
        write_rig(tmp_path / "rig.json", rig)


# --- sensor.json ---------------------------------------------------------------------------


def test_sensor_round_trip_and_faults(tmp_path, capture):
    p = tmp_path / "sensor.json"
    write_sensor(p, capture.sensor)
    assert_same_sensor(capture.sensor, read_sensor(p))
    assert read_sensor(p)[0].n_fibres == 28
    d = json.loads(p.read_text())
    d["profiles"][1]["distances_mm"][5] = d["profiles"][1]["distances_mm"][4]
    p.write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match=r"sensor.json: profile 1: distances_mm must be finite, > 0 and strictly increasing \(fibre 5: 1.79"):
        read_sensor(p)
    d["profiles"][1]["distances_mm"] = capture.sensor[1].distances_mm.tolist()[:-1]
    p.write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match=r"values must be \(n, 3\) = \(27, 3\)"):
        read_sensor(p)
    bad = capture.sensor[0]
    bad.normal = bad.normal * 2
    with pytest.raises(FileFormatError, match="profile 0: normal must be unit length"):
        write_sensor(tmp_path / "s2.json", [bad])
    d["schema_version"] = 7
    p.write_text(json.dumps(d))
    with pytest.raises(SchemaVersionError):
        read_sensor(p)


def test_incomplete_bundles(tmp_path, bundle):
    with pytest.raises(MissingFileError, match="nowhere: no such capture bundle"):
        read_capture(tmp_path / "nowhere")
    (bundle / "sensor.json").unlink()
    with pytest.raises(MissingFileError, match="sensor.json: no such file"):
        read_capture(bundle)
    (bundle / "rig.json").unlink()
    with pytest.raises(MissingFileError, match="rig.json: not a complete capture bundle"):
        read_capture(bundle)
