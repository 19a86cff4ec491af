"""``faceskin analyze DB OUT [--compare DB2]`` end to end on the small database; a bad path is a one-line error."""

from __future__ import annotations

import json

import numpy as np

from faceskin.cli.main import EXIT_USER_ERROR, main


def test_analyze_writes_every_file_and_compares(population_db, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["analyze", str(population_db), str(out), "--points", "300", "--compare", str(population_db)])
    cap = capsys.readouterr()
    assert code == 0, cap.err
    assert "leave-one-out accuracy" in " ".join(cap.out.split())
    doc = json.loads((out / "analysis.json").read_text())
    assert doc["format"] == "faceskin.analysis" and doc["schema_version"] == 1 and doc["faceskin"]
    assert doc["meta"]["pyramid_height"] == 4 and doc["meta"]["n_bands"] == 19
    assert len(doc["albedo"]["edges"]["lo"]) == 19 and doc["units"]["sigma_tr"] == "mm^-1"
    for name in doc["figures"].values():
        assert (out / name).is_file() and (out / name).read_bytes()[:4] == b"\x89PNG"
    for name in ("fig14_brdf_condition", "fig15_nmf", "fig16_rgb_histograms", "albedo_pca", "fig17_translucency"):
        assert name in doc["figures"]
    html = (out / "report.html").read_text()
    assert "Table 2" in html and all(f'src="{n}"' in html for n in doc["figures"].values())
    z = np.load(out / "histograms.npz")
    assert z["H_skin"].shape == (12, 256, 19, 3) and z["edges"].shape == (19, 3, 257)
    # the same database compared with itself: no difference
    c = doc["compare"]
    assert len(c["common_faces"]) == 12
    for col in ("cheek", "forehead", "neck"):
        assert c["table2"][col]["mean_rel_diff"] == [0.0, 0.0, 0.0]
    assert (out / "compare_histograms.npz").is_file()
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporaries left


def test_a_bad_database_path_is_one_line_with_exit_2(tmp_path, capsys):
    code = main(["analyze", str(tmp_path / "nowhere"), str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == EXIT_USER_ERROR
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "database.json" in lines[0] and "nowhere" in lines[0]
    assert not (tmp_path / "out").exists()
    # a bad --compare path fails the same way, before anything is analysed or written
    code = main(["analyze", str(tmp_path / "nowhere"), str(tmp_path / "out"), "--compare", str(tmp_path / "x")])
    assert code == EXIT_USER_ERROR and len(capsys.readouterr().err.strip().splitlines()) == 1


def test_help_lists_analyze(capsys):
    assert main(["--help"]) == 0 and "analyze" in capsys.readouterr().out
    assert main(["analyze", "--help"]) == 0 and "--compare" in capsys.readouterr().out
