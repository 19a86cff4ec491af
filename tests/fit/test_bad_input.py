"""Bad input to the fit: missing images, wrong sizes, NaN pixels, a saturated light, a blind camera, a dead fibre.

Every case either stops with a typed error naming the file / capture, or is
left out, counted and reported in one warning line (fit/lumitexels.py "Bad
input"). The captures are copies of one small virtual capture (64^2 maps and
images, 16 lights, 4 cameras; ~5 s to make), corrupted on disk.
"""

import dataclasses
import json
import shutil

import numpy as np
import pytest

from faceskin.cli.main import EXIT_USER_ERROR, main
from faceskin.errors import FileFormatError, GeometryError, MissingFileError
from faceskin.fit.diffuse import estimate_albedo
from faceskin.fit.input_report import NAN_WARN_FRACTION
from faceskin.fit.lumitexels import extract_lumitexels
from faceskin.fit.normals import estimate_normals
from faceskin.fit.pipeline import FitOptions, fit_capture, subset_capture
from faceskin.fit.translucency import estimate_translucency
from faceskin.geometry.surfels import surfels_from_texture
from faceskin.io.capture_bundle import image_relpath, read_capture
from faceskin.io.exr import write_rgb
from faceskin.io.merl import write_merl
from faceskin.io.model_bundle import read_model

SIZE, N_LIGHTS, N_CAMERAS = 64, 16, 4  # conftest.py's tiny capture (TINY_SIZE, TINY_LIGHTS, TINY_CAMERAS)


@pytest.fixture(scope="module")
def basis(small_basis):
    return small_basis


@pytest.fixture(scope="module")
def clean_path(tiny_capture_path):
    return tiny_capture_path


@pytest.fixture(scope="module")
def clean(clean_path):
    cap = read_capture(clean_path)
    return cap, extract_lumitexels(cap, size=SIZE, progress=False)


@pytest.fixture(scope="module")
def gt(clean_path):
    return read_model(clean_path / "ground_truth")


def _copy(clean_path, tmp_path):
    dst = tmp_path / "capture"
    shutil.copytree(clean_path, dst)
    return dst


def _samples(store):
    """Sorted (surfel, camera, light) rows and their fr_cos, over every tile."""
    rows, fr = [], []
    for t in store.tiles():
        rows.append(np.stack([t.start + t.sample_surfel, np.asarray(t.camera, np.int64),
                              np.asarray(t.light, np.int64)], 1))
        fr.append(np.asarray(t.fr_cos))
    rows, fr = np.concatenate(rows), np.concatenate(fr)
    order = np.lexsort(rows.T[::-1])
    return rows[order], fr[order]


def _key(rows):
    """One sortable int per (surfel, camera, light) row (in the order of :func:`_samples`)."""
    return (rows[:, 0] * N_CAMERAS + rows[:, 1]) * N_LIGHTS + rows[:, 2]


def _clean_without(clean_store, drop):
    """The clean store's samples minus those where ``drop(camera, light)`` holds."""
    rows, fr = _samples(clean_store)
    keep = ~drop(rows[:, 1], rows[:, 2])
    return rows[keep], fr[keep]


def _assert_same_samples(a, b):
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])  # same pixels, same values


def _albedo_error(store, gt):
    """Median relative error of the stable-minimum albedo per channel, and the albedo."""
    alb = estimate_albedo(store, normals=estimate_normals(store).normal)
    r, c = store.texels[:, 0], store.texels[:, 1]
    want = gt.albedo[r, c].astype(np.float64)
    ok = alb.valid
    return np.median(np.abs(alb.rd[ok] / want[ok] - 1.0), axis=0), alb


# ----------------------------------------------------------- missing images ---

def test_missing_images_are_left_out_counted_and_named(clean_path, clean, tmp_path):
    path = _copy(clean_path, tmp_path)
    (path / image_relpath(1, 3)).unlink()
    shutil.rmtree(path / "images" / "cam02")  # a whole camera
    for c in range(N_CAMERAS):  # a whole light
        (path / image_relpath(c, 5)).unlink(missing_ok=True)
    st = extract_lumitexels(read_capture(path), size=SIZE, progress=False)
    assert st.input_counts["n_missing_images"] == st.n_missing_images == 1 + N_LIGHTS + (N_CAMERAS - 1)
    assert st.input_counts["n_missing_cameras"] == 1 and st.input_counts["n_missing_lights"] == 1
    (msg,) = st.warnings
    assert "20 of 64 images missing" in msg and "'cam02'" in msg and "'light005'" in msg
    assert str(image_relpath(1, 3)) in msg and str(path) in msg
    on_disk = extract_lumitexels(read_capture(path), size=SIZE, progress=False, store_dir=tmp_path / "lx")
    assert on_disk.warnings == st.warnings and on_disk.input_counts == st.input_counts  # kept in the manifest
    # exactly the clean samples of the remaining images
    _assert_same_samples(_samples(st), _clean_without(clean[1], lambda c, li: (c == 2) | (li == 5)
                                                      | ((c == 1) & (li == 3))))


