"""Issue 18 §3-4: hostile but parseable files end in a typed error naming the file, never a traceback or a result.

Each case is a valid file with one value made absurd (finite, so the old
checks for NaN / Inf let it through): the readers' plausibility bounds
(``rig_json``, ``model_bundle``, ``capture_bundle``, ``merl``, ``mesh``) must
refuse it, and the message must name the file and the field.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from faceskin.errors import CalibrationError, FaceskinError, FileFormatError, MapError, SchemaVersionError
from faceskin.io.capture_bundle import CaptureBundle, SensorProfile, read_capture, read_sensor, write_capture
from faceskin.io.merl import load_basis, write_merl
from faceskin.io.mesh import read_mesh
from faceskin.io.model_bundle import read_model, write_model
from faceskin.io.rig_json import read_rig
from faceskin.model.brdf import BRDFBasis
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel

N_SAMPLES = 1458000

RIG = {
    "schema_version": 1, "units": "mm",
    "cameras": [{"name": "cam00", "K": [[500, 0, 8], [0, 500, 6], [0, 0, 1]],
                 "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [0, 0, 500], "width": 16, "height": 12}],
    "lights": [{"name": "l0", "position": [0, 0, 1000], "intensity": [1e6, 1e6, 1e6], "radius": 10}],
    "exposures": [1.0], "full_well": 8.0, "head_center": [0, 0, 0], "head_radius": 150, "metadata": {},
}


def _rig_file(tmp_path: Path, edit=None) -> Path:
    d = copy.deepcopy(RIG)
    if edit is not None:
        edit(d)
    p = tmp_path / "rig.json"
    p.write_text(json.dumps(d))
    return p


@pytest.mark.control
def test_the_reference_rig_is_valid(tmp_path):
    """The cases below each change one value of this rig: it must read as it is."""
    assert read_rig(_rig_file(tmp_path)).cameras[0].width == 16


def _cam(**kw):
    def edit(d):
        d["cameras"][0].update(kw)
    return edit


def _light(**kw):
    def edit(d):
        d["lights"][0].update(kw)
    return edit


@pytest.mark.parametrize("edit, says", [
    (_cam(K=[[1e12, 0, 8], [0, 1e12, 6], [0, 0, 1]]), "focal lengths"),
    (_cam(K=[[1e-9, 0, 8], [0, 1e-9, 6], [0, 0, 1]]), "focal lengths"),
    (_cam(t=[0, 0, 1e308]), "mm is more than"),
    (_cam(width=2 ** 40), "beyond any camera"),
    (_light(intensity=[1e308, 1e308, 1e308]), "beyond any light"),
    (_light(position=[0, 0, 1e308]), "mm is more than"),
    (_light(radius=1e300), "radius"),
    (lambda d: d.update(full_well=1e-300), "every pixel would be saturated"),
    (lambda d: d.update(schema_version=True), "schema_version True"),
], ids=["focal-1e12", "focal-1e-9", "translation-1e308", "width-2^40", "intensity-1e308", "position-1e308",
        "radius-1e300", "full-well-1e-300", "schema-true"])
def test_absurd_rig_values_are_refused(tmp_path, edit, says):
    p = _rig_file(tmp_path, edit)
    with pytest.raises((CalibrationError, SchemaVersionError), match=says) as info:
        read_rig(p)
    assert str(p) in str(info.value)


def test_deeply_nested_json_is_a_file_error_not_a_recursion_error(tmp_path):
    p = tmp_path / "rig.json"
    p.write_text('{"metadata": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(CalibrationError, match="nested too deeply"):
        read_rig(p)


# --- model bundles ----------------------------------------------------------------------------------------------

def _model(**maps) -> SkinModel:
    rng = np.random.default_rng(0)
    n = np.zeros((8, 8, 3), np.float32)
    n[..., 2] = 1.0
    fields = dict(mesh=TriMesh(rng.random((5, 3)), [[0, 1, 2], [2, 3, 4]], rng.random((5, 2))),
                  albedo=(rng.random((8, 8, 3)) * 0.5).astype(np.float32),
                  translucency=np.ones((8, 8, 3), np.float32), normal=n,
                  coeffs=rng.random((8, 8, 1)).astype(np.float32),
                  basis=BRDFBasis(rng.random((N_SAMPLES, 1), dtype=np.float32), ("b0",), "linear"))
    fields.update(maps)
    return SkinModel(**fields)


@pytest.mark.parametrize("name, value, says", [
    ("coeffs", 3e38, "coefficients must be <="),
    ("translucency", 3e38, "translucency 1/sigma_tr must lie in"),
    ("translucency", 1e-30, "translucency 1/sigma_tr must lie in"),
])
def test_absurd_model_maps_are_refused(tmp_path, name, value, says):
    base = _model()
    a = getattr(base, name).copy()
    a[3, 4, 0] = value
    with pytest.raises(MapError, match=says) as info:
        write_model(tmp_path / "m", _model(**{name: a}))
    assert f"{name}.exr" in str(info.value)
    assert not (tmp_path / "m").exists()


@pytest.mark.parametrize("eta", [1e308, 1e-300, 0.5])
def test_an_absurd_eta_in_model_json_is_refused_on_read(tmp_path, eta):
    write_model(tmp_path / "m", _model())
    manifest = tmp_path / "m" / "model.json"
    d = json.loads(manifest.read_text())
    d["eta"] = eta
    manifest.write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match="eta") as info:
        read_model(tmp_path / "m")
    assert str(manifest) in str(info.value)


# --- meshes ------------------------------------------------------------------------------------------------------

def test_a_mesh_vertex_at_1e308_is_refused(tmp_path):
    p = tmp_path / "face.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1e308 0\nf 1 2 3\n")
    with pytest.raises(FileFormatError, match="beyond") as info:
        read_mesh(p)
    assert str(p) in str(info.value)
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert read_mesh(p).n_faces == 1


# --- MERL basis files --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("fill, says", [(-1.0, "every value is negative"), (0.0, "zero everywhere"),
                                        (1e300, "beyond any measured BRDF")])
def test_a_merl_file_that_cannot_be_a_brdf_is_refused(tmp_path, fill, says):
    d = tmp_path / "merl"
    d.mkdir()
    write_merl(d / "good.binary", np.full((N_SAMPLES, 3), 0.1))
    write_merl(d / "bad.binary", np.full((N_SAMPLES, 3), fill))
    with pytest.raises(FileFormatError, match=says) as info:
        load_basis(d)
    assert str(d / "bad.binary") in str(info.value)


# --- captures: images and the contact sensor -----------------------------------------------------------------------

def _profile(values=None, position=(0.0, 0.0, 0.5)) -> SensorProfile:
    r = np.linspace(0.25, 7.0, 28)
    v = np.exp(-r[:, None] * np.array([0.5, 1.0, 1.5])) / (2 * np.pi) if values is None else values
    return SensorProfile("cheek", np.array(position), np.array([0.0, 0.0, 1.0]), r, v)


def _capture(image_value=1.0, profile=None) -> CaptureBundle:
    rig = read_rig_from_dict()
    img = np.full((12, 16, 3), image_value, np.float32)
    mesh = TriMesh(np.array([[-1.0, -1, 0], [1, -1, 0], [0, 1, 1]]), [[0, 1, 2]], None, name="tri")
    return CaptureBundle(rig, mesh, {(0, 0): img}, [profile or _profile()], None, {})


def read_rig_from_dict():
    from faceskin.io.rig_json import rig_from_dict

    return rig_from_dict(copy.deepcopy(RIG))


@pytest.mark.parametrize("value", [1e30, -1e30, 1e5, -9.0])
def test_capture_pixels_beyond_a_camera_are_refused(tmp_path, value):
    """full_well 8: a pixel above 8000 or below -8 is not a measurement (on write, and on read of an edited file)."""
    from faceskin.io.exr import write_rgb

    with pytest.raises(FaceskinError, match="outside"):
        write_capture(tmp_path / "cap", _capture(image_value=value))
    write_capture(tmp_path / "cap", _capture(image_value=1.0))
    image = tmp_path / "cap" / "images" / "cam00" / "light000.exr"
    assert image.is_file()
    write_rgb(image, np.full((12, 16, 3), value, np.float32))
    with pytest.raises(FileFormatError, match="outside") as info:
        read_capture(tmp_path / "cap").images[(0, 0)]
    assert str(image) in str(info.value)


@pytest.mark.parametrize("values, says", [
    (-np.ones((28, 3)) * 0.01, "no positive reading"),
    (np.full((28, 3), 1e308), "beyond any diffuse reflectance"),
    (np.concatenate([np.full((27, 3), 0.1), np.full((1, 3), -0.5)]), "more negative than noise"),
])
def test_absurd_sensor_readings_are_refused(tmp_path, values, says):
    from faceskin.io.capture_bundle import write_sensor

    with pytest.raises(FileFormatError, match=says):
        write_sensor(tmp_path / "sensor.json", [_profile(values)])
    write_sensor(tmp_path / "sensor.json", [_profile()])
    d = json.loads((tmp_path / "sensor.json").read_text())
    d["profiles"][0]["values"] = values.tolist()
    (tmp_path / "sensor.json").write_text(json.dumps(d))
    with pytest.raises(FileFormatError, match=says) as info:
        read_sensor(tmp_path / "sensor.json")
    assert "sensor.json" in str(info.value)


def test_a_sensor_site_far_off_the_mesh_is_refused(tmp_path):
    write_capture(tmp_path / "cap", _capture(profile=_profile(position=(0.0, 0.0, 5000.0))))
    with pytest.raises(FileFormatError, match="outside the mesh's bounding box") as info:
        read_capture(tmp_path / "cap")
    assert "sensor.json" in str(info.value)
    write_capture(tmp_path / "cap", _capture())
    assert len(read_capture(tmp_path / "cap").sensor) == 1


# --- EXR ------------------------------------------------------------------------------------------------------------

def _foreign_exr(path: Path, image: np.ndarray, compression) -> None:
    """An EXR as another tool writes it: no ``faceskin_crc32`` attribute."""
    import OpenEXR

    with OpenEXR.File({"compression": compression, "type": OpenEXR.scanlineimage},
                      {c: np.ascontiguousarray(image[..., i], np.float32) for i, c in enumerate("RGB")}) as f:
        f.write(str(path))


@pytest.mark.parametrize("damage, says", [
    (lambda d: d[: len(d) // 2], r"truncated: \d+ bytes, but chunk \d+ \(scanline \d+\) needs bytes up to \d+"),
    (lambda d: d[: int(len(d) * 0.9)], r"truncated: \d+ bytes, but chunk"),
    (lambda d: d[:3000] + bytes([d[3000] ^ 0x04]) + d[3001:], r"corrupt pixel data \(OpenEXR EXR_ERR_CORRUPT_CHUNK"),
])
def test_a_damaged_zip_exr_is_one_line_and_the_library_prints_nothing(tmp_path, capfd, damage, says):
    """Was: OpenEXR's own 'Warning: Exception raised ...' (stdout) and '(EXR_ERR_BAD_CHUNK_LEADER) ...' (stderr)
    lines, then 'multi-part OpenEXR (0 parts) is not supported'. Now the library's lines are captured at the
    file-descriptor level and classified: one message naming the file and the real problem, nothing printed."""
    import OpenEXR

    from faceskin.io.exr import read_rgb

    p = tmp_path / "image.exr"
    img = np.random.default_rng(0).random((64, 64, 3)).astype(np.float32) + 0.5  # compressible: ZIP chunks stay ZIP
    _foreign_exr(p, img, OpenEXR.ZIP_COMPRESSION)
    p.write_bytes(damage(p.read_bytes()))
    with pytest.raises(FileFormatError, match=says) as info:
        read_rgb(p)
    assert "multi-part" not in str(info.value) and str(info.value).startswith(f"{p}: ")
    printed = capfd.readouterr()
    assert printed.out == "" and printed.err == ""


@pytest.mark.control
def test_captured_library_output_is_not_lost(capfd):
    """What the block does not consume (another thread's output in that window) reaches the terminal afterwards."""
    import os

    from faceskin.io.library_output import captured_output

    with captured_output() as printed:
        os.write(2, b"kept\n")
    assert printed.text == "kept\n" and capfd.readouterr().err == "kept\n"
    with captured_output() as printed:
        os.write(1, b"library noise\n")
        assert printed.consume() == "library noise\n"
    assert capfd.readouterr().out == ""


BITS_REFUSED = [30]
"""Bits of a float32 pixel in [0.5, 1.5) whose flip the capture reader's bounds refuse (full_well 8): the
exponent's top bit (x 2^128, beyond 1000 full wells). The other 31 give a plausible value: the sign bit (-1 lies
within the noise floor of -full_well), the lower exponent bits (the exponent 126 / 127 has them set: the value
shrinks by 2^-1..2^-64, a dark pixel), the mantissa bits (a factor < 2). Without a checksum nothing can tell
them from a measurement: accepted on purpose (faceskin's own EXRs carry a CRC-32, tests/io/test_exr.py)."""


@pytest.fixture(scope="module")
def foreign_capture(tmp_path_factory):
    """A capture whose one image is a foreign EXR (no CRC), per compression: (folder, image file, pixels, offset of
    one stored pixel). Random pixels do not compress: a ZIP chunk is stored raw and behaves as uncompressed."""
    import OpenEXR

    from faceskin.io.exr import EXR_COMPRESSIONS

    out = {}
    img = np.random.default_rng(1).uniform(0.5, 1.5, (12, 16, 3)).astype(np.float32)
    for compression in ("none", "zip"):
        cap = tmp_path_factory.mktemp(f"foreign_{compression}") / "cap"
        write_capture(cap, _capture(image_value=1.0))
        image = cap / "images" / "cam00" / "light000.exr"
        _foreign_exr(image, img, EXR_COMPRESSIONS[compression])
        data = image.read_bytes()
        out[compression] = cap, image, img, data, data.index(img[5, 7, 1].tobytes())
    return out


@pytest.mark.parametrize("compression", ["none", "zip"])
@pytest.mark.parametrize("bit", [pytest.param(b, id=f"bit{b}", marks=() if b in BITS_REFUSED else pytest.mark.accepted)
                                 for b in range(32)])
def test_a_flipped_pixel_bit_in_a_foreign_exr(foreign_capture, compression, bit):
    """Issue 18: 'an uncompressed EXR with a flipped byte and no crc passes'. faceskin's own EXRs carry a CRC-32
    (tests/io/test_exr.py); a foreign one has none, so only a value the bounds refuse can be caught: the
    exponent's top bit is refused naming the file; the 31 other bits read back as one changed value."""
    cap, image, img, data, at = foreign_capture[compression]
    b = bytearray(data)
    b[at + bit // 8] ^= 1 << (bit % 8)
    image.write_bytes(bytes(b))
    try:
        if bit in BITS_REFUSED:
            with pytest.raises(FileFormatError, match="outside|NaN/Inf") as info:
                read_capture(cap).images[(0, 0)]
            assert str(image) in str(info.value)
        else:
            back = read_capture(cap).images[(0, 0)]
            assert np.count_nonzero(back != img) == 1 and back[5, 7, 1] != img[5, 7, 1]  # what no check can see
    finally:
        image.write_bytes(data)
