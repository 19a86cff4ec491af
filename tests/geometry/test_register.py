"""Registration into the ICT atlas: the geometry parts, an ICT face onto another identity, the Lee Perry-Smith scan.

Tolerances are about twice what was measured (docs/experiments.md, 2026-12-24 "faceskin register").
"""

import json
from pathlib import Path

import numpy as np
import pytest

from faceskin.errors import FileFormatError, GeometryError, InputError
from faceskin.geometry.register import LandmarkWarp, SurfacePoints, closest_points, similarity_transform
from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.io.mesh import read_mesh
from faceskin.model.brdf import BRDFBasis
from faceskin.model.skin import SkinModel
from faceskin.model.texture import texel_centers
from faceskin.synth.ict import ICT_DIR, ict_face, load_ict
from faceskin.synth.ict_register import (
    FEATURE_POINTS,
    _feature_points_by_rule,
    IdentityFit,
    face_island_mask,
    fit_identity_to_surface,
    read_feature_points,
    register_model,
)

DATA = Path(__file__).resolve().parents[1] / "data"
LPS = ICT_DIR.parent / "leeperrysmith"
SIZE = 64


def _basis():
    return BRDFBasis(np.ones((1458000, 1), np.float32), ("flat",), "linear")


def painted(size: int) -> np.ndarray:
    """A smooth albedo painted as a function of the atlas uv (the truth an exact registration returns)."""
    uv = texel_centers(size).reshape(size, size, 2)
    u, v = uv[..., 0], uv[..., 1]
    return np.stack([0.3 + 0.2 * np.sin(6 * np.pi * u), 0.3 + 0.2 * np.cos(5 * np.pi * v), 0.2 + 0.1 * u],
                    -1).astype(np.float32)


def model_on(mesh, albedo) -> SkinModel:
    n = np.zeros_like(albedo)
    n[..., 2] = 1.0
    return SkinModel(mesh=mesh, albedo=albedo, translucency=np.full_like(albedo, 2.0), normal=n,
                     coeffs=albedo[..., :1].copy(), basis=_basis(), provenance={"made_by": "test_register"})


# ------------------------------------------------------------ geometry parts ---

def test_similarity_recovers_a_reflection_free_motion():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(20, 3)) * 50
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    s, rot, t = similarity_transform(x, 1.1 * x @ q.T + [5.0, -2.0, 7.0])
    assert s == pytest.approx(1.1, abs=1e-9) and np.allclose(rot, q, atol=1e-9) and np.allclose(t, [5, -2, 7])
    with pytest.raises(InputError):
        similarity_transform(x[:2], x[:2])


def test_thin_plate_warp_is_exact_at_the_points_and_smooth_with_smoothing():
    rng = np.random.default_rng(4)
    src = rng.normal(size=(20, 3)) * 50
    dst = src + rng.normal(size=(20, 3)) * 3
    exact = LandmarkWarp(src, dst)
    assert exact.residuals().max() < 1e-6
    smooth = LandmarkWarp(src, dst, smoothing=100.0)
    assert 0.1 < smooth.residuals().mean() < 5.0
    affine = LandmarkWarp(src, src @ np.diag([1.1, 0.9, 1.0]) + 3.0)  # an affine map is reproduced everywhere
    far = rng.normal(size=(50, 3)) * 200
    assert np.abs(affine(far) - (far @ np.diag([1.1, 0.9, 1.0]) + 3.0)).max() < 1e-6
    with pytest.raises(InputError):
        LandmarkWarp(src[:4], dst[:4])


def test_closest_points_lie_on_the_mesh_with_consistent_barycentrics():
    mesh = ict_face()
    rng = np.random.default_rng(5)
    q = mesh.vertices[rng.integers(0, mesh.n_vertices, 500)] + rng.normal(size=(500, 3)) * 3
    hit = closest_points(mesh, q)
    assert np.abs(hit.interpolate(mesh, mesh.vertices) - hit.position).max() < 1e-6
    assert np.allclose(np.linalg.norm(q - hit.position, axis=1), hit.distance)
    assert hit.distance.max() < 3 * 3 * 3  # no farther than the offset drawn


# --------------------------------------------------------- ICT onto ICT ---

def test_feature_points_are_the_documented_rule():
    assert _feature_points_by_rule(load_ict()) == FEATURE_POINTS and len(FEATURE_POINTS) == 20


