"""``faceskin register``: a model bundle into the ICT atlas, and one-line errors for bad feature-point files."""

import json

import numpy as np
import pytest

from faceskin.cli.main import EXIT_USER_ERROR, main
from faceskin.io.model_bundle import read_model, write_model
from faceskin.model.brdf import BRDFBasis
from faceskin.model.skin import SkinModel
from faceskin.synth.ict import ict_face, load_ict
from faceskin.synth.ict_register import FEATURE_POINTS


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    d = tmp_path_factory.mktemp("reg")
    mesh = ict_face(seed=3)
    size = 32
    albedo = np.full((size, size, 3), 0.4, np.float32)
    normal = np.zeros_like(albedo)
    normal[..., 2] = 1.0
    write_model(d / "scan", SkinModel(mesh=mesh, albedo=albedo, translucency=np.full_like(albedo, 2.0), normal=normal,
                                      coeffs=np.full((size, size, 1), 0.5, np.float32),
                                      basis=BRDFBasis(np.ones((1458000, 1), np.float32), ("flat",), "linear")))
    idx = load_ict().split_vertices(list(FEATURE_POINTS.values()))
    points = {k: int(i) for k, i in zip(FEATURE_POINTS, idx)}
    (d / "l.json").write_text(json.dumps({"points": points}))
    return d, points


def _run(argv, capsys):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_register_writes_an_atlas_bundle(bundle, capsys):
    d, _ = bundle
    code, out, err = _run(["register", str(d / "scan"), str(d / "out"), "--landmarks", str(d / "l.json"),
                           "--size", "48", "--refine", "1"], capsys)
    assert code == 0, err
    assert "covered" in out
    model = read_model(d / "out")
    assert model.size == 48 and np.array_equal(model.mesh.uvs.astype(np.float32), load_ict().uvs.astype(np.float32))
    reg = model.provenance["registration"]
    assert reg["feature_points"].endswith("l.json") and reg["face_coverage"] > 0.9
    assert reg["rms_projected_residual_mm"] < 2.0 and reg["n_identity_modes"] == 40 and reg["refine_iterations"] == 1
    assert np.abs(model.albedo - 0.4).max() < 1e-3  # a constant map stays constant (push-pull outside too)


@pytest.mark.parametrize("edit, words", [
    (lambda p: "{oops", "not valid JSON"),
    (lambda p: json.dumps({"points": dict(list(p.items())[:19])}), "got 19"),
    (lambda p: json.dumps({"points": dict(p, chin=10 ** 6)}), "outside the mesh"),
    (lambda p: json.dumps({"points": {("tip" if k == "nose_tip" else k): v for k, v in p.items()}}), "unknown tip"),
])
def test_bad_landmark_files_are_one_line_errors(bundle, capsys, edit, words):
    d, points = bundle
    bad = d / "bad.json"
    bad.write_text(edit(points))
    code, _, err = _run(["register", str(d / "scan"), str(d / "o2"), "--landmarks", str(bad)], capsys)
    lines = err.strip().splitlines()
    assert code == EXIT_USER_ERROR and len(lines) == 1 and words in lines[0] and str(bad) in lines[0]
    assert not (d / "o2").exists()
