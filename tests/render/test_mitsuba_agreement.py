"""Agreement with an independent renderer: Mitsuba 3 (scalar_rgb), same camera, light and geometry.

Lambertian: faceskin's BRDF-approximation term with eta = 1 (Ft = 1) is
``Rd / pi`` — Mitsuba's ``diffuse``. Microfacet: a GGX lobe (separable Smith
G1, dielectric Fresnel at the half-vector angle, eta 1.5) tabulated here in
the MERL layout with this file's own formulas, rendered by faceskin's surface
term without the skin model's extra ``Fr(eta, n . wi)`` factor — Mitsuba's
``roughconductor`` with ``k = 0`` evaluates the same function.
Tolerance (the issue's): relative RMSE <= 2 % on fully covered lit pixels.
"""

import numpy as np
import pytest
import trimesh

from faceskin.model.brdf import BRDFBasis
from faceskin.model.calibration import Camera, Light
from faceskin.model.halfdiff import merl_bin_directions
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel
from faceskin.render import mitsuba as fm
from faceskin.io.mesh import write_scene_ply
from faceskin.render.renderer import Renderer, RenderOptions
from faceskin.rig.dome import look_at

ALPHA, ETA_LOBE = 0.3, 1.5
RD = [0.6, 0.4, 0.3]


def _ggx_table(alpha, eta):
    wi, wo = merl_bin_directions()
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    ci, co, ch = wi[:, 2], wo[:, 2], h[:, 2]
    a2 = alpha ** 2
    d = a2 / (np.pi * (ch ** 2 * (a2 - 1) + 1) ** 2)

    def g1(c):
        c = np.clip(c, 1e-9, 1.0)
        return 2.0 / (1.0 + np.sqrt(1.0 + a2 * (1.0 - c ** 2) / c ** 2))

    cd = np.clip(np.sum(wi * h, axis=1), 0.0, 1.0)
    ct = np.sqrt(np.clip(1.0 - (1.0 - cd ** 2) / eta ** 2, 0.0, 1.0))
    f_r = 0.5 * (((cd - eta * ct) / (cd + eta * ct)) ** 2 + ((eta * cd - ct) / (eta * cd + ct)) ** 2)
    f = f_r * d * g1(ci) * g1(co) / (4.0 * np.clip(ci, 1e-9, 1.0) * np.clip(co, 1e-9, 1.0))
    f[(ci <= 0) | (co <= 0)] = 0.0
    return f.astype(np.float32)


@pytest.fixture(scope="module")
def mi():
    return fm.load_mitsuba("scalar_rgb")


@pytest.fixture(scope="module")
def ggx_basis():
    return BRDFBasis(_ggx_table(ALPHA, ETA_LOBE)[:, None], ("ggx_test",))


def _model(mesh, basis, eta):
    n = 4
    return SkinModel(mesh=mesh, albedo=np.full((n, n, 3), RD, np.float32), translucency=np.ones((n, n, 3), np.float32),
                     normal=np.zeros((n, n, 3), np.float32), coeffs=np.ones((n, n, 1), np.float32), basis=basis, eta=eta)


def _camera(eye, target, size, fov_deg):
    r, t = look_at(np.asarray(eye, float), np.asarray(target, float))
    f = size / 2 / np.tan(np.radians(fov_deg / 2))
    return Camera(K=[[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], R=r, t=t, width=size, height=size)


def _compare(mesh, cam, light, tmp_path, *, lambertian, basis):
    model = _model(mesh, basis, 1.0 if lambertian else 1.3)
    opts = RenderOptions(subsurface="brdf" if lambertian else "none", surface=not lambertian, spp=16,
                         surface_fresnel=False, interpolation="trilinear")
    ren = Renderer(model, opts)
    ours = ren.render(cam, [light])
    ply = write_scene_ply(tmp_path / "mesh.ply", mesh, ren.caster.vertex_normals)
    bsdf = ({"type": "diffuse", "reflectance": {"type": "rgb", "value": RD}} if lambertian else
            {"type": "roughconductor", "distribution": "ggx", "alpha": ALPHA, "eta": ETA_LOBE, "k": 0.0})
    ref = fm.render_mitsuba(fm.scene_dict(ply, cam, [light], bsdf, spp=64))
    lit = (ours.coverage == 1.0) & (ref.max(axis=2) > 1e-3 * ref.max())
    assert lit.sum() > 500
    a, b = ours.radiance[lit].astype(np.float64), ref[lit].astype(np.float64)
    return np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b ** 2))


@pytest.mark.parametrize("lambertian", [True, False], ids=["lambertian", "ggx"])
def test_sphere_matches_mitsuba(mi, ggx_basis, tmp_path, lambertian):
    s = trimesh.creation.icosphere(subdivisions=5, radius=50.0)
    mesh = TriMesh(s.vertices, s.faces, uvs=np.full((len(s.vertices), 2), 0.5))
    cam = _camera([0, 0, 300], [0, 0, 0], 128, 30)
    light = Light(position=[200, 150, 250], intensity=[1e5, 1e5, 1e5])
    rel = _compare(mesh, cam, light, tmp_path, lambertian=lambertian, basis=ggx_basis)
    print(f"relative RMSE vs Mitsuba: {rel:.4%}")
    assert rel <= 0.02, rel


@pytest.fixture(scope="module")
def face_mesh():
    from faceskin.synth.face import procedural_face

    mesh, landmarks = procedural_face(resolution_mm=2.0, seed=0, max_faces=20000)
    return mesh, landmarks


@pytest.mark.parametrize("lambertian", [True, False], ids=["lambertian", "ggx"])
def test_procedural_face_matches_mitsuba(mi, ggx_basis, face_mesh, tmp_path, lambertian):
    # a light from the upper right: the nose casts a shadow on the cheek in both renderers
    mesh, lm = face_mesh
    target = lm.nose_tip - np.array([0.0, 0.0, 60.0])
    cam = _camera(target + np.array([80.0, 40.0, 600.0]), target, 128, 26)
    light = Light(position=target + np.array([400.0, 250.0, 500.0]), intensity=[4e5, 4e5, 4e5])
    rel = _compare(mesh, cam, light, tmp_path, lambertian=lambertian, basis=ggx_basis)
    print(f"relative RMSE vs Mitsuba: {rel:.4%}")
    assert rel <= 0.02, rel
