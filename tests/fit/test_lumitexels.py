"""Lumitexel extraction: accounting, visibility (checked with independent rays), radiometry, bad pixels, storage."""

import numpy as np
import pytest
from scipy.ndimage import map_coordinates

from faceskin.errors import GeometryError, InputError
from faceskin.fit.lumitexel_sampling import sample_image as _sample
from faceskin.fit.lumitexels import extract_lumitexels, subdivided_surfels, texture_surfels
from faceskin.geometry.raycast import DEFAULT_EPSILON_MM, RayCaster
from faceskin.io.capture_bundle import CaptureBundle
from faceskin.io.lumitexel_store import LumitexelStore
from faceskin.model.calibration import Camera, Light, Rig
from faceskin.model.lumitexel import COUNT_FIELDS
from faceskin.model.mesh import TriMesh

SIZE = 128


def _candidates(store, rig, cams=None):
    """Independent count of (camera, light) pairs each surfel faces (smooth and triangle normals)."""
    s = store.surfels
    hn = store.surfel_set.horizon_normal
    n = np.zeros(store.n_surfels, np.int64)
    lights = np.array([lt.position for lt in rig.lights])
    lf = np.zeros((store.n_surfels, len(lights)), bool)
    for li, lp in enumerate(lights):
        d = lp - s.position
        lf[:, li] = (np.einsum("ij,ij->i", d, s.normal) > 0) & (np.einsum("ij,ij->i", d, hn) > 0)
    for ci, cam in enumerate(rig.cameras):
        if cams is not None and ci not in cams:
            continue
        d = cam.center - s.position
        cf = (np.einsum("ij,ij->i", d, s.normal) > 0) & (np.einsum("ij,ij->i", d, hn) > 0)
        n += cf * lf.sum(axis=1)
    return n


def _all_samples(store):
    """Concatenated (surfel, camera, light, fr_cos) of every tile."""
    parts = []
    for t in store.tiles():
        parts.append((t.start + t.sample_surfel, np.asarray(t.camera, np.int64), np.asarray(t.light, np.int64),
                      np.asarray(t.fr_cos)))
    return tuple(np.concatenate(p) for p in zip(*parts))


def test_counts_partition_the_candidate_pairs(lumitexels, capture):
    c = lumitexels.counts
    assert np.array_equal(c.n_candidates, _candidates(lumitexels, capture.rig))
    per_tile = np.concatenate([t.n_samples for t in lumitexels.tiles()])
    assert np.array_equal(per_tile, c.n_samples)
    tot = lumitexels.summary()
    assert tot["n_samples"] == sum(t.n_total for t in lumitexels.tiles())
    assert tot["n_missing_images"] == 0 and tot["n_nan"] == 0
    # a clean capture of the face: most candidates are samples, none lost to NaN
    assert tot["n_samples"] > 0.7 * tot["n_candidates"]
    assert 50 < tot["mean_samples"] < len(capture.rig.cameras) * len(capture.rig.lights)


def test_no_sample_from_a_camera_or_light_that_cannot_see_the_surfel(lumitexels, capture):
    surfel, cam, light, _ = _all_samples(lumitexels)
    s = lumitexels.surfels
    caster = RayCaster(capture.mesh)
    hn = lumitexels.surfel_set.horizon_normal
    centers = np.array([c.center for c in capture.rig.cameras])
    lights = np.array([lt.position for lt in capture.rig.lights])
    # independent rays: from the surfel to the camera (the extraction traced camera -> surfel and
    # compared depths); the first hit of the ray from the light towards the surfel's shadow-ray origin
    # (the extraction asked Embree's any-hit query from the surfel towards the light)
    seen = caster.visible(s.position[surfel], hn[surfel], centers[cam])
    start = s.position[surfel] + DEFAULT_EPSILON_MM * hn[surfel]
    to_p = start - lights[light]
    dist = np.linalg.norm(to_p, axis=1)
    t_hit, _, _ = caster.intersect(lights[light], to_p)
    lit = t_hit >= dist - 1e-6
    assert seen.all(), f"{np.count_nonzero(~seen)} samples from cameras that do not see their surfel"
    assert lit.all(), f"{np.count_nonzero(~lit)} samples from lights that do not reach their surfel"
    # and every sample projects inside its image
    for ci, camera in enumerate(capture.rig.cameras):
        xy, z = camera.project(s.position[surfel[cam == ci]])
        assert (z > 0).all()
        assert ((xy >= 0.5) & (xy <= [camera.width - 0.5, camera.height - 0.5])).all()


