"""Tests of texture-space diffusion (stretch map, blur; the fit: test_sum_of_gaussians.py).

References: faceskin.model.dipole (profile, total Rd), scipy quadrature,
analytic Gaussian moments and conformal factors, and the hierarchical
integrator of faceskin.render.subsurface on the texel surfels.
"""

import numpy as np
import pytest
from scipy import integrate as sint
from scipy import ndimage

from faceskin.errors import GeometryError, InputError
from faceskin.geometry.surfels import surfels_from_texture
from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.model import dipole
from faceskin.model.fresnel import fresnel_transmittance
from faceskin.model.mesh import TriMesh
from faceskin.render import diffusion as df
from faceskin.render import subsurface as ss
from faceskin.render import sum_of_gaussians as sog

RD_SKIN = np.array([0.55, 0.35, 0.25])
TR_SKIN = 1.0 / np.array([0.5572, 0.9751, 1.5494])  # Weyrich et al. 2006 Table 2, cheek


# ----------------------------------------------------------------------------
# meshes
# ----------------------------------------------------------------------------
def grid_faces(n):
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def plane_mesh(width, height, n):
    """Rectangle in z = 0, uv = its own coordinates scaled to [0, 1] (v down = -y)."""
    x, y = np.meshgrid(np.linspace(-width / 2, width / 2, n + 1), np.linspace(-height / 2, height / 2, n + 1))
    verts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    uvs = np.column_stack([(x.ravel() + width / 2) / width, (height / 2 - y.ravel()) / height])
    return TriMesh(verts, grid_faces(n), uvs, name="plane")


CAP_R = 30.0
CAP_THETA_MAX = np.radians(70.0)
CAP_FILL = 0.95


def cap_plane_extent():
    """Half-width (mm, stereographic plane) that uv [0, 1] spans."""
    return 2.0 * CAP_R * np.tan(CAP_THETA_MAX / 2.0) / CAP_FILL


def cap_mesh(n):
    """Spherical cap around +z with a stereographic (conformal) uv map."""
    half = cap_plane_extent()
    x, y = np.meshgrid(np.linspace(-half, half, n + 1), np.linspace(-half, half, n + 1))
    xp, yp = x.ravel(), y.ravel()
    rho = np.hypot(xp, yp)
    th = 2.0 * np.arctan(rho / (2.0 * CAP_R))
    ph = np.arctan2(yp, xp)
    verts = CAP_R * np.column_stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    uvs = np.column_stack([0.5 + xp / (2 * half), 0.5 - yp / (2 * half)])
    faces = grid_faces(n)
    faces = faces[np.all(rho[faces] <= half * CAP_FILL * (1 + 1e-9), axis=1)]
    used = np.unique(faces)
    remap = np.full(len(verts), -1)
    remap[used] = np.arange(used.size)
    return TriMesh(verts[used], remap[faces], uvs[used], name="cap")


def cap_texels(size):
    """Exact sphere position, normal, conformal factor and area of every texel centre."""
    half = cap_plane_extent()
    j, i = np.meshgrid(np.arange(size), np.arange(size))
    xp = ((j + 0.5) / size - 0.5) * 2 * half
    yp = (0.5 - (i + 0.5) / size) * 2 * half
    rho = np.hypot(xp, yp)
    th = 2.0 * np.arctan(rho / (2.0 * CAP_R))
    ph = np.arctan2(yp, xp)
    nrm = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=-1)
    conformal = np.cos(th / 2.0) ** 2  # stereographic: sphere mm per plane mm
    texel_plane = 2 * half / size
    return CAP_R * nrm, nrm, conformal * texel_plane, (conformal * texel_plane) ** 2, th


def irradiance(pos, nrm, light, vis, intensity=1e4):
    d = light - pos
    dist = np.linalg.norm(d, axis=-1)
    cos = np.sum(d * nrm, axis=-1) / dist
    e = fresnel_transmittance(cos) * np.clip(cos, 0.0, None) * intensity / dist**2 * vis
    return e[..., None] * np.ones(3)


# ----------------------------------------------------------------------------
# stretch map
# ----------------------------------------------------------------------------
def test_stretch_map_of_a_plane():
    size = 64
    stretch, covered = df.stretch_map(plane_mesh(100.0, 50.0, 10), size)
    assert covered.all()
    np.testing.assert_allclose(stretch[..., 0], 100.0 / size, rtol=1e-12)
    np.testing.assert_allclose(stretch[..., 1], 50.0 / size, rtol=1e-12)