def test_no_image_at_all_is_an_error_naming_the_capture(clean_path, tmp_path):
    path = _copy(clean_path, tmp_path)
    shutil.rmtree(path / "images")
    with pytest.raises(MissingFileError, match="has no image") as err:
        extract_lumitexels(read_capture(path), size=SIZE, progress=False)
    assert err.value.path == str(path / "images")


# ------------------------------------------------------------ wrong size ---

def test_an_image_of_the_wrong_size_is_refused_before_any_work(clean_path, tmp_path):
    path = _copy(clean_path, tmp_path)
    bad = path / image_relpath(3, 15)  # camera 3 under light 15: refused even if nothing read it
    write_rgb(bad, np.full((48, SIZE, 3), 0.1, np.float32))
    with pytest.raises(FileFormatError, match=f"image is {SIZE}x48 but camera 3 .* is {SIZE}x{SIZE}") as err:
        extract_lumitexels(read_capture(path), size=SIZE, progress=False)
    assert err.value.path == str(bad)


# ------------------------------------------------------------ NaN pixels ---

def test_nan_pixels_in_a_bundle_are_an_error_naming_the_file(clean_path, clean, tmp_path):
    """The capture bundle refuses an image with NaN / Inf (io/capture_bundle.py policy)."""
    path = _copy(clean_path, tmp_path)
    file = path / image_relpath(0, 0)
    img = clean[0].images[(0, 0)].copy()
    img[30, 30, 1] = np.nan
    write_rgb(file, img)
    with pytest.raises(FileFormatError, match="1 NaN/Inf") as err:
        extract_lumitexels(read_capture(path), size=SIZE, progress=False)
    assert err.value.path == str(file)


def test_nan_pixels_in_memory_are_excluded_counted_and_reported(clean, gt):
    cap, ref = clean
    images = {k: cap.images[k] for k in cap.images}
    one = images[(0, 0)].copy()
    one[32, 32] = np.nan  # one pixel: a handful of samples, under the warning threshold
    images[(0, 0)] = one
    st1 = extract_lumitexels(dataclasses.replace(cap, images=images), size=SIZE, progress=False)
    block = images[(1, 2)].copy()
    block[16:48, 16:48, 0] = np.inf  # a block: beyond it
    images[(1, 2)] = block
    st2 = extract_lumitexels(dataclasses.replace(cap, images=images), size=SIZE, progress=False)
    for st in (st1, st2):
        # every sample on a bad pixel moves from n_samples to n_nan; nothing else changes
        np.testing.assert_array_equal(st.counts.n_samples + st.counts.n_nan, ref.counts.n_samples + ref.counts.n_nan)
        np.testing.assert_array_equal(st.counts.n_saturated, ref.counts.n_saturated)
        rows, fr = _samples(st)
        assert np.isfinite(fr).all()
        ref_rows, ref_fr = _samples(ref)  # the survivors are the clean samples, unchanged
        key, ref_key = _key(rows), _key(ref_rows)
        idx = np.searchsorted(ref_key, key)
        np.testing.assert_array_equal(ref_key[idx], key)
        np.testing.assert_array_equal(ref_fr[idx], fr)
    n1, n2 = int(st1.counts.n_nan.sum()), int(st2.counts.n_nan.sum())
    read = int(st1.counts.n_samples.sum()) + n1
    assert 0 < n1 <= NAN_WARN_FRACTION * read and not st1.warnings
    assert n2 > NAN_WARN_FRACTION * read
    (msg,) = st2.warnings
    assert f"{n2} samples" in msg and "NaN/Inf" in msg and str(image_relpath(1, 2)) in msg
    # nothing NaN reaches the albedo: untouched surfels keep their clean estimate, the others stay accurate
    err_ref, alb_ref = _albedo_error(ref, gt)
    err2, alb2 = _albedo_error(st2, gt)
    hit = st2.counts.n_nan > 0
    np.testing.assert_allclose(alb2.rd[~hit], alb_ref.rd[~hit], rtol=1e-12)
    assert (alb2.valid <= alb_ref.valid).all() and (alb2.valid[~hit] == alb_ref.valid[~hit]).all()
    print("NaN block: median albedo error", err2, "clean", err_ref, "estimated", alb2.valid[hit].sum(), "of",
          alb_ref.valid[hit].sum(), "surfels that lost samples")
    assert (err2 < 0.05).all() and (err2 < err_ref + 0.005).all(), (err2, err_ref)


