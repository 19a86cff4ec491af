"""Physics of the renderer: slab identities, the dipole profile through a pinhole, the surface term."""

import numpy as np
import pytest
import trimesh

from faceskin.model.brdf import BRDFBasis
from faceskin.model.calibration import Camera, Light
from faceskin.model.dipole import coefficients_from_rd_translucency, radial_profile
from faceskin.model.fresnel import fresnel_reflectance, fresnel_transmittance
from faceskin.model.halfdiff import merl_index
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel
from faceskin.render.lights import DirectionalSamples
from faceskin.render.renderer import Renderer, RenderOptions, shading_frames
from faceskin.rig.dome import look_at

RD = np.array([0.55, 0.35, 0.25])
TR = np.array([1.8, 1.0, 0.65])  # mm, skin-like


def _grid(n, half, z=0.0, uv_box=(0.0, 0.0, 1.0, 1.0), flip=False):
    """A flat square grid mesh facing +z (or -z) with uvs in uv_box."""
    x = np.linspace(-half, half, n)
    xx, yy = np.meshgrid(x, x)
    v = np.stack([xx.ravel(), yy.ravel(), np.full(xx.size, z)], 1)
    u0, v0, u1, v1 = uv_box
    uv = np.stack([u0 + (xx.ravel() + half) / (2 * half) * (u1 - u0), v0 + (half - yy.ravel()) / (2 * half) * (v1 - v0)], 1)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, :-1].ravel(), i[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    if flip:
        f = f[:, ::-1]
    return v, f, uv


def _model(mesh, size, *, basis=None, coeffs=None, eta=1.3, subsurface="dipole", weighting="paper"):
    basis = basis or BRDFBasis(np.zeros((1458000, 1), np.float32), ("zero",))
    coeffs = np.ones((size, size, basis.n_basis), np.float32) if coeffs is None else coeffs
    return SkinModel(mesh=mesh, albedo=np.broadcast_to(RD, (size, size, 3)).astype(np.float32),
                     translucency=np.broadcast_to(TR, (size, size, 3)).astype(np.float32),
                     normal=np.zeros((size, size, 3), np.float32), coeffs=coeffs, basis=basis, eta=eta,
                     subsurface=subsurface, weighting=weighting)


def _down_camera(height, size, fov_deg, target=(0.0, 0.0, 0.0)):
    eye = np.array([target[0], target[1], height])
    r, t = look_at(eye, np.asarray(target, float), up=(0.0, 1.0, 0.0) if False else (0.0, 1.0, 0.001))
    f = size / 2 / np.tan(np.radians(fov_deg / 2))
    return Camera(K=[[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], R=r, t=t, width=size, height=size)


@pytest.mark.parametrize("mode", ["hierarchical", "texture"])
def test_uniformly_lit_slab_gives_rd_e_over_pi(mode):
    # L = Ft(wo) * (1/pi) * Rd * Ft(wi) * E for uniform irradiance E (ARCHITECTURE.md "The model")
    v, f, uv = _grid(121, 60.0)
    model = _model(TriMesh(v, f, uv), 256)
    ren = Renderer(model, RenderOptions(subsurface=mode, surface=False, irradiance_size=256))
    cam = _down_camera(400.0, 32, 6.0)
    sun = DirectionalSamples(np.array([[0.0, 0.0, 1.0]]), np.array([[2.0, 2.0, 2.0]]))
    view = ren.view(cam)
    res = ren.shade(view, [sun])
    cos_o = view.wo[:, 2]
    expect = fresnel_transmittance(cos_o, 1.3)[:, None] * fresnel_transmittance(1.0, 1.3) * RD * 2.0 / np.pi
    got = res.subsurface.reshape(-1, 3)[view.pixel]
    np.testing.assert_allclose(got, expect, rtol=0.01)
    # the BRDF approximation is the same identity, exactly
    np.testing.assert_allclose(res.brdf.reshape(-1, 3)[view.pixel], expect, rtol=1e-6)


@pytest.mark.parametrize(("subsurface", "weighting", "sun_deg"),
                         [("pbd", "paper", 0.0), ("dipole", "normalized", 0.0), ("pbd", "normalized", 0.0),
                          ("transport", "angular", 0.0), ("transport", "angular", 70.0), ("pbd", "angular", 60.0),
                          ("dipole", "angular", 50.0)])
def test_every_subsurface_option_conserves_the_slab_identity(subsurface, weighting, sun_deg):
    """Uniform light on a slab: ``L = W(wi, wo) Rd E_perp cos_i`` whatever the profile (its total is Rd).

    ``W`` of :func:`faceskin.model.bssrdf.directional_weight`: ``c = 1`` for
    the paper's weighting, ``1 - F_dr,ext`` for the normalised one, and the
    angular one's incidence gain and exit shape at the slab's reduced albedo
    per channel. Texture-space diffusion, as the virtual dome renders (the
    hierarchical integrator for the dipole). The BRDF approximation is the same identity, exactly, except that the angular
    weighting's gain is its hemispherical mean there.
    """
    from faceskin.model import angular
    from faceskin.model.bssrdf import directional_weight, get

    v, f, uv = _grid(121, 60.0)
    model = _model(TriMesh(v, f, uv), 256, subsurface=subsurface, weighting=weighting)
    mode = "hierarchical" if subsurface == "dipole" else "texture"  # the hierarchy evaluates the dipole only
    ren = Renderer(model, RenderOptions(subsurface=mode, surface=False, irradiance_size=256))
    cam = _down_camera(400.0, 32, 6.0)
    th = np.radians(sun_deg)
    sun = DirectionalSamples(np.array([[np.sin(th), 0.0, np.cos(th)]]), np.array([[2.0, 2.0, 2.0]]))
    view = ren.view(cam)
    res = ren.shade(view, [sun])
    cos_o = view.wo[:, 2]
    alpha = get(subsurface).reduced_albedo_from_rd(RD) if weighting == "angular" else None
    w = directional_weight(np.cos(th), cos_o[:, None], 1.3, weighting, alpha_prime=alpha)
    expect = w * RD * 2.0 * np.cos(th)
    np.testing.assert_allclose(res.subsurface.reshape(-1, 3)[view.pixel], expect, rtol=0.01)
    if weighting == "angular":
        expect = expect * angular.mean_incidence_gain(alpha) / angular.incidence_gain(alpha, np.cos(th))
    np.testing.assert_allclose(res.brdf.reshape(-1, 3)[view.pixel], expect, rtol=1e-6)


def test_hierarchical_integrator_refuses_a_profile_it_cannot_evaluate():
    from faceskin.errors import InputError

    v, f, uv = _grid(11, 10.0)
    with pytest.raises(InputError, match="dipole only"):
        Renderer(_model(TriMesh(v, f, uv), 16, subsurface="pbd"), RenderOptions(subsurface="hierarchical"))


def test_pinhole_spot_on_a_slab_gives_the_dipole_profile():
    # a screen with a 0.12 mm hole 20 mm above the slab lets a vertical beam through: the subsurface
    # exitance is the dipole profile of the beam, (1/pi) sum_j P_j Rd(|x - x_j|) over the lit spot's
    # surfels (P_j their transmitted power). The superposition matters near the spot: the profile's
    # curvature makes a point-source reading 3.5 % off at r = 1.3 mm for a 0.12 mm spot.
    vs, fs, uvs = _grid(161, 20.0, uv_box=(0.0, 0.0, 0.5, 1.0))
    hole = 0.12
    vb, fb, uvb = _grid(201, 20.0, z=20.0, uv_box=(0.5, 0.0, 1.0, 1.0), flip=True)
    centers = vb[fb].mean(axis=1)
    fb = fb[np.hypot(centers[:, 0], centers[:, 1]) > hole]
    v = np.concatenate([vs, vb])
    f = np.concatenate([fs, fb + len(vs)])
    uv = np.concatenate([uvs, uvb])
    model = _model(TriMesh(v, f, uv), 64)
    ren = Renderer(model, RenderOptions(subsurface="hierarchical", surface=False, irradiance_size=1024, eps=0.05))
    beam = DirectionalSamples(np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 1.0, 1.0]]))
    e_t = ren.transmitted_irradiance([beam])
    s = ren.irradiance_points()["surfels"]
    on_slab = s.position[:, 2] < 1.0
    w = e_t[on_slab, 0] * s.area[on_slab]
    power = (e_t[on_slab] * s.area[on_slab, None]).sum(axis=0)
    assert power[0] > 0
    spot = (s.position[on_slab] * w[:, None]).sum(axis=0) / w.sum()  # the beam's centroid on the slab
    cam = _down_camera(10.0, 64, 110.0)
    view = ren.view(cam)
    m = ren.subsurface_exitance([view], [beam])[0]
    r = np.hypot(view.position[:, 0] - spot[0], view.position[:, 1] - spot[1])
    sel = (r > 1.0) & (r < 10.0) & (view.position[:, 2] < 1.0)
    ssp, sa = coefficients_from_rd_translucency(RD, TR)
    lit = on_slab & (e_t[:, 0] > 0)
    assert 1 <= lit.sum() <= 50
    p_j = e_t[lit] * s.area[lit, None]
    d = np.linalg.norm(view.position[sel][:, None, :] - s.position[lit][None], axis=2)  # (M, J)
    expect = np.einsum("mjc,jc->mc", radial_profile(d[..., None], ssp, sa), p_j) / np.pi
    point_source = radial_profile(r[sel, None], ssp, sa) * power / np.pi
    assert np.max(np.abs(point_source / expect - 1)) < 0.05  # the spot is nearly a point
    rel = np.abs(m[sel] - expect) / expect
    assert sel.sum() > 200
    worst = np.unravel_index(np.argmax(rel), rel.shape)
    assert np.max(rel) < 0.02, (np.max(rel), r[sel][worst[0]], worst[1], spot)


