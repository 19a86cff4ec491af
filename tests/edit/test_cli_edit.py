"""``faceskin edit``: --list, the one-line errors, a full edit written as a bundle."""

from __future__ import annotations

import numpy as np

from faceskin.cli.main import main


def test_list_prints_the_traits(types_db, capsys):
    root, _ = types_db
    assert main(["edit", "--db", str(root), "--list"]) == 0
    out = capsys.readouterr().out
    assert "type-VI (2 faces)" in out and "female" in out and "types-V-VI" in out


def test_bad_traits_are_one_line_errors(types_db, capsys):
    root, _ = types_db
    face = root / "faces" / "tI-0"
    for args, what in ((["--trait", "asian=0.5"], "unknown trait 'asian'"),
                       (["--trait", "male=1.5"], "outside [-1, 1]"),
                       (["--trait", "male=0.7", "--trait", "type-VI=0.7"], "sum to 1.4"),
                       (["--region", "ears"], "regions: all, beard, no-beard"),
                       (["--add", "warts=3"], "features: freckles=N"),
                       (["--translucency", "1,2"], "three positive numbers")):
        code = main(["edit", str(face), str(root.parent / "out"), "--db", str(root), *args])
        err = capsys.readouterr().err.strip()
        assert code == 2 and err.count("\n") == 0 and what in err, (args, err)
    assert not (root.parent / "out").exists()


def test_an_edit_writes_a_readable_bundle(types_db, tmp_path, capsys):
    from faceskin.io.model_bundle import read_model

    root, _ = types_db
    out = tmp_path / "edited"
    code = main(["edit", str(root / "faces" / "tII-0"), str(out), "--db", str(root), "--trait", "types-V-VI=0.5",
                 "--trait", "female=-0.25", "--add", "freckles=30,moles=2", "--translucency", "1,1,1.2",
                 "--seed", "4"])
    assert code == 0, capsys.readouterr().err
    assert "histogram distance" in capsys.readouterr().out
    src, e = read_model(root / "faces" / "tII-0"), read_model(out)
    assert e.provenance["edit"]["traits"] == {"types-V-VI": 0.5, "female": -0.25}
    assert np.mean(e.albedo) < np.mean(src.albedo)  # towards the darker group
    np.testing.assert_allclose((e.translucency / src.translucency)[..., 0].mean(), 1.0, rtol=0.2)
    assert (e.translucency > 0).all()


def test_a_missing_analysis_is_computed_once_and_cached(a_db, tmp_path, capsys):
    import shutil

    root, _ = a_db
    copy = tmp_path / "db"
    shutil.copytree(root, copy, ignore=shutil.ignore_patterns("analysis"))
    assert main(["edit", "--db", str(copy), "--list"]) == 0
    assert "sweat (1 faces)" in capsys.readouterr().out
    cached = copy / "analysis" / "traits.npz"
    assert cached.is_file() and (copy / "analysis" / "analysis.json").is_file()
    stamp = cached.stat().st_mtime_ns
    assert main(["edit", "--db", str(copy), "--list"]) == 0 and cached.stat().st_mtime_ns == stamp