# ------------------------------------------------------- a saturated light ---

def _saturate_light(path, light, full_well):
    for c in range(N_CAMERAS):
        write_rgb(path / image_relpath(c, light), np.full((SIZE, SIZE, 3), full_well, np.float32))


def test_a_saturated_light_is_left_out_and_named(clean_path, clean, gt, tmp_path):
    """Measured: median albedo error (1.82, 2.05, 2.16) % (clean 1.81, 2.04, 2.16), as without the light."""
    cap, ref = clean
    path = _copy(clean_path, tmp_path)
    _saturate_light(path, 0, cap.rig.full_well)
    st = extract_lumitexels(read_capture(path), size=SIZE, progress=False)
    rows, _ = _samples(ref)
    assert int(st.counts.n_saturated.sum()) == int(ref.counts.n_saturated.sum()) + int((rows[:, 2] == 0).sum())
    assert st.input_counts["n_saturated_lights"] == 1
    (msg,) = st.warnings
    assert "light 0 ('light000') is saturated: every one of its" in msg and str(path) in msg
    _assert_same_samples(_samples(st), _clean_without(ref, lambda c, li: li == 0))
    # the fit is as good as without that light
    without = extract_lumitexels(subset_capture(cap, lights=range(1, N_LIGHTS)), size=SIZE, progress=False)
    err_sat, alb_sat = _albedo_error(st, gt)
    err_without, alb_without = _albedo_error(without, gt)
    err_clean, _ = _albedo_error(ref, gt)
    print("median albedo error: clean", err_clean, "saturated light", err_sat, "light removed", err_without)
    np.testing.assert_allclose(alb_sat.rd, alb_without.rd, rtol=1e-9)
    assert (err_sat < 0.05).all() and (err_sat <= err_without + 1e-9).all()


# ------------------------------------------------------ a camera that sees nothing ---

def _look_away(cam):
    """Turn a camera (rig.json dict) half round about its y axis, its centre kept."""
    R, t = np.array(cam["R"]), np.array(cam["t"])
    centre = -R.T @ t
    R2 = np.diag([-1.0, 1.0, -1.0]) @ R
    cam["R"], cam["t"] = R2.tolist(), (-R2 @ centre).tolist()


def test_a_blind_camera_is_named_and_the_fit_goes_on(clean_path, clean, tmp_path):
    path = _copy(clean_path, tmp_path)
    rig = json.loads((path / "rig.json").read_text())
    _look_away(rig["cameras"][1])
    (path / "rig.json").write_text(json.dumps(rig))
    st = extract_lumitexels(read_capture(path), size=SIZE, progress=False)
    assert st.input_counts["n_blind_cameras"] == 1
    (msg,) = st.warnings
    assert "camera 1 ('cam01') sees no surfel" in msg and "rig.json" in msg
    _assert_same_samples(_samples(st), _clean_without(clean[1], lambda c, li: c == 1))
    np.testing.assert_array_equal(st.counts.n_candidates, clean[1].counts.n_candidates)
    for i, cam in enumerate(rig["cameras"]):
        if i != 1:
            _look_away(cam)
    (path / "rig.json").write_text(json.dumps(rig))
    with pytest.raises(GeometryError, match="no camera sees the scan") as err:
        extract_lumitexels(read_capture(path), size=SIZE, progress=False)
    assert str(path) in str(err.value)


# ------------------------------------------------------------ a dead fibre ---

def _site_truth(gt, position):
    s, tx = surfels_from_texture(gt.mesh, gt.size)
    j = int(np.argmin(np.linalg.norm(s.position - position, axis=1)))
    return 1.0 / gt.translucency[tx[j, 0], tx[j, 1]].astype(np.float64)