def test_fr_cos_is_the_bilinear_radiance_over_the_unshadowed_irradiance(lumitexels, capture):
    surfel, cam, light, fr_cos = _all_samples(lumitexels)
    rng = np.random.default_rng(0)
    pick = rng.choice(surfel.size, 400, replace=False)
    pos = lumitexels.surfels.position
    for i in pick:
        c, li, j = int(cam[i]), int(light[i]), int(surfel[i])
        xy, _ = capture.rig.cameras[c].project(pos[j:j + 1])
        img = capture.images[(c, li)]
        # scipy's order-1 spline is the bilinear interpolation between pixel centres (integer + 0.5)
        value = np.array([map_coordinates(img[:, :, k].astype(np.float64), [[xy[0, 1] - 0.5], [xy[0, 0] - 0.5]],
                                          order=1)[0] for k in range(3)])
        lt = capture.rig.lights[li]
        expect = value * np.sum((lt.position - pos[j]) ** 2) / lt.intensity
        np.testing.assert_allclose(fr_cos[i], expect, rtol=2e-6, atol=1e-12)


@pytest.fixture(scope="module")
def small_capture(capture):
    """Cameras 3 and 4 of the capture, 10 lights, images in memory (a dict)."""
    cams = [capture.rig.cameras[3], capture.rig.cameras[4]]
    lights = capture.rig.lights[:10]
    rig = Rig(cameras=cams, lights=lights, exposures=capture.rig.exposures, full_well=capture.rig.full_well,
              head_center=capture.rig.head_center, head_radius=capture.rig.head_radius)
    images = {(i, li): capture.images[(c, li)].copy() for i, c in enumerate((3, 4)) for li in range(10)}
    return CaptureBundle(rig=rig, mesh=capture.mesh, images=images, sensor=capture.sensor)


@pytest.fixture(scope="module")
def small_store(small_capture):
    return extract_lumitexels(small_capture, size=SIZE, progress=False)


def _touching(camera, points, r0, r1, c0, c1):
    """Which points' four bilinear taps touch the pixel block rows r0:r1, cols c0:c1."""
    xy, _ = camera.project(points)
    tc = np.floor(xy[:, 0] - 0.5).astype(int)
    tr = np.floor(xy[:, 1] - 0.5).astype(int)
    return (tc + 1 >= c0) & (tc < c1) & (tr + 1 >= r0) & (tr < r1)


def _pair_samples(store, cam, light):
    surfel, c, li, fr = _all_samples(store)
    m = (c == cam) & (li == light)
    return surfel[m], fr[m]


