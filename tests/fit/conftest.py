"""Fixtures of the fitting tests: one small virtual capture per session, and synthetic lumitexel tiles.

The capture (about 30 s on one core): a procedural face (4 mm mesh, 128^2
ground-truth maps, a 4-lobe basis) photographed by ``make_dome(40, 8, 128)``
-- 40 lights, 8 cameras, 128^2 HDR images -- with the contact sensor at the
forehead, a cheek and below the chin; written once into a session tmp dir.
"""

from __future__ import annotations

import numpy as np
import pytest

from faceskin.fit.lumitexels import extract_lumitexels
from faceskin.fit.normals import estimate_normals
from faceskin.io.capture_bundle import read_capture
from faceskin.io.model_bundle import read_model
from faceskin.model.brdf import BRDFBasis
from faceskin.model.library import library_specs, tabulate_lobes
from faceskin.model.lumitexel import LumitexelTile
from faceskin.rig.dome import geodesic_lights, make_dome
from faceskin.synth.dome import virtual_capture
from faceskin.synth.subject import make_subject, sensor_sites
from faceskin.synth.traits import Traits

CAPTURE_SIZE = 128  # maps, surfels and images
CAPTURE_LIGHTS = 40
CAPTURE_CAMERAS = 8
TINY_SIZE, TINY_LIGHTS, TINY_CAMERAS = 64, 16, 4  # the tiny capture of the bad-input and Dask tests


def _small_basis() -> BRDFBasis:
    specs = [s for s in library_specs() if s.family == "ggx"][::4]
    specs.append(next(s for s in library_specs() if s.family == "charlie"))
    return tabulate_lobes(specs)


@pytest.fixture(scope="session")
def tiny_capture_path(tmp_path_factory, small_basis):
    """A tiny capture (64^2 maps and images, 16 lights, 4 cameras; ~5 s). Shared: copy it before altering it."""
    model = make_subject(Traits(31, "male", "caucasian"), seed=3, size=TINY_SIZE, basis=small_basis,
                         resolution_mm=4.0, shape="procedural")
    out = tmp_path_factory.mktemp("tiny_capture") / "capture"
    virtual_capture(model, make_dome(TINY_LIGHTS, TINY_CAMERAS, TINY_SIZE), out, sites=sensor_sites(model), seed=0,
                    progress=False)
    return out


@pytest.fixture(scope="session")
def capture_path(tmp_path_factory):
    """Directory of the session's virtual capture bundle (with ground_truth/)."""
    model = make_subject(Traits(31, "male", "caucasian"), seed=3, size=CAPTURE_SIZE, basis=_small_basis(),
                         resolution_mm=4.0, shape="procedural")
    rig = make_dome(CAPTURE_LIGHTS, CAPTURE_CAMERAS, CAPTURE_SIZE)
    out = tmp_path_factory.mktemp("fit_capture") / "capture"
    virtual_capture(model, rig, out, sites=sensor_sites(model), seed=0, progress=False)
    return out


@pytest.fixture(scope="session")
def capture(capture_path):
    return read_capture(capture_path)


@pytest.fixture(scope="session")
def ground_truth(capture):
    """The SkinModel that made the capture (tests compare with it; fit/ never reads it)."""
    return read_model(capture.ground_truth_path)


@pytest.fixture(scope="session")
def lumitexels(capture):
    """In-memory lumitexels of the capture's texture surfels at the maps' resolution."""
    return extract_lumitexels(capture, size=CAPTURE_SIZE, progress=False)


@pytest.fixture(scope="session")
def normals(lumitexels):
    return estimate_normals(lumitexels)


@pytest.fixture(scope="session")
def gt_texels(lumitexels, ground_truth):
    """Ground-truth albedo, unit normal and translucency at every surfel's texel."""
    r, c = lumitexels.texels[:, 0], lumitexels.texels[:, 1]
    n = ground_truth.normal[r, c].astype(np.float64)
    return {"albedo": ground_truth.albedo[r, c].astype(np.float64),
            "normal": n / np.linalg.norm(n, axis=1, keepdims=True),
            "translucency": ground_truth.translucency[r, c].astype(np.float64)}


# ------------------------------------------------------------ synthetic tiles ---

def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


@pytest.fixture(scope="session")
def make_tile():
    """Factory of synthetic lumitexel tiles with an exactly known reflectance.

    ``make_tile(normals, geometric, fr_cos_fn, n_lights=150, n_cameras=16)``:
    surfels at the origin-side of a dome (positions spread 1 mm apart), the
    given true ``normals`` (n, 3) and scan ``geometric`` normals, and every
    (camera, light) pair with ``n . wi > 0`` and ``n . wo > 0`` (against both
    normals) as a sample with ``fr_cos = fr_cos_fn(wi, wo, n_true, surfel, camera, light)``
    (per-sample arrays, returns (M, 3)). Cameras on two rings in front of the
    face; lights from the geodesic dome.
    """

    def build(normals, geometric=None, fr_cos_fn=None, n_lights=150, n_cameras=16):
        n_true = _unit(normals)
        geo = n_true.copy() if geometric is None else _unit(geometric)
        n = n_true.shape[0]
        lights = np.array([lt.position for lt in geodesic_lights(n_lights, 1000.0)])
        az = np.radians(np.linspace(-80, 80, (n_cameras + 1) // 2))
        cams = []
        for elev in (np.radians(15.0), np.radians(-15.0)):
            for a in az:
                cams.append(900.0 * np.array([np.cos(elev) * np.sin(a), np.sin(elev), np.cos(elev) * np.cos(a)]))
        cams = np.array(cams[:n_cameras])
        position = np.stack([np.arange(n) * 1.0, np.zeros(n), np.zeros(n)], axis=1)
        surf, cam, lig = [], [], []
        for j in range(n):
            wo = _unit(cams - position[j])
            wi = _unit(lights - position[j])
            cam_ok = (wo @ n_true[j] > 0) & (wo @ geo[j] > 0)
            light_ok = (wi @ n_true[j] > 0) & (wi @ geo[j] > 0)
            cc, ll = np.meshgrid(np.flatnonzero(cam_ok), np.flatnonzero(light_ok), indexing="ij")
            surf.append(np.full(cc.size, j))
            cam.append(cc.ravel())
            lig.append(ll.ravel())
        surf, cam, lig = (np.concatenate(a) for a in (surf, cam, lig))
        wi = _unit(lights[lig] - position[surf])
        wo = _unit(cams[cam] - position[surf])
        fr = np.asarray(fr_cos_fn(wi, wo, n_true[surf], surf, cam, lig), dtype=np.float64).reshape(-1, 3)
        offsets = np.concatenate([[0], np.cumsum(np.bincount(surf, minlength=n))]).astype(np.int64)
        return LumitexelTile(start=0, stop=n, offsets=offsets, camera=cam.astype(np.int16),
                             light=lig.astype(np.int16), fr_cos=fr.astype(np.float32), position=position,
                             normal=geo, light_position=lights, camera_center=cams)

    return build


@pytest.fixture(scope="session")
def small_basis():
    """The capture's own (small) basis: ten GGX lobes and a sheen lobe of the library."""
    return _small_basis()


@pytest.fixture(scope="session")
def capture_size():
    return CAPTURE_SIZE
