"""Faces through the real path (subject -> dome -> fit), one task a face, here and on a LocalCluster."""

from __future__ import annotations

import filecmp

import pytest

from faceskin.errors import InputError
from faceskin.experiments.faces import FaceBuildOptions, FaceSpec, build_faces
from faceskin.io.database import open_database
from faceskin.io.model_bundle import read_model
from faceskin.synth.traits import Traits

# small enough for CI: a 1.5 mm procedural face, 64^2 maps, 6 cameras x 20 lights at 96^2
SMALL = FaceBuildOptions(subject_size=64, face_resolution_mm=1.5, image_size=96, n_cameras=6, n_lights=20,
                         fit_size=64, n_nmf=2, nmf_points=400)
SPECS = [FaceSpec("f0", Traits(31, "male", "caucasian"), seed=11), FaceSpec("f1", Traits(50, "female", "asian"), seed=12)]


def _files(root):
    return sorted(p.relative_to(root) for p in root.rglob("*") if p.is_file())


def test_faces_are_byte_identical_here_and_on_a_local_cluster(tmp_path):
    here = build_faces(SPECS, tmp_path / "here", SMALL, progress=False)
    there = build_faces(SPECS, tmp_path / "there", SMALL, scheduler="processes:2", progress=False)
    assert [r.face_id for r in here] == [r.face_id for r in there] == ["f0", "f1"]
    for r in here:
        a, b = tmp_path / "here" / "faces" / r.face_id, tmp_path / "there" / "faces" / r.face_id
        names = _files(a)
        assert names == _files(b) and "model.json" in {str(n) for n in names}
        assert all(filecmp.cmp(a / n, b / n, shallow=False) for n in names), r.face_id
        assert set(r.timings) == {"subject", "capture", "fit"}
        m = read_model(a)
        assert m.basis.n_basis == 2 and m.albedo.shape == (64, 64, 3)
    # two seeds, two faces; no capture or work folder is left behind
    assert not filecmp.cmp(tmp_path / "here/faces/f0/albedo.exr", tmp_path / "here/faces/f1/albedo.exr", shallow=False)
    assert sorted(p.name for p in (tmp_path / "here").iterdir()) == ["bases", "database.json", "faces", "samples"]
    # a database: the faces recorded, and their NMF bases (one per face) stored once each
    db = open_database(tmp_path / "there")
    assert [r.id for r in db.records] == [s.face_id for s in SPECS] and db.records[0].made["via"] == "capture"
    assert len(list((tmp_path / "here" / "bases").iterdir())) == len(SPECS)


def test_a_build_resumes_and_rejects_bad_specs(tmp_path):
    first = build_faces(SPECS[:1], tmp_path, SMALL, progress=False)
    stamp = (tmp_path / "faces/f0/model.json").stat().st_mtime_ns
    again = build_faces(SPECS[:1], tmp_path, SMALL, progress=False)
    assert not first[0].resumed and again[0].resumed and again[0].timings == {}
    assert (tmp_path / "faces/f0/model.json").stat().st_mtime_ns == stamp
    with pytest.raises(InputError, match="appears twice"):
        build_faces([SPECS[0], SPECS[0]], tmp_path, SMALL)
    with pytest.raises(InputError, match="face id"):
        FaceSpec("../escape")
    with pytest.raises(InputError, match="n_lights"):
        FaceBuildOptions(n_lights=0)


def test_a_fitted_face_keeps_its_nmf_sample_for_the_analysis(tmp_path):
    """The NMF sample's full-basis solutions are on disk, and the analysis uses them (not w H of the k NMF BRDFs)."""
    from faceskin.experiments.faces import read_nmf_sample
    from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database
    from faceskin.io.basis_cache import cached_default_basis

    build_faces(SPECS[:1], tmp_path, SMALL, progress=False)
    sample = read_nmf_sample(tmp_path / "samples" / "f0.npz")
    assert sample["coeffs"].shape[1] == 59 and sample["coeffs"].shape[0] > 100
    assert tuple(sample["basis_names"]) == tuple(cached_default_basis().names)
    res = analyze_database(tmp_path, AnalysisOptions(points_per_face=300, ks=(1, 2, 3, 4), progress=False))
    curve = next(iter(res.brdf["nmf_curves"].values()))
    # w H of the face's two NMF BRDFs would be rank 2 (error ~0 at k = 2); the sample's solutions are not
    assert curve["relative_error"][1] > 0.01, curve


def test_the_truth_kept_beside_a_capture_build_is_the_ground_truth_build(tmp_path):
    """``truth_db``: the subjects written during a capture build equal a ``via="ground-truth"`` build, byte for byte."""
    from dataclasses import replace

    build_faces(SPECS[:1], tmp_path / "fitted", replace(SMALL, truth_db=str(tmp_path / "kept")), progress=False)
    build_faces(SPECS[:1], tmp_path / "truth", replace(SMALL, via="ground-truth"), progress=False)
    kept, truth = tmp_path / "kept", tmp_path / "truth"
    assert _files(kept) == _files(truth)
    for n in _files(truth):
        if n.name != "database.json":
            assert filecmp.cmp(kept / n, truth / n, shallow=False), n
    a, b = open_database(kept).records, open_database(truth).records
    assert [(r.id, r.traits, r.made) for r in a] == [(r.id, r.traits, r.made) for r in b]
    assert a[0].made["via"] == "ground-truth"
    # a fitted face built before, its truth not kept: a resumed build writes the truth alone
    build_faces(SPECS[:1], tmp_path / "fitted", replace(SMALL, truth_db=str(tmp_path / "later")), progress=False)
    assert _files(tmp_path / "later") == _files(truth)
    with pytest.raises(InputError, match="truth_db"):
        FaceBuildOptions(via="ground-truth", truth_db=str(tmp_path / "x"))