@pytest.fixture(scope="module")
def ict_pair():
    ict = load_ict()
    mesh = ict_face(seed=1)
    y = mesh.vertices[ict.split_vertices(list(FEATURE_POINTS.values()))]
    return ict, mesh, y


def test_an_ict_face_registered_onto_another_identity_returns_its_maps(ict_pair):
    ict, mesh, y = ict_pair
    truth = painted(SIZE)
    out, rep = register_model(model_on(mesh, truth), y)  # the defaults: 40 modes, sigma 1 mm, smoothing 1e4
    out.validate()
    assert out.mesh.n_vertices == ict.neutral.shape[0] and np.array_equal(out.mesh.uvs, ict.uvs)
    # measured: fit residual RMS 0.70 mm, 0.45 (max 0.95) after the smoothed warp and the projection;
    # RMS projection 1.29 mm; face island 98.9 % covered
    d = rep.as_dict()
    assert d["rms_fit_residual_mm"] < 1.4 and rep.projected_residual.max() < 2.0
    assert rep.face_coverage > 0.978 and rep.rms_projection_mm < 2.6
    # true correspondence (shared topology): face vertices land 1.19 mm RMS from their own (max 6.7)
    face_v = ict.source_index <= ict.landmarks["regions"]["face_full"][1]
    err_v = np.linalg.norm(out.mesh.vertices - mesh.vertices, axis=1)[face_v]
    assert np.sqrt(np.mean(err_v ** 2)) < 2.4
    # the painted map comes back: per-texel max channel error median 0.0033, 95th percentile 0.029
    face, _, _ = rasterize_uv(ict_face(), SIZE)
    m = face_island_mask(SIZE) & (face >= 0)
    err = np.abs(out.albedo - truth)[m].max(axis=1)
    assert np.median(err) < 0.007 and np.percentile(err, 95) < 0.06
    assert np.abs(np.linalg.norm(out.normal, axis=2) - 1).max() < 1e-3
    assert out.provenance["source"] == {"made_by": "test_register"}
    json.dumps(out.provenance)


def test_the_identity_fit_makes_the_warp_better(ict_pair):
    ict, mesh, y = ict_pair
    face_v = ict.source_index <= ict.landmarks["regions"]["face_full"][1]
    rms = {}
    for n in (0, 40):
        out, _ = register_model(model_on(mesh, painted(32)), y, n_modes=n)
        rms[n] = np.sqrt(np.mean(np.linalg.norm(out.mesh.vertices - mesh.vertices, axis=1)[face_v] ** 2))
    assert rms[40] < 0.75 * rms[0]  # measured 1.19 against 2.26 mm


def baked_normals(mesh, size):
    """The mesh's smooth normals at every texel of its uv atlas (+z off the charts): an object-space normal map."""
    face, bary, _ = rasterize_uv(mesh, size)
    sel = face.ravel() >= 0
    vn = SurfacePoints(None, face.ravel()[sel], bary.reshape(-1, 2)[sel], None).interpolate(mesh, mesh.vertex_normals())
    n = np.tile(np.array([0.0, 0.0, 1.0]), (size * size, 1))
    n[sel] = vn / np.linalg.norm(vn, axis=1, keepdims=True)
    return n.reshape(size, size, 3).astype(np.float32), face >= 0


def test_object_space_normals_carry_over_unchanged(ict_pair):
    ict, mesh, y = ict_pair
    model = model_on(mesh, painted(SIZE))
    model.normal, _ = baked_normals(mesh, SIZE)
    out, _ = register_model(model, y)
    ref, chart = baked_normals(out.mesh, SIZE)  # the registered mesh lies on the source: its normals
    ang = np.degrees(np.arccos(np.clip((out.normal * ref).sum(axis=2), -1, 1)))[chart & face_island_mask(SIZE)]
    assert np.median(ang) < 0.6 and np.percentile(ang, 95) < 17.0  # measured 0.27 and 8.5 degrees


