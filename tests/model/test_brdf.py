"""Tabulated BRDF bases: lookups (nearest / trilinear), evaluation in both spaces, disk filter, albedo."""


import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model import brdf
from faceskin.model import halfdiff as hd
from faceskin.model.brdf import BRDFBasis

N = hd.N_SAMPLES
I, J, K = hd.bins_from_merl_index(np.arange(N))  # bin indices of every table row


def _hemisphere(rng, n, z_min=0.0):
    v = rng.normal(size=(n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    v[:, 2] = np.abs(v[:, 2])
    return v[v[:, 2] > z_min]


@pytest.fixture(scope="module")
def tables():
    """Three synthetic tables: affine in the bin coordinates, periodic in phi_d, and a positive mix."""
    affine = 1.0 + 0.01 * (I + 0.5) + 0.02 * (J + 0.5) + 0.003 * (K + 0.5)
    periodic = 2.0 + np.cos(2 * np.pi * (K + 0.5) / 180) + 0.1 * np.sin(4 * np.pi * (K + 0.5) / 180)
    mix = 0.5 + np.exp(-((I - 20.0) / 15) ** 2) * (1 + 0.5 * np.cos(np.pi * J / 90))
    return np.ascontiguousarray(np.stack([affine, periodic, mix], axis=1).astype(np.float32))


@pytest.fixture(scope="module")
def basis(tables):
    return BRDFBasis(tables, ("affine", "periodic", "mix"))


def test_nearest_is_the_merl_index_gather(basis, tables):
    rng = np.random.default_rng(0)
    wi, wo = _hemisphere(rng, 50000), _hemisphere(rng, 50000)
    n = min(len(wi), len(wo))
    wi, wo = wi[:n], wo[:n]
    got = basis.gather(wi, wo, interpolation="nearest")
    np.testing.assert_array_equal(got, tables[hd.merl_index(wi, wo)])
    # threads give the same bytes
    np.testing.assert_array_equal(basis.gather(wi, wo, workers=1), basis.gather(wi, wo, workers=2))


def test_trilinear_exact_at_bin_centres(basis, tables):
    rng = np.random.default_rng(1)
    rows = rng.choice(N, 20000, replace=False)
    th, td, pd = (a[rows] for a in hd.merl_bin_centers())
    # any phi_h: the tables are isotropic
    wi, wo = hd.directions_from_halfdiff(th, rng.uniform(-np.pi, np.pi, rows.size), td, pd)
    got = basis.gather(wi, wo, interpolation="trilinear")
    np.testing.assert_allclose(got, tables[rows], rtol=2e-6)


def test_trilinear_reproduces_affine_functions_of_bin_coordinates(basis):
    rng = np.random.default_rng(2)
    th = rng.uniform(0, 0.5 * np.pi, 40000)
    td = rng.uniform(0, 0.5 * np.pi, 40000)
    pd = rng.uniform(-np.pi, np.pi, 40000)
    ch, cd, cp = hd.merl_bins_from_halfdiff(th, td, pd)
    keep = (ch > 0.5) & (ch < 89.5) & (cd > 0.5) & (cd < 89.5) & (cp > 0.5) & (cp < 179.5)
    wi, wo = hd.directions_from_halfdiff(th[keep], 0.3, td[keep], pd[keep])
    got = basis.gather(wi, wo, interpolation="trilinear")[:, 0]
    want = 1.0 + 0.01 * ch[keep] + 0.02 * cd[keep] + 0.003 * cp[keep]
    np.testing.assert_allclose(got, want, rtol=1e-6)
    # the nearest lookup is off by up to half a bin in each coordinate
    near = basis.gather(wi, wo, interpolation="nearest")[:, 0]
    assert np.abs(near - want).max() > 1e-3


def test_trilinear_clamps_theta_edges():
    rng = np.random.default_rng(3)
    # theta_h below the first centre (c_h < 0.5) and theta_d above the last (c_d > 89.5)
    th = (rng.uniform(0, 0.5, 2000) / 90) ** 2 * (np.pi / 2)
    td = (89.5 + rng.uniform(0, 0.5, 2000)) / 90 * (np.pi / 2)
    pd = (rng.integers(0, 180, 2000) + 0.5) / 180 * np.pi  # phi_d at bin centres
    t = np.zeros(N, dtype=np.float32)
    t[:] = (1 + I + 100 * J + 1e4 * K).astype(np.float32)  # distinct values
    b = BRDFBasis(t, ("t",))
    wi, wo = hd.directions_from_halfdiff(th, 0.0, td, pd)
    got = b.gather(wi, wo, interpolation="trilinear")[:, 0]
    k = np.floor(pd / np.pi * 180).astype(int)
    np.testing.assert_allclose(got, t[hd.merl_index_from_bins(0, 89, k)], rtol=1e-6)


def test_phi_d_wraps_periodically(basis, tables):
    """Across phi_d = 0 = pi the lookup blends bins 179 and 0 (reciprocity), and swapping wi, wo is exact."""
    rng = np.random.default_rng(4)
    n = 5000
    i = rng.integers(1, 89, n)
    j = rng.integers(1, 89, n)
    f = rng.uniform(0, 1, n)  # position between the centres of bins 179 and 0
    cp = (179.5 + f) % 180.0
    th, td, pd = hd.halfdiff_from_merl_bins(i + 0.5, j + 0.5, cp)
    wi, wo = hd.directions_from_halfdiff(th, 0.0, td, pd)
    got = basis.gather(wi, wo, interpolation="trilinear")[:, 1]
    v179 = tables[hd.merl_index_from_bins(i, j, 179), 1]
    v0 = tables[hd.merl_index_from_bins(i, j, 0), 1]
    np.testing.assert_allclose(got, (1 - f) * v179 + f * v0, rtol=1e-5)
    # reciprocity of the lookup: (wi, wo) and (wo, wi) agree everywhere
    wi, wo = _hemisphere(rng, 20000), _hemisphere(rng, 20000)
    m = min(len(wi), len(wo))
    a = basis.gather(wi[:m], wo[:m], interpolation="trilinear")
    b = basis.gather(wo[:m], wi[:m], interpolation="trilinear")
    np.testing.assert_allclose(a, b, rtol=1e-5)


def test_evaluate_linear_and_cube_root(tables):
    rng = np.random.default_rng(5)
    lin = BRDFBasis.from_linear(tables, ("a", "b", "c"), "linear")
    cube = BRDFBasis.from_linear(tables, ("a", "b", "c"), "cube-root")
    assert cube.space == "cube-root"
    np.testing.assert_allclose(cube.tables ** 3, tables, rtol=1e-5)
    wi, wo = _hemisphere(rng, 30000), _hemisphere(rng, 30000)
    m = min(len(wi), len(wo))
    wi, wo = wi[:m], wo[:m]
    # one basis BRDF with c = 1: both spaces give the same fs (nearest: the same table value; trilinear
    # interpolates the stored b^(1/3) in the cube-root space, so it agrees exactly at bin centres and to
    # second order in between)
    for k in range(3):
        e = np.eye(3)[k]
        np.testing.assert_allclose(cube.evaluate(e, wi, wo), lin.evaluate(e, wi, wo), rtol=2e-6)
        np.testing.assert_allclose(cube.evaluate(e, wi, wo, interpolation="trilinear"),
                                   lin.evaluate(e, wi, wo, interpolation="trilinear"), rtol=1e-2)
    rows = rng.choice(N, 5000, replace=False)
    wi_c, wo_c = hd.directions_from_halfdiff(*(a[rows] for a in hd.merl_bin_centers()[:1]), 0.7,
                                             *(a[rows] for a in hd.merl_bin_centers()[1:]))
    np.testing.assert_allclose(cube.evaluate([0, 0, 1], wi_c, wo_c, interpolation="trilinear"),
                               tables[rows, 2], rtol=1e-5)
    for interp in brdf.INTERPOLATIONS:
        # the combination formulas, against the gathered stored values
        c = rng.uniform(0, 1, (m, 3))
        g_lin = lin.gather(wi, wo, interpolation=interp).astype(np.float64)
        g_cube = cube.gather(wi, wo, interpolation=interp).astype(np.float64)
        np.testing.assert_allclose(lin.evaluate(c, wi, wo, interpolation=interp), np.sum(c * g_lin, 1), rtol=1e-6)
        np.testing.assert_allclose(cube.evaluate(c, wi, wo, interpolation=interp),
                                   np.sum(c * g_cube, 1) ** 3, rtol=1e-6)
        c1 = np.array([0.2, 0.0, 1.5])
        np.testing.assert_allclose(cube.evaluate(c1, wi, wo, interpolation=interp), (g_cube @ c1) ** 3, rtol=1e-6)
    # the spaces convert into each other
    back = cube.to_space("linear")
    np.testing.assert_allclose(back.tables, tables, rtol=1e-5)
    assert lin.to_space("linear") is lin


def test_subset_and_construction_errors(basis, tables):
    s = basis.subset(["mix", 0])
    assert s.names == ("mix", "affine")
    np.testing.assert_array_equal(s.tables, tables[:, [2, 0]])
    with pytest.raises(InputError, match="no basis BRDF named"):
        basis.subset(["nope"])
    with pytest.raises(InputError, match="out of range"):
        basis.subset([3])
    with pytest.raises(InputError, match="names"):
        BRDFBasis(tables, ("a", "b"))
    with pytest.raises(InputError, match="unique"):
        BRDFBasis(tables, ("a", "a", "b"))
    with pytest.raises(InputError, match="space"):
        BRDFBasis(tables, ("a", "b", "c"), "log")
    with pytest.raises(InputError, match="shape"):
        BRDFBasis(np.zeros((100, 2), np.float32), ("a", "b"))
    neg = tables[:, :1].copy()
    neg[10] = -1
    with pytest.raises(InputError, match="negative"):
        BRDFBasis.from_linear(neg, ("n",))
    nan = tables[:, :1].copy()
    nan[10] = np.nan
    with pytest.raises(InputError, match="NaN"):
        BRDFBasis(nan, ("n",)).validate()


def test_evaluate_input_errors(basis):
    wi = np.array([[0.0, 0.0, 1.0]] * 4)
    with pytest.raises(InputError, match="non-negative"):
        basis.evaluate([1.0, -0.1, 0.0], wi, wi)
    with pytest.raises(InputError, match="coeffs must have shape"):
        basis.evaluate([1.0, 0.0], wi, wi)
    with pytest.raises(InputError, match="NaN"):
        basis.evaluate([1.0, np.nan, 0.0], wi, wi)
    with pytest.raises(InputError, match="interpolation"):
        basis.evaluate([1.0, 0.0, 0.0], wi, wi, interpolation="cubic")
    with pytest.raises(InputError, match="shape"):
        basis.gather(wi[:, :2], wi)
    bad = wi.copy()
    bad[1, 0] = np.inf
    with pytest.raises(InputError, match="NaN or Inf"):
        basis.gather(bad, wi)


def test_scalar_bin_pairs_match_the_array_form():
    rows = np.random.default_rng(6).choice(N, 3000, replace=False)
    wi, wo = hd.merl_bin_directions(0.0)
    got = np.array([hd.merl_bin_pair_one(int(b)) for b in rows])
    np.testing.assert_allclose(got[:, :3], wi[rows], atol=1e-12)
    np.testing.assert_allclose(got[:, 3:], wo[rows], atol=1e-12)


def test_hemisphere_quadrature():
    d, w = brdf.hemisphere_quadrature(16)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1, atol=1e-12)
    np.testing.assert_allclose(w.sum(), 2 * np.pi, rtol=1e-12)
    np.testing.assert_allclose(w @ d[:, 2], np.pi, rtol=1e-12)  # ∫ cos dω
    np.testing.assert_allclose(w @ d[:, 2] ** 4, 2 * np.pi / 5, rtol=1e-12)


def test_directional_albedo_of_lambertian_tables():
    rho = np.array([0.3, 0.9])
    t = np.broadcast_to((rho / np.pi).astype(np.float32), (N, 2))
    theta = np.deg2rad([0, 30, 60, 80, 89])
    for quad in ("halfvector", "direction"):
        a = brdf.directional_albedo(t, theta, n=64, quadrature=quad)
        np.testing.assert_allclose(a, np.broadcast_to(rho, a.shape), rtol=1e-6)
    lin = BRDFBasis(t, ("a", "b"))
    a_cube = brdf.directional_albedo(lin.to_space("cube-root"), 0.5, n=32)
    np.testing.assert_allclose(a_cube, rho, rtol=1e-5)


def test_disk_filter_constant_and_zero():
    t = np.full(N, 0.25, dtype=np.float32)
    assert brdf.disk_filter(t, 0.0) is t
    out = brdf.disk_filter(t, 0.05, n_samples=4)
    assert out.shape == t.shape and out.dtype == np.float32
    np.testing.assert_allclose(out, 0.25, rtol=1e-6)
    with pytest.raises(InputError, match="solid_angle"):
        brdf.disk_filter(t, -1.0)
    with pytest.raises(InputError, match="solid_angle"):
        brdf.disk_filter(t, 7.0)


def test_disk_filter_widens_a_lobe_and_conserves_its_integral():
    """A narrow lobe around the mirror direction, filtered by a 6-degree disk (PAPER.md §4).

    For fixed wo the lobe in wi is a spherical Gaussian of width ~2 sigma_h; the
    uniform disk of half-angle a adds a^2/2 to its mean squared angular
    distance from the mirror direction and keeps its integral.
    """
    th, _, _ = hd.merl_bin_centers()
    sigma_h = np.deg2rad(2.0)
    t = np.exp(-((th / sigma_h) ** 2)).astype(np.float32)
    half_angle = np.deg2rad(6.0)
    omega = 2 * np.pi * (1 - np.cos(half_angle))
    basis = BRDFBasis(t, ("lobe",))
    filt = brdf.disk_filter(basis, omega, n_samples=48)
    assert filt.metadata["disk_filter_sr"] == [omega]
    # integrate over wi on a fine polar grid around the mirror direction of wo (theta_o = 35 deg)
    theta_o = np.deg2rad(35.0)
    wo = np.array([np.sin(theta_o), 0.0, np.cos(theta_o)])
    mirror = np.array([-wo[0], 0.0, wo[2]])
    e1 = np.cross(mirror, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(mirror, e1)
    x, wx = np.polynomial.legendre.leggauss(160)
    rho = 0.5 * (x + 1) * np.deg2rad(25.0)  # angular distance from the mirror direction
    w_rho = 0.5 * wx * np.deg2rad(25.0)
    phi = (np.arange(180) + 0.5) * (2 * np.pi / 180)
    R, P = np.meshgrid(rho, phi, indexing="ij")
    wi = (np.cos(R)[..., None] * mirror + np.sin(R)[..., None] * (np.cos(P)[..., None] * e1 + np.sin(P)[..., None] * e2))
    wi = wi.reshape(-1, 3)
    dw = (np.sin(R) * w_rho[:, None] * (2 * np.pi / 180)).ravel()
    moments = {}
    for name, b in (("raw", basis), ("filtered", filt)):
        f = b.evaluate([1.0], wi, np.broadcast_to(wo, wi.shape), interpolation="trilinear")
        total = dw @ f
        moments[name] = (total, (dw * R.ravel() ** 2) @ f / total, f.max())
    (i0, m0, p0), (i1, m1, p1) = moments["raw"], moments["filtered"]
    # measured with 48 samples: integral ratio 1.0027, peak ratio 0.34, variance gain 1.012 x a^2/2
    assert abs(i1 / i0 - 1) < 0.01  # integral conserved
    assert p1 < 0.5 * p0  # the peak drops
    np.testing.assert_allclose(m1 - m0, half_angle ** 2 / 2, rtol=0.05)  # the variance grows by the disk's


def test_gather_rows_kernel_matches_evaluate(basis):
    """The scalar kernel other numba code calls (the renderer) agrees with BRDFBasis.evaluate."""
    rng = np.random.default_rng(8)
    wi, wo = _hemisphere(rng, 300), _hemisphere(rng, 300)
    m = min(len(wi), len(wo))
    c = np.array([0.3, 1.2, 0.5])
    idx, wgt = np.empty(8, dtype=np.int64), np.empty(8)
    for trilinear, interp in ((False, "nearest"), (True, "trilinear")):
        want = basis.evaluate(c, wi[:m], wo[:m], interpolation=interp)
        got = [brdf.gather_rows(basis.tables, c, *wi[p], *wo[p], trilinear, idx, wgt) for p in range(m)]
        np.testing.assert_allclose(got, want, rtol=1e-12)