def test_injected_saturation_and_nan_are_excluded_and_counted(small_capture, small_store):
    base = small_store.counts.totals()
    images = dict(small_capture.images)
    fw = small_capture.rig.full_well
    # (a) a fully saturated image: every one of its samples becomes a saturated count
    images[(0, 2)] = np.full_like(images[(0, 2)], fw)
    sat_surfels, _ = _pair_samples(small_store, 0, 2)
    # (b) a block of NaN pixels: exactly the samples whose four bilinear taps touch it
    img = images[(1, 5)].copy()
    r0, r1, c0, c1 = 50, 70, 40, 64
    img[r0:r1, c0:c1, 1] = np.nan
    images[(1, 5)] = img
    nan_surfels, _ = _pair_samples(small_store, 1, 5)
    touch = _touching(small_capture.rig.cameras[1], small_store.surfels.position[nan_surfels], r0, r1, c0, c1)
    # (c) a caller's flag mask: one pixel under a sample, counted with the saturated ones
    flag_surfels, _ = _pair_samples(small_store, 1, 7)
    xy7, _ = small_capture.rig.cameras[1].project(small_store.surfels.position[flag_surfels[:1]])
    fr, fc = int(np.floor(xy7[0, 1])), int(np.floor(xy7[0, 0]))
    mask = np.zeros((SIZE, SIZE), bool)
    mask[fr, fc] = True
    n_flag = int(_touching(small_capture.rig.cameras[1], small_store.surfels.position[flag_surfels],
                           fr, fr + 1, fc, fc + 1).sum())
    bad = CaptureBundle(rig=small_capture.rig, mesh=small_capture.mesh, images=images)
    st = extract_lumitexels(bad, size=SIZE, progress=False, flags={(1, 7): mask})
    tot = st.counts.totals()
    assert n_flag >= 1 and tot["n_saturated"] == sat_surfels.size + n_flag
    assert tot["n_nan"] == int(touch.sum()) > 0
    assert tot["n_samples"] == base["n_samples"] - sat_surfels.size - int(touch.sum()) - n_flag
    assert tot["n_candidates"] == base["n_candidates"]
    assert np.array_equal(st.counts.n_candidates, small_store.counts.n_candidates)
    # no sample from the saturated image or from the NaN block
    assert _pair_samples(st, 0, 2)[0].size == 0
    left, fr = _pair_samples(st, 1, 5)
    assert np.array_equal(np.sort(left), np.sort(nan_surfels[~touch]))
    assert np.isfinite(fr).all()


def test_out_of_frame_samples_are_counted(small_capture, small_store):
    """Crop camera 1's images to their left half: the right half's samples become out-of-frame counts."""
    cam = small_capture.rig.cameras[1]
    w2 = cam.width // 2
    crop = Camera(K=cam.K, R=cam.R, t=cam.t, width=w2, height=cam.height, name=cam.name)
    rig = Rig(cameras=[small_capture.rig.cameras[0], crop], lights=small_capture.rig.lights,
              exposures=small_capture.rig.exposures, full_well=small_capture.rig.full_well)
    images = {k: (v[:, :w2].copy() if k[0] == 1 else v) for k, v in small_capture.images.items()}
    st = extract_lumitexels(CaptureBundle(rig=rig, mesh=small_capture.mesh, images=images), size=SIZE,
                            progress=False)
    pos = small_store.surfels.position
    xy_all, _ = cam.project(pos)
    moved = 0
    for li in range(len(rig.lights)):
        s_old, fr_old = _pair_samples(small_store, 1, li)
        s_new, fr_new = _pair_samples(st, 1, li)
        keep = xy_all[s_old, 0] <= w2 - 0.5
        assert np.array_equal(s_new, s_old[keep])
        np.testing.assert_array_equal(fr_new, fr_old[keep])  # same pixels, same values
        moved += int((~keep).sum())
    assert moved > 0
    # candidates of camera 1 that now project beyond the crop: previously any category but out-of-frame
    d = st.counts.n_out_of_frame - small_store.counts.n_out_of_frame
    assert (d >= 0).all() and d.sum() >= moved
    assert np.array_equal(st.counts.n_candidates, small_store.counts.n_candidates)


