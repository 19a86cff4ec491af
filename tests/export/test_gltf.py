"""The .glb: structure parsed back, extensions and their values, textures that decode, frames, the Khronos validator."""

import io
import json
import shutil
import subprocess
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

from faceskin.export.gltf import EXTENSIONS, read_glb
from faceskin.model.color import srgb_decode

ROOT = Path(__file__).resolve().parents[2]
VALIDATOR = ROOT / "tools" / "gltf-validate"


@pytest.fixture(scope="module")
def glb(exports):
    return read_glb(exports["gltf"])


def _accessor(gltf, bin_chunk, index):
    acc = gltf["accessors"][index]
    view = gltf["bufferViews"][acc["bufferView"]]
    dtype = {5126: "<f4", 5125: "<u4"}[acc["componentType"]]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[acc["type"]]
    raw = bin_chunk[view["byteOffset"]: view["byteOffset"] + view["byteLength"]]
    return np.frombuffer(raw, dtype=dtype).reshape(acc["count"], width)


def _image(gltf, bin_chunk, texture_index):
    img = gltf["images"][gltf["textures"][texture_index]["source"]]
    view = gltf["bufferViews"][img["bufferView"]]
    assert img["mimeType"] == "image/png"
    return iio.imread(io.BytesIO(bin_chunk[view["byteOffset"]: view["byteOffset"] + view["byteLength"]]))


def test_extensions_and_values(glb, subject):
    gltf, _ = glb
    assert gltf["asset"]["version"] == "2.0"
    assert set(EXTENSIONS) <= set(gltf["extensionsUsed"])
    mat = gltf["materials"][0]
    ext = mat["extensions"]
    assert set(EXTENSIONS) <= set(ext)
    assert ext["KHR_materials_ior"]["ior"] == pytest.approx(subject.eta)
    vol = ext["KHR_materials_volume"]
    red = float(np.median(subject.translucency[..., 0][subject.translucency[..., 0] > 0]))
    assert vol["thicknessFactor"] > 0 and 0.2 * red * 1e-3 < vol["attenuationDistance"] < 5 * red * 1e-3
    assert all(0 < c <= 1 for c in vol["attenuationColor"])
    dt = ext["KHR_materials_diffuse_transmission"]
    assert 0 <= dt["diffuseTransmissionFactor"] <= 1 and max(dt["diffuseTransmissionColorFactor"]) == pytest.approx(1)
    assert mat["pbrMetallicRoughness"]["metallicFactor"] == 0.0


def test_extras_reference_the_model(glb, exports, subject):
    gltf, _ = glb
    fs = gltf["materials"][0]["extras"]["faceskin"]
    assert fs["eta"] == pytest.approx(subject.eta) and fs["fit_space"] == subject.fit_space
    assert fs["basis"]["names"] == list(subject.basis.names) and len(fs["basis"]["sha256"]) == 64
    root = exports["gltf"].parent
    from faceskin.io.exr import read_channels

    for name, rel in fs["maps"].items():
        a = read_channels(root / rel, {"albedo": ["R", "G", "B"], "translucency": ["R", "G", "B"],
                                       "normal": ["X", "Y", "Z"]}.get(name, [f"c{k}" for k in range(subject.basis.n_basis)]))
        assert np.array_equal(a, getattr(subject, name).astype(np.float32)), name


def test_textures_decode(glb, subject, subject_maps):
    gltf, bin_chunk = glb
    mat = gltf["materials"][0]
    base = _image(gltf, bin_chunk, mat["pbrMetallicRoughness"]["baseColorTexture"]["index"])
    assert base.shape == (subject.size, subject.size, 3)
    # sRGB 8-bit: decodes to Rd within half a code step of the encoding
    rd = srgb_decode(base / 255.0)
    assert np.abs(rd - subject.albedo).max() < 0.5 / 255 * 4  # the sRGB slope is below 4 on [0.003, 1]
    mr = _image(gltf, bin_chunk, mat["pbrMetallicRoughness"]["metallicRoughnessTexture"]["index"])
    assert np.abs(mr[..., 1] / 255.0 - subject_maps.specular.roughness).max() <= 0.5 / 255 + 1e-6
    assert (mr[..., 2] == 0).all()
    nt = _image(gltf, bin_chunk, mat["normalTexture"]["index"]) / 127.5 - 1.0
    assert np.abs(np.linalg.norm(nt, axis=2) - 1).max() < 0.02 and (nt[..., 2] > 0).all()
    spec = _image(gltf, bin_chunk, mat["extensions"]["KHR_materials_specular"]["specularTexture"]["index"])
    s = spec[..., 3] / 255.0 * mat["extensions"]["KHR_materials_specular"]["specularColorFactor"][0]
    assert np.abs(s - subject_maps.specular.scale).max() <= 0.5 / 255 * subject_maps.scale_max + 1e-6


def test_mesh_attributes(glb, subject):
    gltf, bin_chunk = glb
    prim = gltf["meshes"][0]["primitives"][0]
    attrs = prim["attributes"]
    pos = _accessor(gltf, bin_chunk, attrs["POSITION"])
    assert np.allclose(pos, subject.mesh.vertices * 1e-3, atol=1e-6)
    uv = _accessor(gltf, bin_chunk, attrs["TEXCOORD_0"])
    assert np.allclose(uv, subject.mesh.uvs, atol=1e-7)
    n = _accessor(gltf, bin_chunk, attrs["NORMAL"])
    t = _accessor(gltf, bin_chunk, attrs["TANGENT"])
    assert np.abs(np.linalg.norm(n, axis=1) - 1).max() < 1e-6
    assert np.abs(np.linalg.norm(t[:, :3], axis=1) - 1).max() < 1e-6
    assert np.abs(np.sum(n * t[:, :3], axis=1)).max() < 1e-6
    assert set(np.unique(t[:, 3])) <= {-1.0, 1.0}
    idx = _accessor(gltf, bin_chunk, prim["indices"])
    assert np.array_equal(idx.reshape(-1, 3), subject.mesh.faces)


def test_khronos_validator_reports_no_errors(exports):
    node = shutil.which("node")
    if node is None or not (VALIDATOR / "node_modules" / "gltf-validator").is_dir():
        pytest.skip("node or tools/gltf-validate/node_modules missing (make test installs them: npm ci)")
    run = subprocess.run([node, str(VALIDATOR / "validate.mjs"), str(exports["gltf"])], capture_output=True, text=True,
                         timeout=300)
    report = json.loads(run.stdout)
    assert report["issues"]["numErrors"] == 0, report["issues"]["messages"]
    assert report["issues"]["numWarnings"] == 0, report["issues"]["messages"]
    assert run.returncode == 0