def test_icp_refinement_brings_a_displaced_face_back(ict_pair):
    ict, mesh, _ = ict_pair
    c, s = np.cos(0.05), np.sin(0.05)
    start = IdentityFit(np.zeros(0), 1.03, np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]), np.array([3.0, -4.0, 2.0]))
    idx = np.arange(ict.landmarks["regions"]["face_narrow"][1] + 1)
    before = closest_points(mesh, start.model_vertices(ict)[idx]).distance
    fit = fit_identity_to_surface(mesh, start, n_modes=10, iterations=3)
    after = closest_points(mesh, fit.model_vertices(ict)[idx]).distance
    # measured: 5.87 mm RMS distance to the surface before, 2.27 after
    assert np.sqrt(np.mean(before ** 2)) > 5.0 and np.sqrt(np.mean(after ** 2)) < 4.5
    far = IdentityFit(np.zeros(0), 1.0, np.eye(3), np.array([0.0, 0.0, 1000.0]))
    with pytest.raises(GeometryError, match="does not overlap"):
        fit_identity_to_surface(mesh, far, n_modes=5, iterations=1)


# ------------------------------------------------------ Lee Perry-Smith ---

@pytest.fixture(scope="module")
def lps():
    if not (LPS / "LeePerrySmith_converted.obj").is_file():
        pytest.skip("the Lee Perry-Smith scan is not in ../shared/refdata")
    return read_mesh(LPS / "LeePerrySmith_converted.obj", scale=53.0)


def test_the_lee_perry_smith_scan_registers_from_its_shipped_points(lps):
    from skimage.io import imread
    from skimage.transform import resize

    y = read_feature_points(DATA / "leeperrysmith_landmarks.json", lps)
    colour = (imread(LPS / "Map-COL.jpg").astype(np.float32) / 255) ** 2.2
    albedo = (resize(colour, (128, 128), anti_aliasing=True) * 0.95).astype(np.float32)
    out, rep = register_model(model_on(lps, albedo), y)
    out.validate()
    # measured: fit residual RMS 2.12 mm (max 5.8), 1.76 (max 4.95) after the smoothed warp and the projection,
    # RMS projection 2.57 mm, face island 92.4 % covered, atlas 84.0 %
    d = rep.as_dict()
    assert d["rms_fit_residual_mm"] < 4.3 and rep.fit_residual.max() < 12.0
    assert d["rms_projected_residual_mm"] < 3.5 and rep.projected_residual.max() < 10.0
    assert rep.rms_projection_mm < 5.2 and rep.face_coverage > 0.85 and rep.atlas_coverage > 0.68
    # the layout: the upper lip's texel (ICT atlas) is redder than the forehead, nasion and chin's
    # (measured red / green 2.95 against at most 1.89)
    ict = load_ict()

    def redness(name):
        u, v = ict.uvs[ict.split_vertices([FEATURE_POINTS[name]])[0]]
        r, g = out.albedo[int(v * 128), int(u * 128), :2]
        return r / g

    assert redness("upper_lip") > 1.3 * max(redness("forehead"), redness("nasion"), redness("chin"))


# ---------------------------------------------------------- feature file ---

@pytest.mark.parametrize("doc, words", [
    ("{not json", "not valid JSON"),
    ('{"points": [1, 2]}', "expected an object"),
    ('{"points": {"nose_tip": 1}}', "missing"),
])
def test_bad_feature_files_are_one_line_errors(tmp_path, doc, words):
    p = tmp_path / "l.json"
    p.write_text(doc)
    with pytest.raises(FileFormatError, match=words) as exc:
        read_feature_points(p, ict_face())
    assert str(p) in str(exc.value) and "\n" not in str(exc.value)


def test_feature_file_index_range_names_and_points(tmp_path):
    mesh = ict_face(seed=2)
    ict = load_ict()
    pts = {k: int(i) for k, i in zip(FEATURE_POINTS, ict.split_vertices(list(FEATURE_POINTS.values())))}
    p = tmp_path / "l.json"
    pts["chin"] = mesh.vertices[pts["chin"]].tolist()  # a point in mm instead of an index
    p.write_text(json.dumps({"points": pts}))
    y = read_feature_points(p, mesh)
    assert np.abs(y - mesh.vertices[ict.split_vertices(list(FEATURE_POINTS.values()))]).max() < 1e-6
    bad = dict(pts, nose_tip=mesh.n_vertices)
    p.write_text(json.dumps({"points": bad}))
    with pytest.raises(FileFormatError, match="outside the mesh"):
        read_feature_points(p, mesh)
    renamed = {("nose" if k == "nose_tip" else k): v for k, v in pts.items()}
    p.write_text(json.dumps({"points": renamed}))
    with pytest.raises(FileFormatError, match="unknown nose"):
        read_feature_points(p, mesh)