def test_stretch_map_of_a_stereographic_cap():
    size = 128
    stretch, covered = df.stretch_map(cap_mesh(96), size)
    _, _, mm_per_texel, _, th = cap_texels(size)
    inside = th < CAP_THETA_MAX - np.radians(3.0)
    assert covered[inside].all()
    assert not covered[th > CAP_THETA_MAX + np.radians(3.0)].any()
    for axis in (0, 1):  # conformal: the same along u and v, cos^2(theta/2) x the plane's texel
        np.testing.assert_allclose(stretch[inside, axis], mm_per_texel[inside], rtol=0.02)


def test_stretch_map_uses_the_texel_surfels_triangles():
    """One uv rasteriser: the stretch of a texel is that of the triangle its texel surfel lies on."""
    size = 64
    mesh = cap_mesh(96)
    stretch, covered = df.stretch_map(mesh, size)
    surfels, texels = surfels_from_texture(mesh, size)
    expect = np.zeros((size, size), bool)
    expect[texels[:, 0], texels[:, 1]] = True
    np.testing.assert_array_equal(covered, expect)
    face, _, _ = rasterize_uv(mesh, size)
    np.testing.assert_array_equal(face[texels[:, 0], texels[:, 1]], surfels.face)
    dp = mesh.vertices[mesh.faces[surfels.face]]
    du = (mesh.uvs[mesh.faces[surfels.face]] * size)
    e_p = np.stack([dp[:, 1] - dp[:, 0], dp[:, 2] - dp[:, 0]], -1)
    e_t = np.stack([du[:, 1] - du[:, 0], du[:, 2] - du[:, 0]], -1)
    jac = e_p @ np.linalg.inv(e_t)
    np.testing.assert_allclose(stretch[texels[:, 0], texels[:, 1]], np.linalg.norm(jac, axis=1), rtol=1e-10)


# ----------------------------------------------------------------------------
# the blur
# ----------------------------------------------------------------------------
def test_constant_irradiance_stays_constant_up_to_the_chart_edge():
    size = 48
    j, i = np.meshgrid(np.arange(size), np.arange(size))
    r2 = (i - 20.3) ** 2 + (j - 26.1) ** 2
    coverage = (r2 < 18.0**2).astype(float)  # a disk-shaped chart, zeros around it
    coverage[(r2 >= 17.0**2) & (r2 < 18.0**2)] = 0.5  # partially covered rim texels
    rng = np.random.default_rng(0)
    mm = rng.uniform(0.3, 0.6, (size, size, 2))  # spatially varying stretch
    w = np.broadcast_to(sog.fit_sum_of_gaussians(RD_SKIN, TR_SKIN).weights, (size, size, 3, 10))
    e = np.full((size, size, 3), 3.0)
    m = df.diffuse_texture(e, w, mm, coverage)
    on = coverage > 0
    np.testing.assert_allclose(m[on], np.broadcast_to(RD_SKIN * 3.0 / np.pi, (on.sum(), 3)), rtol=1e-12)
    assert np.all(m[~on] == 0.0)


def test_blur_variance_in_mm_and_increments():
    """A delta through one Gaussian of variance 4 mm^2: second moments 4 mm^2 along u and v."""
    size = 129  # the v pass reaches 2 x 32 texels from the delta: no tap leaves the image
    e = np.zeros((size, size, 3))
    e[64, 64] = 1.0
    cov = np.ones((size, size))
    w = np.ones((size, size, 3, 1))
    mm = np.stack([np.full((size, size), 0.5), np.full((size, size), 0.25)], axis=-1)
    m = df.diffuse_texture(e, w, mm, cov, variances_mm2=[4.0]) * np.pi
    d_u = (np.arange(size) - 64) * 0.5  # mm along columns
    d_v = (np.arange(size) - 64) * 0.25  # mm along rows
    tot = m[..., 0].sum()
    assert tot == pytest.approx(1.0, rel=1e-9)  # energy (kernel inside the image)
    var_u = np.sum(m[..., 0].sum(0) * d_u**2) / tot
    var_v = np.sum(m[..., 0].sum(1) * d_v**2) / tot
    assert var_u == pytest.approx(4.0, rel=0.01)
    assert var_v == pytest.approx(4.0, rel=0.01)
    # incremental blurs: weight on the second of (1, 4) mm^2 equals a single 4 mm^2 blur
    w2 = np.zeros((size, size, 3, 2))
    w2[..., 1] = 1.0
    m2 = df.diffuse_texture(e, w2, mm, cov, variances_mm2=[1.0, 4.0]) * np.pi
    np.testing.assert_allclose(m2, m, atol=2e-3 * m.max())


