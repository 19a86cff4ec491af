"""The held-out protocol of the recovery figures."""

import pytest

from faceskin.errors import InputError
from faceskin.experiments.recovery import holdout_split
from faceskin.rig.dome import make_dome


def test_holdout_split_of_the_demo_dome():
    rig = make_dome(150, 16, 64)
    h = holdout_split(rig)
    assert h.lights == tuple(range(7, 150, 15)) and len(h.lights) == 10 and h.camera == 8
    assert set(h.train_lights).isdisjoint(h.lights) and len(h.train_lights) == 140
    assert h.camera not in h.train_cameras and len(h.train_cameras) == 15
    assert all(c in h.train_cameras and l in h.lights for c, l in h.light_pairs)
    assert all(c == h.camera for c, _ in h.camera_pairs) and len(h.camera_pairs) == 5
    assert len(h.light_pairs) == 15


def test_holdout_split_bad_input():
    rig = make_dome(10, 4, 32)
    with pytest.raises(InputError, match="camera 9"):
        holdout_split(rig, camera=9)
    with pytest.raises(InputError, match="every light"):
        holdout_split(rig, light_stride=1, light_offset=0)


def test_the_demo_finds_the_head_scan_of_refdata(refdata):
    """The demo's path to ../shared/refdata is the one the tests use (it moved with the module once)."""
    from faceskin.experiments.demo import HEAD_DIR

    assert HEAD_DIR.resolve() == refdata / "heads" / "leeperrysmith"
    assert (HEAD_DIR / "LeePerrySmith_converted.obj").is_file()


def test_compared_rows_pair_each_quantity():
    import numpy as np

    from faceskin.experiments.recovery import compared_rows

    def rec(albedo, relight):
        return {"normal_median_deg": 0.6, "normal_p95_deg": 3.5, "albedo_median_rel": np.array(albedo),
                "sigma_tr_rel": {"cheek": np.array([0.01, 0.02, 0.03])}, "relight_lights": relight,
                "relight_camera": 0.05, "relight_lights_truth": 0.016, "relight_camera_truth": 0.015,
                "residual_full": 0.2, "residual_nmf": 0.21, "k": 4}

    rows = compared_rows({"paper": rec([0.06, 0.06, 0.05], 0.05), "best": rec([0.01, 0.01, 0.01], 0.04)})
    names = [r[0] for r in rows]
    assert names.count("normal angular error, 95th percentile") == 1  # the same for both: once
    assert [n for n in names if n.startswith("albedo")] == [
        "albedo Rd median relative error (R / G / B) -- paper", "albedo Rd median relative error (R / G / B) -- best"]
    assert any(n.endswith("-- best") and "held-out lights" in n for n in names)
    assert sum("ground truth itself" in n for n in names) == 1


def test_relighting_error_equals_each_pair_shaded_alone():
    """The pairs of one light shaded together (one subsurface source per light) give each pair's own figures."""
    from types import SimpleNamespace

    import numpy as np

    from faceskin.experiments.recovery import relighting_error
    from faceskin.render.renderer import Renderer, RenderOptions
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    model = make_subject(Traits(), seed=0, size=64, shape="procedural", resolution_mm=3.0)
    rig = make_dome(6, 4, 48)
    rng = np.random.default_rng(0)
    images = {(c, l): rng.uniform(0.0, 0.05, (48, 48, 3)) for c in range(4) for l in range(6)}
    capture = SimpleNamespace(rig=rig, images=images)
    pairs = [(0, 1), (2, 1), (3, 1), (0, 4), (1, 4), (2, 5)]
    got = relighting_error(model, capture, pairs)
    ren = Renderer(model, RenderOptions(subsurface="texture"))
    num = den = 0.0
    for (cam, light), row in zip(pairs, got["per_pair"]):
        res = ren.shade(ren.view(rig.cameras[cam]), [rig.lights[light]])
        photo = images[(cam, light)]
        skin = (res.coverage >= 1.0) & (photo.max(axis=2) < 0.999 * rig.full_well) & (res.radiance.max(axis=2) > 0)
        d = res.radiance[skin].astype(np.float64) - photo[skin]
        n_, d_ = float(np.sum(d ** 2)), float(np.sum(photo[skin] ** 2))
        assert (row["camera"], row["light"], row["pixels"]) == (cam, light, int(skin.sum())) and skin.any()
        assert row["rmse_rel"] == np.sqrt(n_ / d_)
        num, den = num + n_, den + d_
    assert got["rmse_rel"] == float(np.sqrt(num / den))
