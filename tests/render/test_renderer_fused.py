"""The fused direct-lighting render against the View path and against an independent numpy + Embree evaluation."""

import numpy as np
import pytest

from faceskin.geometry.raycast import RayCaster
from faceskin.model.brdf import BRDFBasis
from faceskin.model.calibration import Camera, Light
from faceskin.model.fresnel import fresnel_transmittance
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel
from faceskin.model.texture import sample_bilinear
from faceskin.render.lights import DirectionalSamples
from faceskin.render.renderer import SHADOW_EPSILON_MM, SHADOW_OFFSET_MM, Renderer, RenderOptions
from faceskin.rig.dome import look_at


@pytest.fixture(scope="module")
def face_model():
    """The procedural face with textured albedo and a perturbed normal map (both looked up per sample)."""
    from faceskin.synth.face import procedural_face

    mesh, lm = procedural_face(resolution_mm=2.0, seed=0, max_faces=20000)
    size = 64
    rng = np.random.default_rng(0)
    albedo = np.clip(0.4 + 0.2 * rng.standard_normal((size, size, 3)), 0.05, 0.95).astype(np.float32)
    normal = np.zeros((size, size, 3), np.float32)  # empty map: smooth normals, except a tilted patch
    normal[: size // 2, : size // 2] = [0.1, 0.2, 1.0]
    basis = BRDFBasis(rng.uniform(0.0, 1.0, (1458000, 1)).astype(np.float32), ("noise",))
    model = SkinModel(mesh=mesh, albedo=albedo, translucency=np.ones((size, size, 3), np.float32), normal=normal,
                      coeffs=np.full((size, size, 1), 0.3, np.float32), basis=basis, eta=1.3)
    return model, lm


def _camera(eye, target, size, fov_deg):
    r, t = look_at(np.asarray(eye, float), np.asarray(target, float))
    f = size / 2 / np.tan(np.radians(fov_deg / 2))
    return Camera(K=[[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], R=r, t=t, width=size, height=size)


def _scene(lm, size=96):
    target = lm.nose_tip - np.array([0.0, 0.0, 50.0])
    cam = _camera(target + np.array([70.0, 30.0, 500.0]), target, size, 28)
    key = Light(position=target + np.array([350.0, 220.0, 450.0]), intensity=[3e5, 2.5e5, 2e5])
    return cam, key, target


@pytest.mark.parametrize("mode,surface,spp", [("brdf", False, 4), ("none", True, 1), ("brdf", True, 4)])
def test_fused_render_equals_view_and_shade(face_model, mode, surface, spp):
    model, lm = face_model
    cam, key, _ = _scene(lm)
    sun = DirectionalSamples(np.array([[-0.3, 0.5, 0.8]]), np.array([[1.5, 1.4, 1.3]]))
    ren = Renderer(model, RenderOptions(subsurface=mode, surface=surface, spp=spp, interpolation="nearest"))
    fused = ren.render(cam, [key, sun])
    ref = ren.shade(ren.view(cam), [key, sun])
    for name in ("radiance", "surface", "subsurface", "brdf", "coverage"):
        np.testing.assert_array_equal(getattr(fused, name), getattr(ref, name), err_msg=name)
    assert fused.brdf.max() > 0 and (fused.coverage > 0).mean() > 0.2
    if surface:
        assert fused.surface.max() > 0


def test_many_light_samples(face_model):
    model, lm = face_model
    cam, key, _ = _scene(lm, size=48)
    lights = [Light(position=key.position + np.array([20.0 * k, 0.0, 0.0]), intensity=key.intensity / 6)
              for k in range(6)]
    ren = Renderer(model, RenderOptions(subsurface="brdf", surface=False, spp=1))
    got = ren.render(cam, lights)
    ref = ren.shade(ren.view(cam), lights)
    np.testing.assert_array_equal(got.radiance, ref.radiance)


def test_brdf_term_equals_an_independent_evaluation(face_model):
    """Per pixel, from RayCaster.trace / occluded and numpy: Ft(wo) Ft(wi) Rd / pi * I cos_i / d^2, shadowed.

    Without mip-mapping (the maps' bilinear lookups, as here; the mip chains: tests/render/test_mipmap.py).
    """
    model, lm = face_model
    cam, key, _ = _scene(lm, size=64)
    ren = Renderer(model, RenderOptions(subsurface="brdf", surface=False, spp=1, mipmap=False))
    got = ren.render(cam, [key])
    rc = RayCaster(model.mesh)
    o, d = cam.pixel_rays()
    hits = rc.trace(o, d)
    ok = hits.hit
    p, uv, wo = hits.position[ok], hits.uv[ok], -d[ok]
    gn = hits.geometric_normal[ok]
    gn = np.where((np.einsum("ij,ij->i", gn, wo) < 0)[:, None], -gn, gn)
    nm = sample_bilinear(model.normal, uv)
    length = np.linalg.norm(nm, axis=1, keepdims=True)
    nm = nm / np.where(length > 0, length, 1.0)
    bad = (np.einsum("ij,ij->i", nm, gn) <= 0)
    n = np.where(bad[:, None], hits.normal[ok], nm)
    to_l = key.position - p
    dist = np.linalg.norm(to_l, axis=1)
    wi = to_l / dist[:, None]
    cos_i = np.einsum("ij,ij->i", n, wi)
    lit = (cos_i > 0) & (np.einsum("ij,ij->i", gn, wi) > 0)
    lit &= ~rc.occluded(p + SHADOW_OFFSET_MM * gn, wi, dist, epsilon_mm=SHADOW_EPSILON_MM)
    cos_o = np.clip(np.einsum("ij,ij->i", n, wo), 0, 1)
    rd = np.clip(sample_bilinear(model.albedo, uv), 0, 0.999)
    e = key.intensity[None] * (np.where(lit, cos_i, 0.0) / dist ** 2)[:, None]
    expect = fresnel_transmittance(cos_o, 1.3)[:, None] * fresnel_transmittance(np.clip(cos_i, 0, 1), 1.3)[:, None] \
        * rd / np.pi * e
    image = np.zeros((cam.height * cam.width, 3))
    image[ok] = expect
    image = image.reshape(cam.height, cam.width, 3)
    assert (got.coverage == ok.reshape(cam.height, cam.width)).mean() > 0.999
    both = (got.coverage == 1) & ok.reshape(cam.height, cam.width)
    assert 0.1 < np.mean(image[both, 0] == 0) < 0.9  # shadowed and lit pixels
    close = np.isclose(got.brdf[both], image[both], rtol=1e-5, atol=1e-7).all(axis=1)
    assert close.mean() > 0.998, close.mean()  # a rasterised edge sample may pick the neighbouring triangle


def test_shadow_of_a_blocker_on_a_plane():
    """A square blocker 20 mm above a plane under a distant light from straight above: its exact shadow."""
    def quad(half, z, flip=False):
        v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
        f = np.array([[0, 1, 2], [0, 2, 3]])
        return v, f[:, ::-1] if flip else f

    vp, fp = quad(40.0, 0.0)
    vb, fb = quad(10.0, 20.0)
    mesh = TriMesh(np.concatenate([vp, vb]), np.concatenate([fp, fb + 4]),
                   uvs=np.full((8, 2), 0.5))
    model = SkinModel(mesh=mesh, albedo=np.full((4, 4, 3), 0.5, np.float32),
                      translucency=np.ones((4, 4, 3), np.float32), normal=np.zeros((4, 4, 3), np.float32),
                      coeffs=np.ones((4, 4, 1), np.float32),
                      basis=BRDFBasis(np.zeros((1458000, 1), np.float32), ("z",)), eta=1.3)
    r, t = look_at(np.array([0.0, -300.0, 300.0]), np.zeros(3))  # oblique: sees the plane under the blocker
    cam = Camera(K=[[300, 0, 40], [0, 300, 40], [0, 0, 1]], R=r, t=t, width=80, height=80)
    sun = DirectionalSamples(np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 1.0, 1.0]]))
    ren = Renderer(model, RenderOptions(subsurface="brdf", surface=False, spp=1))
    view = ren.view(cam)
    res = ren.render(cam, [sun])
    value = res.brdf.reshape(-1, 3)[view.pixel, 0]
    on_plane = view.position[:, 2] < 1.0
    x, y = view.position[:, 0], view.position[:, 1]
    umbra = on_plane & (np.abs(x) < 9.9) & (np.abs(y) < 9.9)
    clear = on_plane & ((np.abs(x) > 10.1) | (np.abs(y) > 10.1))
    assert umbra.sum() > 20 and clear.sum() > 200
    assert (value[umbra] == 0).all()
    assert (value[clear] > 0).all()
    expected_clear = fresnel_transmittance(view.wo[clear, 2], 1.3) * fresnel_transmittance(1.0, 1.3) * 0.5 / np.pi
    np.testing.assert_allclose(value[clear], expected_clear, rtol=1e-5)


@pytest.mark.parametrize("mode,spp", [("texture", 1), ("texture", 4), ("hierarchical", 1), ("brdf", 1)])
def test_shade_radiance_equals_shade_views(face_model, mode, spp):
    """The dome's radiance-only path (fused subsurface lookup and splat) changes no byte of the radiance."""
    model, lm = face_model
    cam, key, target = _scene(lm, size=64)
    cam2 = _camera(target + np.array([-120.0, 10.0, 480.0]), target, 64, 30)
    ren = Renderer(model, RenderOptions(subsurface=mode, spp=spp, interpolation="trilinear"))
    views = [ren.view(cam), ren.view(cam2)]
    ref = [r.radiance for r in ren.shade_views(views, [key])]
    got = ren.shade_radiance(views, [key])
    for a, b in zip(got, ref):
        assert a.dtype == np.float32 and a.shape == (64, 64, 3)
        assert a.tobytes() == b.tobytes()
    assert ref[0].max() > 0
