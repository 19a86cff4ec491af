"""SkinModel: parameter list, map sampling (glTF uv convention), surface / diffuse terms, validation."""

import math

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model import halfdiff as hd
from faceskin.model.brdf import BRDFBasis
from faceskin.model.fresnel import fresnel_reflectance, fresnel_transmittance
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel, local_frame

S = 8


@pytest.fixture(scope="module")
def basis():
    """Two basis BRDFs: Lambertian (1/pi) and a lobe in theta_h (both isotropic)."""
    th, _, _ = hd.merl_bin_centers()
    lobe = np.exp(-((th / 0.3) ** 2)) * 5.0
    return BRDFBasis(np.stack([np.full(hd.N_SAMPLES, 1 / np.pi), lobe], 1).astype(np.float32), ("lambert", "lobe"))


def _model(basis, **over):
    rng = np.random.default_rng(0)
    v, u = np.meshgrid((np.arange(S) + 0.5) / S, (np.arange(S) + 0.5) / S, indexing="ij")
    albedo = np.stack([0.2 + 0.5 * u, 0.1 + 0.3 * v, np.full_like(u, 0.4)], -1).astype(np.float32)
    normal = rng.normal(size=(S, S, 3)) * 0.2 + [0, 0, 1]
    normal /= np.linalg.norm(normal, axis=2, keepdims=True)
    kw = dict(
        mesh=TriMesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]]), np.array([[0, 1, 2]]),
                     uvs=np.array([[0, 1], [1, 1], [0, 0.0]])),
        albedo=albedo,
        translucency=np.full((S, S, 3), [1.8, 1.0, 0.65], dtype=np.float32),
        normal=normal.astype(np.float32),
        coeffs=rng.uniform(0, 1, (S, S, 2)).astype(np.float32),
        basis=basis,
    )
    kw.update(over)
    return SkinModel(**kw)


def test_parameters_list(basis):
    m = _model(basis)
    params = m.parameters()
    names = [p.name for p in params]
    assert names == ["albedo", "translucency", "normal", "coeffs", "eta"]
    for p in params:
        value = getattr(m, p.attribute)
        if p.kind == "map":
            assert value.shape[2] == len(p.channels), p.name
        else:
            assert np.ndim(value) == 0 and p.channels == ()
        assert p.range[0] < p.range[1]
    coeffs = params[3]
    assert coeffs.channels == basis.names and coeffs.fittable and coeffs.editable
    assert not params[2].editable and params[2].fittable  # normals are measured, not edited
    assert params[1].units == "mm"


def test_sample_maps_gltf_convention(basis):
    m = _model(basis)
    rng = np.random.default_rng(1)
    rows, cols = rng.integers(0, S, 50), rng.integers(0, S, 50)
    uv = np.stack([(cols + 0.5) / S, (rows + 0.5) / S], 1)  # texel centres
    s = m.sample_maps(uv)
    np.testing.assert_allclose(s.albedo, m.albedo[rows, cols], rtol=1e-6)
    np.testing.assert_allclose(s.coeffs, m.coeffs[rows, cols], rtol=1e-6)
    np.testing.assert_allclose(s.translucency, m.translucency[rows, cols], rtol=1e-6)
    # uv (0, 0) is the top-left texel, v grows downwards (row 0 at the top)
    corner = m.sample_maps([[0.0, 0.0], [1.0, 1.0], [0.99, 0.01]])
    np.testing.assert_allclose(corner.coeffs, m.coeffs[[0, S - 1, 0], [0, S - 1, S - 1]], rtol=1e-6)
    # the albedo map is affine in (u, v): bilinear sampling reproduces it between the texel centres
    uv = rng.uniform(0.5 / S, 1 - 0.5 / S, (200, 2))
    s = m.sample_maps(uv)
    np.testing.assert_allclose(s.albedo[:, 0], 0.2 + 0.5 * uv[:, 0], rtol=1e-6)
    np.testing.assert_allclose(s.albedo[:, 1], 0.1 + 0.3 * uv[:, 1], rtol=1e-6)
    # halfway between four texels: their mean
    r, c = 2, 5
    mid = m.sample_maps([[(c + 1) / S, (r + 1) / S]])
    np.testing.assert_allclose(mid.coeffs[0], m.coeffs[r:r + 2, c:c + 2].mean(axis=(0, 1)), rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(s.normal, axis=1), 1, atol=1e-12)
    with pytest.raises(InputError, match="uv"):
        m.sample_maps([[np.nan, 0.5]])
    with pytest.raises(InputError, match="shape"):
        m.sample_maps(np.zeros((4, 3)))


def test_local_frame_orthonormal_right_handed():
    rng = np.random.default_rng(2)
    n = rng.normal(size=(5000, 3))
    n[:10] = [[0, 0, -1], [0, 0, 1], [1, 0, 0], [0, 1e-9, -1], [0, 0, -1 + 1e-12]] * 2
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t, s, nn = local_frame(n)
    for a, b in ((t, s), (t, nn), (s, nn)):
        np.testing.assert_allclose(np.sum(a * b, 1), 0, atol=1e-9)
    for a in (t, s):
        np.testing.assert_allclose(np.linalg.norm(a, axis=1), 1, atol=1e-9)
    np.testing.assert_allclose(np.cross(t, s), nn, atol=1e-9)