def test_disk_store_equals_the_memory_store(small_capture, small_store, tmp_path):
    st = extract_lumitexels(small_capture, size=SIZE, progress=False, store_dir=tmp_path / "lx", tile_size=3000)
    assert st.path == tmp_path / "lx" and st.n_tiles == -(-st.n_surfels // 3000)
    assert isinstance(st.tile(0).fr_cos, np.memmap)
    for a, b in zip(_all_samples(st), _all_samples(small_store), strict=True):
        np.testing.assert_array_equal(a, b)
    again = LumitexelStore.open(tmp_path / "lx")
    for f in COUNT_FIELDS:
        assert np.array_equal(getattr(again.counts, f), getattr(small_store.counts, f))
    np.testing.assert_array_equal(again.texels, small_store.texels)
    t = again.tile(1)
    np.testing.assert_allclose(np.linalg.norm(t.wi, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(t.cos_i, np.einsum("ij,ij->i", t.wi, t.normal[t.sample_surfel]), atol=1e-12)


def test_box_filter_of_one_pixel_is_the_bilinear_filter():
    rng = np.random.default_rng(1)
    img = rng.random((20, 30, 3)).astype(np.float32)
    bad = np.zeros((20, 30), np.uint8)
    xy = np.stack([rng.uniform(0.5, 29.5, 200), rng.uniform(0.5, 19.5, 200)], axis=1)
    lin, s1 = _sample(img, bad, xy, np.ones(200), "bilinear")
    box, s2 = _sample(img, bad, xy, np.ones(200), "box")
    np.testing.assert_allclose(box, lin, rtol=1e-9, atol=1e-12)
    # a 3-pixel box centred on a pixel centre is the mean of the 3x3 block; a NaN inside it is counted
    val, st = _sample(img, bad, np.array([[10.5, 7.5]]), np.array([3.0]), "box")
    np.testing.assert_allclose(val[0], img[6:9, 9:12].mean(axis=(0, 1)), rtol=1e-6)
    bad[8, 11] = 1
    _, st = _sample(img, bad, np.array([[10.5, 7.5], [14.5, 7.5]]), np.array([3.0, 3.0]), "box")
    assert st.tolist() == [1, 0]


def test_box_filter_extraction_agrees_with_bilinear(small_capture, small_store):
    st = extract_lumitexels(small_capture, size=SIZE, progress=False, filter="box")
    assert np.array_equal(st.counts.n_candidates, small_store.counts.n_candidates)
    a, b = _all_samples(st), _all_samples(small_store)
    key_a = a[0] * 10000 + a[1] * 1000 + a[2]
    key_b = b[0] * 10000 + b[1] * 1000 + b[2]
    common, ia, ib = np.intersect1d(key_a, key_b, return_indices=True)
    assert common.size > 0.9 * key_b.size
    ratio = a[3][ia].mean(axis=1) / b[3][ib].mean(axis=1)
    assert abs(np.median(ratio) - 1.0) < 0.01  # the same radiance, filtered over a slightly larger footprint


def test_subdivided_vertex_surfels(capture):
    sset = subdivided_surfels(capture.mesh, n_vertices=2 * capture.mesh.n_vertices)
    assert sset.texels is None and len(sset) == sset.mesh.n_vertices >= 2 * capture.mesh.n_vertices
    st = extract_lumitexels(capture, surfels=sset, progress=False, depth_tol_mm=1.5)
    assert np.array_equal(st.counts.n_candidates, _candidates(st, capture.rig))
    assert st.summary()["mean_samples"] > 50


def test_bad_inputs(capture):
    with pytest.raises(InputError, match="CaptureBundle"):
        extract_lumitexels("not a capture")
    with pytest.raises(InputError, match="filter"):
        extract_lumitexels(capture, size=SIZE, filter="gauss", progress=False)
    with pytest.raises(InputError, match="tile_size"):
        extract_lumitexels(capture, size=SIZE, tile_size=0, progress=False)
    with pytest.raises(InputError, match="depth_tol"):
        extract_lumitexels(capture, size=SIZE, depth_tol_mm=-1, progress=False)
    bare = TriMesh(capture.mesh.vertices, capture.mesh.faces)
    with pytest.raises(GeometryError, match="no uvs"):
        texture_surfels(bare, SIZE)
    dark = Rig(cameras=capture.rig.cameras[:1], lights=[Light([0, 0, 900.0], [1.0, 0.0, 1.0])])
    with pytest.raises(InputError, match="non-positive intensity"):
        extract_lumitexels(CaptureBundle(rig=dark, mesh=capture.mesh), size=SIZE, progress=False)
    with pytest.raises(InputError, match="flags"):
        extract_lumitexels(capture, size=SIZE, progress=False, flags={(0, 0): np.zeros((3, 3), bool)})