def test_grid_variance_is_left_out_of_the_blurs():
    """``grid_variance_texels2 = g``: a delta through Gaussians of 1 and 4 mm^2 at 0.5 mm texels (4 and 16
    texels^2) comes out with 4 - g and 16 - g texels^2 (the grid's own variance added back by its lookup),
    energy kept; a Gaussian narrower than the grid comes out as a delta."""
    size = 129
    e = np.zeros((size, size, 3))
    e[64, 64] = 1.0
    cov = np.ones((size, size))
    mm = np.full((size, size), 0.5)
    d = np.arange(size) - 64.0  # texels
    for k, v_texels in ((0, 4.0), (1, 16.0)):
        w = np.zeros((size, size, 3, 2))
        w[..., k] = 1.0
        td = df.TextureDiffusion(w, mm, cov, variances_mm2=[1.0, 4.0], grid_variance_texels2=1.5)
        m = td(e)[..., 0] * np.pi
        assert m.sum() == pytest.approx(1.0, rel=1e-9)
        assert np.sum(m.sum(0) * d**2) == pytest.approx(v_texels - 1.5, rel=0.01)
        assert np.sum(m.sum(1) * d**2) == pytest.approx(v_texels - 1.5, rel=0.01)
    w = np.ones((size, size, 3, 1))
    m = df.TextureDiffusion(w, mm, cov, variances_mm2=[0.25], grid_variance_texels2=1.5)(e)[..., 0] * np.pi
    assert m[64, 64] == pytest.approx(1.0)


def test_energy_conservation_of_a_point_source():
    size = 200
    e = np.zeros((size, size, 3))
    e[100, 97] = [5.0, 4.0, 3.0]
    w = np.broadcast_to(sog.fit_sum_of_gaussians(RD_SKIN, TR_SKIN).weights, (size, size, 3, 10))
    m = df.diffuse_texture(e, w, np.full((size, size), 0.5), np.ones((size, size)))
    # sum M pi dA = sum_k w_k E dA = Rd E dA (100 mm image: 8 sigma of the widest Gaussian)
    np.testing.assert_allclose(m.sum((0, 1)) * np.pi, RD_SKIN * e[100, 97], rtol=1e-9)