def _rotation_to_z(n):
    """Rodrigues rotation taking unit n to +z (an independent local frame)."""
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(n, z)
    c = n @ z
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1 + c)


def test_surface_term_against_an_independent_frame(basis):
    m = _model(basis)
    rng = np.random.default_rng(3)
    n_pts = 400
    uv = rng.uniform(0, 1, (n_pts, 2))
    normals = m.sample_maps(uv).normal
    coeffs = m.sample_maps(uv).coeffs.astype(np.float64)
    # directions around each normal, most above its horizon
    wi = rng.normal(size=(n_pts, 3)) + 1.5 * normals
    wo = rng.normal(size=(n_pts, 3)) + 1.5 * normals
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    got = m.surface_term(uv, wi, wo)
    want = np.zeros(n_pts)
    for p in range(n_pts):
        R = _rotation_to_z(normals[p])
        li, lo = R @ wi[p], R @ wo[p]
        if li[2] <= 0 or lo[2] <= 0:
            continue
        fs = basis.evaluate(coeffs[p], li[None], lo[None])[0]
        want[p] = fresnel_reflectance(li[2], 1.3) * fs
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-12)
    assert (got == 0).any() and (got > 0).sum() > n_pts // 2
    # Lambertian part alone: Fr(eta, cos_i) c0 / pi, with the geometric normal given explicitly
    lam = _model(basis, coeffs=np.broadcast_to(np.array([0.7, 0.0], np.float32), (S, S, 2)).copy())
    up = np.broadcast_to([0.0, 0.0, 1.0], (n_pts, 3))
    cos_i = wi[:, 2]
    res = lam.surface_term(uv, wi, wo, normal=up, interpolation="trilinear")
    expect = np.where((cos_i > 0) & (wo[:, 2] > 0), fresnel_reflectance(cos_i, 1.3) * 0.7 / np.pi, 0)
    np.testing.assert_allclose(res, expect, rtol=1e-6, atol=1e-15)


def test_diffuse_brdf_term(basis):
    m = _model(basis, eta=1.4)
    rng = np.random.default_rng(4)
    uv = rng.uniform(0, 1, (300, 2))
    n = np.broadcast_to([0.0, 0.0, 1.0], (300, 3))
    wi = rng.normal(size=(300, 3))
    wo = rng.normal(size=(300, 3))
    got = m.diffuse_brdf_term(uv, wi, wo, normal=n)
    wi /= np.linalg.norm(wi, axis=1, keepdims=True)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    ft = fresnel_transmittance(wi[:, 2], 1.4) * fresnel_transmittance(wo[:, 2], 1.4)
    ft[(wi[:, 2] <= 0) | (wo[:, 2] <= 0)] = 0
    rd = m.sample_maps(uv).albedo
    np.testing.assert_allclose(got, ft[:, None] * rd / math.pi, rtol=1e-12)
    assert got.shape == (300, 3) and (got[(wi[:, 2] <= 0)] == 0).all()


def test_cube_root_model_matches_linear_for_a_single_brdf(basis):
    one = np.zeros((S, S, 2), np.float32)
    one[..., 1] = 1.0
    lin = _model(basis, coeffs=one)
    cube = _model(basis.to_space("cube-root"), coeffs=one)
    assert cube.fit_space == "cube-root"
    rng = np.random.default_rng(5)
    uv = rng.uniform(0, 1, (100, 2))
    wi = np.array([0.3, 0.1, 0.95])
    wo = np.array([-0.2, 0.0, 0.98])
    np.testing.assert_allclose(cube.surface_term(uv, wi, wo), lin.surface_term(uv, wi, wo), rtol=2e-6)


@pytest.mark.parametrize(
    "field, value, match",
    [
        ("albedo", "nan", "NaN"),
        ("albedo", "one", r"\[0, 1\)"),
        ("translucency", "zero", "> 0"),
        ("normal", "long", "unit"),
        ("coeffs", "negative", "non-negative"),
        ("coeffs", "channels", "channels"),
        ("albedo", "size", "albedo"),
        ("normal", "nonsquare", "square"),
        ("eta", 0.9, "eta"),
        ("mesh", "no_uvs", "uvs"),
    ],
)
def test_validate_rejects(basis, field, value, match):
    good = _model(basis)
    good.validate()
    m = _model(basis)
    arr = getattr(m, field)
    if value == "nan":
        arr[1, 2, 0] = np.nan
    elif value == "one":
        arr[0, 0, 1] = 1.0
    elif value == "zero":
        arr[3, 3, 2] = 0.0
    elif value == "long":
        arr[2, 2] *= 1.5
    elif value == "negative":
        arr[4, 1, 1] = -1e-3
    elif value == "channels":
        m.coeffs = np.zeros((S, S, 3), np.float32)
    elif value == "size":
        m.normal = np.broadcast_to(np.array([0, 0, 1], np.float32), (S * 2, S * 2, 3)).copy()
    elif value == "nonsquare":
        m.normal = np.broadcast_to(np.array([0, 0, 1], np.float32), (S, S + 1, 3)).copy()
    elif value == "no_uvs":
        m.mesh = TriMesh(m.mesh.vertices, m.mesh.faces)
    else:
        setattr(m, field, value)
    with pytest.raises(InputError, match=match):
        m.validate()
