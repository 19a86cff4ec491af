"""The Mitsuba, pbrt and Blender files: well-formed, the model's values in them, Mitsuba loads and renders its scene."""

import ast
import json
import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from faceskin.export.maps import diffuse_albedo_factor
from faceskin.model.fresnel import diffuse_fresnel_reflectance_exact


def test_mitsuba_xml_well_formed(exports, subject):
    root = ET.parse(exports["mitsuba"]).getroot()
    assert root.tag == "scene" and root.get("version").startswith("3.")
    conductor = root.find(".//bsdf[@type='roughconductor']")
    assert conductor.find("rgb[@name='eta']").get("value").split(",")[0].strip() == f"{subject.eta:.9g}"
    files = [e.get("value") for e in root.iter("string") if e.get("name") == "filename"]
    for f in files:
        assert (exports["mitsuba"].parent / f).is_file(), f
    assert root.find(".//emitter[@type='point']") is not None


def test_mitsuba_loads_and_renders(exports, subject, view):
    mi = pytest.importorskip("mitsuba")
    from faceskin.render.mitsuba import load_mitsuba

    mi = load_mitsuba("scalar_rgb")
    img = np.array(mi.render(mi.load_file(str(exports["mitsuba"])), spp=4))
    cam, _ = view
    assert img.shape[:2] == (cam.height, cam.width) and np.isfinite(img).all()
    assert (img[..., :3].sum(-1) > 0).mean() > 0.1  # the face fills the frame


def test_diffuse_albedo_factor():
    assert diffuse_albedo_factor(1.0) == pytest.approx(1.0)
    # Ft(1.5, 1) = 0.96; F_dr,ext(1.5) = 0.0918 (the classical value for glass)
    assert diffuse_albedo_factor(1.5) == pytest.approx(0.96 * (1 - 0.0918), abs=2e-4)
    assert float(diffuse_fresnel_reflectance_exact(1.5, inside=False)) == pytest.approx(0.0918, abs=2e-4)


_TOKEN = re.compile(r'\s*(?:(#[^\n]*)|("[^"]*")|(\[)|(\])|([A-Za-z][A-Za-z0-9_]*)|([-+]?[0-9.]+(?:[eE][-+]?[0-9]+)?))')


def _tokenise(text):
    pos, out = 0, []
    while pos < len(text):
        m = _TOKEN.match(text, pos)
        if m is None or m.end() == pos:
            if text[pos:].strip() == "":
                break
            raise AssertionError(f"cannot tokenise at {text[pos:pos + 40]!r}")
        pos = m.end()
        kind = next(i for i, g in enumerate(m.groups()) if g is not None)
        if kind:
            out.append((kind, m.group(kind + 1)))
    return out


def test_pbrt_tokenises(exports, subject):
    tokens = _tokenise(exports["pbrt"].read_text())
    directives = [v for k, v in tokens if k == 4]
    for d in directives:
        assert d in {"Transform", "Camera", "Film", "Sampler", "Integrator", "WorldBegin", "LightSource", "Texture",
                     "AttributeBegin", "AttributeEnd", "Material", "Shape", "false", "true"}, d
    assert [v for k, v in tokens if k in (2, 3)].count("[") == [v for k, v in tokens if k in (2, 3)].count("]")
    assert directives.count("AttributeBegin") == directives.count("AttributeEnd") == 1
    strings = [v.strip('"') for k, v in tokens if k == 1]
    assert "subsurface" in strings and "float eta" in strings and "texture mfp" in strings
    nums = [v for k, v in tokens if k == 5]
    assert f"{subject.eta:.9g}" in nums
    for s in strings:
        if s.endswith((".exr", ".png", ".ply")) and s != "pbrt.exr":  # pbrt.exr: the film pbrt writes
            assert (exports["pbrt"].parent / s).is_file(), s
    transform = [float(v) for k, v in tokens[tokens.index((4, "Transform")) + 2:][:16]]
    m = np.array(transform).reshape(4, 4).T
    assert np.linalg.det(m[:3, :3]) == pytest.approx(-1.0)  # pbrt's camera space is left-handed


def test_blender_script_parses(exports, subject):
    text = exports["blender"].read_text()
    tree = ast.parse(text)
    names = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert {"build_mesh", "build_material", "build_view", "build"} <= names
    assert "RANDOM_WALK_SKIN" in text and "Non-Color" in text
    cfg = json.loads(text.split('CONFIG = json.loads(r"""')[1].split('""")')[0])
    assert cfg["material"]["eta"] == pytest.approx(subject.eta)
    for key in ("base_color", "translucency", "roughness", "specular_scale", "normal"):
        assert (exports["blender"].parent / cfg["material"][key]).is_file()
    # Random Walk (Skin) takes the diffusion length 1/sigma_tr as its radius (the model's map, bit for bit)
    from faceskin.io.exr import read_rgb

    radius = read_rgb(exports["blender"].parent / cfg["material"]["translucency"])
    assert np.array_equal(radius, np.asarray(subject.translucency, np.float32))
    assert cfg["material"]["light_transmission"] == pytest.approx(1.0 - ((subject.eta - 1) / (subject.eta + 1)) ** 2)
    d = np.load(exports["blender"].parent / "mesh_blender.npz")
    assert d["vertices"].shape == subject.mesh.vertices.shape and d["uvs"].shape == subject.mesh.uvs.shape
    world = np.array(cfg["view"]["matrix_world"])
    assert np.allclose(world[:3, :3] @ world[:3, :3].T, np.eye(3), atol=1e-9)