def test_half_and_half_albedo_uses_each_texels_weights():
    size = 64
    stretch, covered = df.stretch_map(plane_mesh(40.0, 40.0, 8), size)
    rd = np.empty((size, size, 3))
    rd[:, : size // 2] = [0.6, 0.45, 0.3]
    rd[:, size // 2:] = [0.2, 0.15, 0.1]
    tr = np.broadcast_to(TR_SKIN, (size, size, 3))
    e = np.full((size, size, 3), 2.0)
    m = df.diffuse_texture_from_maps(e, rd, tr, stretch, covered)
    np.testing.assert_allclose(m, rd * 2.0 / np.pi, rtol=1e-12)
    # under a spot, each half equals the result of its own uniform material
    j, i = np.meshgrid(np.arange(size), np.arange(size))
    spot = np.exp(-((i - 30) ** 2 + (j - 33) ** 2) / 50.0)[..., None] * np.ones(3)
    m = df.diffuse_texture_from_maps(spot, rd, tr, stretch, covered)
    for sl in (np.s_[:, : size // 2], np.s_[:, size // 2:]):
        uniform = np.broadcast_to(rd[sl][0, 0], (size, size, 3))
        alone = df.diffuse_texture_from_maps(spot, uniform, tr, stretch, covered)
        np.testing.assert_allclose(m[sl], alone[sl], rtol=1e-12)


# ----------------------------------------------------------------------------
# fast path vs hierarchical (the figures in the module docstring)
# ----------------------------------------------------------------------------
def compare_errors(m_fast, m_hier, interior):
    f, h = m_fast[interior], m_hier[interior]
    rms = np.sqrt(np.mean((f - h) ** 2) / np.mean(h**2))
    ok = h > 0.1 * m_hier.reshape(-1, 3).max(axis=0)
    return rms, np.max(np.abs(f - h)[ok] / h[ok])


def test_fast_path_vs_hierarchical_plane_with_shadow_edge():
    size, length = 128, 64.0
    stretch, covered = df.stretch_map(plane_mesh(length, length, 16), size)
    j, i = np.meshgrid(np.arange(size), np.arange(size))
    pos = np.stack([(j + 0.5) / size * length - length / 2, length / 2 - (i + 0.5) / size * length,
                    np.zeros((size, size))], axis=-1)
    nrm = np.broadcast_to([0.0, 0.0, 1.0], pos.shape)
    e = irradiance(pos, nrm, np.array([0.0, 0.0, 30.0]), (pos[..., 0] < 8.0).astype(float))
    m_fast = df.diffuse_texture_from_maps(e, np.broadcast_to(RD_SKIN, e.shape), np.broadcast_to(TR_SKIN, e.shape),
                                          stretch, covered)
    s, a = dipole.coefficients_from_rd_translucency(RD_SKIN, TR_SKIN)
    p, ev = pos.reshape(-1, 3), e.reshape(-1, 3)
    tree = ss.build_tree(p, np.full(len(p), (length / size) ** 2), ev)
    m_hier = ss.integrate(tree, p, s, a, eps=0.02).reshape(e.shape)
    interior = np.all(np.abs(pos[..., :2]) < 22.0, axis=-1)
    rms, mx = compare_errors(m_fast, m_hier, interior)
    assert rms < 0.004 and mx < 0.075, (rms, mx)  # reported: 0.28 %, 7.0 %


def test_fast_path_vs_hierarchical_curved_cap():
    size = 128
    stretch, covered = df.stretch_map(cap_mesh(96), size)
    pos, nrm, _, area, th = cap_texels(size)
    light = 100.0 * np.array([np.sin(np.radians(40.0)), 0.0, np.cos(np.radians(40.0))])
    e = irradiance(pos, nrm, light, 1.0)
    e[~covered] = 0.0
    m_fast = df.diffuse_texture_from_maps(e, np.broadcast_to(RD_SKIN, e.shape), np.broadcast_to(TR_SKIN, e.shape),
                                          stretch, covered)
    s, a = dipole.coefficients_from_rd_translucency(RD_SKIN, TR_SKIN)
    tree = ss.build_tree(pos[covered], area[covered], e[covered])
    m_hier = np.zeros_like(e)
    m_hier[covered] = ss.integrate(tree, pos[covered], s, a, eps=0.02)
    interior = covered & (th < np.radians(50.0))
    rms, mx = compare_errors(m_fast, m_hier, interior)
    assert rms < 0.004 and mx < 0.01, (rms, mx)  # reported: 0.20 %, 0.5 %


# ----------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------
def test_bad_input_raises_typed_errors():
    mesh = plane_mesh(10.0, 10.0, 2)
    with pytest.raises(GeometryError, match="no uvs"):
        df.stretch_map(TriMesh(mesh.vertices, mesh.faces, None, name="bare"), 16)
    with pytest.raises(InputError, match="size"):
        df.stretch_map(mesh, 0)
    e = np.ones((8, 8, 3))
    w = np.ones((8, 8, 3, 10))
    cov = np.ones((8, 8))
    with pytest.raises(InputError, match=r"weights_tex must have shape \(8, 8, 3, 10\)"):
        df.diffuse_texture(e, w[..., :3], 0.5 * cov, cov)
    with pytest.raises(InputError, match="irradiance_tex must be >= 0"):
        df.diffuse_texture(-e, w, 0.5 * cov, cov)
    with pytest.raises(InputError, match="coverage is zero"):
        df.diffuse_texture(e, w, 0.5 * cov, 0 * cov)
    with pytest.raises(InputError, match="mm_per_texel on covered texels must be > 0"):
        df.diffuse_texture(e, w, 0 * cov, cov)


def _blur_rows_reference(src, sigma, truncate):
    """The straightforward blur (weights by recurrence per output texel, bounds tested per tap)."""
    import math

    h, w, n_ch = src.shape
    out = np.empty_like(src)
    for i in range(h):
        for j in range(w):
            s = sigma[i, j]
            radius = int(math.ceil(truncate * s)) if s > 0.0 else 0
            acc = src[i, j].copy()
            total = 1.0
            if radius > 0:
                inv2s2 = 0.5 / (s * s)
                g, q, step = 1.0, math.exp(-inv2s2), math.exp(-2.0 * inv2s2)
                for d in range(1, radius + 1):
                    g *= q
                    q *= step
                    if j - d >= 0:
                        acc += g * src[i, j - d]
                    if j + d < w:
                        acc += g * src[i, j + d]
                    total += 2.0 * g
            out[i, j] = acc / total
    return out


def _diffuse_reference(e, wt, mpt, cov, v, truncate=4.0):
    """diffuse_texture's algorithm as plain loops: incremental separable blurs, normalised convolution."""
    import math

    h, w = cov.shape
    if not np.all(cov > 0.0):  # uncovered texels take their nearest covered texel's stretch
        _, (ii, jj) = ndimage.distance_transform_edt(cov <= 0.0, return_indices=True)
        mpt = mpt[ii, jj]
    state = np.concatenate([e * cov[..., None], cov[..., None]], axis=-1)
    acc = np.zeros((h, w, 3))
    prev = 0.0
    for k in range(v.size):
        sd = math.sqrt(v[k] - prev)
        prev = v[k]
        tmp = _blur_rows_reference(state, sd * (1.0 / mpt[..., 0]), truncate)
        state = _blur_rows_reference(tmp.transpose(1, 0, 2), sd * (1.0 / mpt[..., 1]).T, truncate).transpose(1, 0, 2)
        ok = state[..., 3] > 1e-300
        acc[ok] += wt[..., k][ok] * state[..., :3][ok] / state[..., 3][ok][:, None]
    acc /= np.pi
    acc[cov <= 0.0] = 0.0
    return acc


def test_diffusion_kernels_equal_the_plain_loops_bit_for_bit():
    """The prepared, transposing kernels reproduce the straightforward loops' arithmetic exactly."""
    rng = np.random.default_rng(4)
    h, w = 23, 31
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    cov = (((i - 11.0) ** 2 + (j - 14.0) ** 2) < 10.0 ** 2).astype(float)
    mpt = rng.uniform(0.2, 0.7, (h, w, 2))
    wt = rng.uniform(0.0, 0.1, (h, w, 3, 10))
    e = rng.uniform(0.0, 2.0, (h, w, 3))
    v = sog.DEFAULT_VARIANCES_MM2
    ref = _diffuse_reference(e, wt, mpt, cov, v)
    td = df.TextureDiffusion(wt, mpt, cov, coarse_sigma_texels=None)  # every blur on the texture
    got = td(e)
    assert got.tobytes() == ref.tobytes()
    np.testing.assert_allclose(td(2.0 * e), 2.0 * got, rtol=1e-13)  # the prepared object serves many calls
    assert df.diffuse_texture(e, wt, mpt, cov, coarse_sigma_texels=None).tobytes() == got.tobytes()
    assert df.diffuse_texture(e, wt, mpt, cov).tobytes() == df.TextureDiffusion(wt, mpt, cov)(e).tobytes()
    with pytest.raises(InputError):
        td(np.ones((h, w + 1, 3)))
    with pytest.raises(InputError):
        td(-np.ones((h, w, 3)))


def test_coarse_grids_agree_with_the_full_resolution_blurs():
    """The wide Gaussians on 2x / 4x coarser grids (the default) against every blur on the texture.

    A face-like texture (256^2 at 0.25-0.31 mm per texel, varying smoothly,
    a disk chart) lit by a noisy irradiance with a hard shadow edge.
    Measured: the default puts the last two of the ten blurs on levels 1 and
    2; relative RMS 2.1e-6, relative error (texels above 1 % of the peak)
    1.2e-4 at the 99th percentile, 5.5e-4 at most; energy 1.9e-7.
    """
    rng = np.random.default_rng(7)
    size = 256
    j, i = np.meshgrid(np.arange(size), np.arange(size))
    cov = (((i - 128.0) ** 2 + (j - 124.0) ** 2) < 120.0 ** 2).astype(float)
    mpt = np.stack([0.25 + 0.06 * j / size, 0.31 - 0.05 * i / size], axis=-1)
    rd = np.broadcast_to([0.6, 0.45, 0.3], (size, size, 3))
    tr = np.broadcast_to([3.0, 1.2, 0.6], (size, size, 3))  # a translucent red: wide blurs matter
    wt = sog.sog_weights(rd, tr)
    e = rng.uniform(0.5, 1.5, (size, size, 3)) * (j < 150)[..., None]  # a hard shadow edge
    fast = df.TextureDiffusion(wt, mpt, cov)
    exact = df.TextureDiffusion(wt, mpt, cov, coarse_sigma_texels=None)
    assert fast.levels[-2:] == [1, 2] and max(fast.levels[:-2]) == 0 and max(exact.levels) == 0
    m, ref = fast(e)[cov > 0], exact(e)[cov > 0]
    big = ref > 0.01 * ref.max(axis=0)
    rel = np.abs(m - ref)[big] / ref[big]
    assert np.linalg.norm(m - ref) / np.linalg.norm(ref) < 5e-6
    assert np.percentile(rel, 99) < 2.5e-4
    assert rel.max() < 1.2e-3
    np.testing.assert_allclose(m.sum(0), ref.sum(0), rtol=5e-7)  # energy