def test_dead_fibres_are_dropped_counted_and_sigma_tr_recovered(clean_path, gt, tmp_path):
    path = _copy(clean_path, tmp_path)
    sensor = json.loads((path / "sensor.json").read_text())
    sensor["profiles"][0]["values"][4] = [0.0, 0.0, 0.0]  # a dead fibre
    sensor["profiles"][1]["values"][7][1] = -2e-4  # a negative reading in one channel
    (path / "sensor.json").write_text(json.dumps(sensor))
    cap = read_capture(path)
    res = estimate_translucency(cap.sensor)
    assert res.n_dead_fibres == 2
    assert [s.dead_fibres for s in res.sites] == [(4,), (7,), ()]
    assert len(res.warnings) == 2
    for msg, prof in zip(res.warnings, cap.sensor[:2], strict=True):
        assert "dead fibre" in msg and prof.location in msg
    for site in res.sites:  # measured: within 0.14 % of the ground truth
        print(site.location, "sigma_tr relative error", site.sigma_tr / _site_truth(gt, site.position) - 1.0)
        np.testing.assert_allclose(site.sigma_tr, _site_truth(gt, site.position), rtol=0.05)
    sensor["profiles"][2]["values"][3][0] = float("nan")  # a NaN cannot be in a bundle: a clear error
    (path / "sensor.json").write_text(json.dumps(sensor))
    with pytest.raises(FileFormatError) as err:
        read_capture(path)
    assert err.value.path == str(path / "sensor.json")


# ---------------------------------------------------------- the whole fit ---

def test_fit_reports_every_problem_and_stays_good(clean_path, gt, basis, tmp_path):
    """Missing images, a saturated light, a blind camera and a dead fibre at once.

    Measured: median albedo error of the baked map (4.2, 4.6, 4.3) %.
    """
    path = _copy(clean_path, tmp_path)
    (path / image_relpath(0, 7)).unlink()
    _saturate_light(path, 3, read_capture(clean_path).rig.full_well)
    rig = json.loads((path / "rig.json").read_text())
    _look_away(rig["cameras"][2])
    (path / "rig.json").write_text(json.dumps(rig))
    sensor = json.loads((path / "sensor.json").read_text())
    sensor["profiles"][1]["values"][2] = [0.0, 0.0, 0.0]
    (path / "sensor.json").write_text(json.dumps(sensor))
    res = fit_capture(read_capture(path), basis,
                      FitOptions(size=SIZE, n_nmf=2, nmf_ks=(), disk_filter=False), progress=False)
    c = res.counts
    assert (c["n_missing_images"], c["n_saturated_lights"], c["n_blind_cameras"], c["n_dead_fibres"]) == (1, 1, 1, 1)
    assert c["n_saturated"] > 0 and c["n_nan"] == 0
    assert len(res.warnings) == 4
    for needle in ("1 of 64 images missing", "light 3 ('light003') is saturated", "camera 2 ('cam02')",
                   "dead fibre(s) [2]"):
        assert sum(needle in w for w in res.warnings) == 1, needle
    assert res.model.provenance["fit"]["warnings"] == res.warnings
    res.model.validate()
    rel = np.abs(res.model.albedo / gt.albedo - 1.0).reshape(-1, 3)
    med = np.median(rel, axis=0)
    print("albedo median relative error with four bad inputs:", med)
    assert (med < 0.05).all()


# ------------------------------------------------------------ the CLI ---

@pytest.mark.parametrize("case", ["wrong size", "no images"])
def test_cli_fit_error_is_one_line_naming_the_file(clean_path, tmp_path, capsys, case):
    path = _copy(clean_path, tmp_path)
    if case == "wrong size":
        bad = path / image_relpath(2, 4)
        write_rgb(bad, np.full((SIZE, 40, 3), 0.1, np.float32))
    else:
        bad = path / "images"
        shutil.rmtree(bad)
    merl = tmp_path / "merl"
    merl.mkdir()
    write_merl(merl / "grey.binary", np.full((1458000, 3), 0.1))
    code = main(["fit", str(path), str(tmp_path / "model"), "--size", str(SIZE), "--k", "1", "--basis", str(merl)])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == EXIT_USER_ERROR
    assert len(lines) == 1 and lines[0].startswith(f"faceskin: error: {bad}:"), err
    assert "Traceback" not in err and not (tmp_path / "model").exists()