def test_surface_term_on_a_sphere_matches_the_table():
    rng = np.random.default_rng(0)
    table = rng.uniform(0.0, 2.0, (1458000, 1)).astype(np.float32)  # any non-negative table
    s = trimesh.creation.icosphere(subdivisions=4, radius=40.0)
    mesh = TriMesh(s.vertices, s.faces, uvs=np.full((len(s.vertices), 2), 0.5))
    basis = BRDFBasis(table, ("noise",))
    model = _model(mesh, 4, basis=basis, coeffs=np.full((4, 4, 1), 0.7, np.float32))
    ren = Renderer(model, RenderOptions(subsurface="none", interpolation="nearest"))
    r, t = look_at(np.array([0.0, 0.0, 200.0]), np.zeros(3))
    cam = Camera(K=[[150, 0, 32], [0, 150, 32], [0, 0, 1]], R=r, t=t, width=64, height=64)
    light = Light(position=[120.0, 80.0, 150.0], intensity=[5e4, 4e4, 3e4])
    view = ren.view(cam)
    res = ren.shade(view, [light])
    d = light.position - view.position
    dist = np.linalg.norm(d, axis=1)
    wi = d / dist[:, None]
    n = view.normal
    cos_i = np.einsum("ij,ij->i", n, wi)
    lit = (cos_i > 0.05) & (np.einsum("ij,ij->i", view.gnormal, wi) > 0.05)
    frame = shading_frames(n)
    idx = merl_index(np.einsum("nij,nj->ni", frame, wi)[lit], np.einsum("nij,nj->ni", frame, view.wo)[lit])
    fs = 0.7 * table[idx, 0].astype(np.float64)
    expect = (fresnel_reflectance(cos_i[lit], 1.3) * fs * cos_i[lit] / dist[lit] ** 2)[:, None] * light.intensity
    got = res.surface.reshape(-1, 3)[view.pixel[lit]]
    np.testing.assert_allclose(got, expect, rtol=1e-5)
