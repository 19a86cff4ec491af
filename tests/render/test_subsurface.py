"""Tests of the hierarchical dipole integrator and its numba kernels.

References used: faceskin.model.dipole (the profile and its closed-form total),
scipy quadrature (disk integrals, a Gaussian spot convolved with the
profile), the brute-force sum (the hierarchy's error), physics identities
(a uniformly lit plane gives Rd_total E / pi).
"""

import json

import numpy as np
import pytest
from scipy import integrate as sint
from scipy import special

from faceskin.errors import FaceskinError, InputError
from faceskin.model import dipole
from faceskin.model.fresnel import A, fresnel_transmittance
from faceskin.model import dipole_kernels as dk
from faceskin.render import subsurface as ss

# skin-like: Weyrich et al. 2006 Table 2 cheek means (1/sigma_tr) and plausible Rd
RD_SKIN = np.array([0.55, 0.35, 0.25])
TR_SKIN = 1.0 / np.array([0.5572, 0.9751, 1.5494])


def grid_slab(h, half_mm, z=0.0):
    n = int(round(half_mm / h))
    g = np.arange(-n, n + 1) * h
    x, y = np.meshgrid(g, g)
    pts = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])
    return pts, np.full(len(pts), h * h)


def fibonacci_sphere(n, radius):
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0**0.5) * i
    nrm = np.column_stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)])
    return radius * nrm, nrm, np.full(n, 4.0 * np.pi * radius * radius / n)


def point_light_irradiance(pts, nrm, light, vis, intensity=1e4):
    d = light - pts
    dist = np.linalg.norm(d, axis=1)
    cos = np.sum(d * nrm, axis=1) / dist
    e = fresnel_transmittance(cos) * np.clip(cos, 0.0, None) * intensity / dist**2 * vis
    return e[:, None] * np.ones(3)


# ----------------------------------------------------------------------------
# kernels
# ----------------------------------------------------------------------------
def materials(refdata):
    mats = json.loads((refdata / "dipole_reference.json").read_text())["materials_mm_inv"]
    out = []
    for name, m in mats.items():
        s, a = np.array(m["sigma_s_prime"]), np.array(m["sigma_a"])
        out.append((name, s, a))
    return out


def test_profile_kernel_matches_model_radial_profile(refdata):
    r = np.concatenate([[0.0], np.geomspace(1e-4, 60.0, 200)])
    for eta in (1.3, 1.5):
        for _name, s, a in materials(refdata):
            k = dk.constants_from_coefficients(s, a, float(A(eta)))
            kk = np.ascontiguousarray(np.broadcast_to(k, (r.size, 3, 4)))
            out = np.empty((r.size, 3))
            dk.profile_array(r, kk, out)
            ref = dipole.radial_profile(r[:, None], s, a, eta)
            np.testing.assert_allclose(out, ref, rtol=1e-12, atol=0.0)


def test_profile_derivatives_match_finite_differences(refdata):
    """d Rd / d(r^2) and d^2 Rd / d(r^2)^2 of the kernel against central differences of the model."""
    for _name, s, a in materials(refdata):
        k = dk.constants_from_coefficients(s, a, float(A(1.3)))
        for c in range(3):
            zr = k[c, dk.I_ZR]
            for r2 in (0.0 + 0.3 * zr * zr, 0.04, 1.0, 9.0, 60.0):
                f, f_s, f_ss = dk.profile_r2_derivatives(r2, *k[c])
                assert f == pytest.approx(float(dipole.radial_profile(np.sqrt(r2), s[c], a[c])), rel=1e-12)
                h = 1e-3 * (r2 + zr * zr)  # the scale of variation in r^2

                def prof(x, c=c):
                    return float(dipole.radial_profile(np.sqrt(x), s[c], a[c]))

                def d1(h, r2=r2, prof=prof):
                    return (prof(r2 + h) - prof(r2 - h)) / (2 * h)

                def d2(h, r2=r2, prof=prof):
                    return (prof(r2 + h) - 2 * prof(r2) + prof(r2 - h)) / (h * h)

                # Richardson-extrapolated central differences, O(h^4)
                assert f_s == pytest.approx((4 * d1(h / 2) - d1(h)) / 3, rel=1e-8)
                assert f_ss == pytest.approx((4 * d2(h / 2) - d2(h)) / 3, rel=1e-5)


def test_disk_integral_closed_form(refdata):
    """∫_0^R Rd 2 pi r dr: against scipy quad of the model profile; R -> inf gives Eq. 5."""
    for _name, s, a in materials(refdata):
        k = dk.constants_from_coefficients(s, a, float(A(1.3)))
        for c in range(3):
            kc = k[c]
            for radius in (1e-3, 0.05, 0.3, 1.0, 4.0, 20.0):
                got = dk.disk_integral(radius, *kc)
                ref = sint.quad(
                    lambda r, c=c: dipole.radial_profile(r, s[c], a[c]) * 2.0 * np.pi * r,
                    0.0, radius, limit=400, epsabs=0.0, epsrel=1e-13,
                    points=[min(radius, 1.0 / (s[c] + a[c]))],
                )[0]
                assert got == pytest.approx(ref, rel=1e-9)
            total = dk.disk_integral(1e9, *kc)
            ap = s[c] / (s[c] + a[c])
            # with sigma_a = 0 (Spectralon) the tail is ~ 1/r^3: 1 - Rd(R) ~ zr / R
            rel = 1e-12 if a[c] > 0 else 1e-8
            assert total == pytest.approx(float(dipole.total_diffuse_reflectance(ap)), rel=rel)
    # tiny radii: no cancellation, ~ Rd(0) pi R^2
    kc = dk.constants_from_coefficients(1.0, 0.05, float(A(1.3)))
    r0 = 1e-7
    assert dk.disk_integral(r0, *kc) == pytest.approx(
        float(dipole.radial_profile(0.0, 1.0, 0.05)) * np.pi * r0 * r0, rel=1e-6
    )


def test_dipole_constants_validation():
    k = ss.dipole_constants([1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
    assert k.shape == (3, 4)
    np.testing.assert_allclose(k[:, dk.I_ZR], 1.0 / np.array([1.1, 2.2, 3.3]), rtol=1e-15)
    for bad in ([-1.0, 1, 1], [np.nan, 1, 1]):
        with pytest.raises(InputError, match="sigma_s_prime"):
            ss.dipole_constants(bad, [0.1, 0.1, 0.1])
    with pytest.raises(InputError, match="no extinction"):
        ss.dipole_constants(0.0, 0.0)
    with pytest.raises(InputError, match="eta"):
        ss.dipole_constants(1.0, 0.1, eta=-1.0)


# ----------------------------------------------------------------------------
# the tree
# ----------------------------------------------------------------------------
def test_with_irradiance_equals_rebuild_and_order_does_not_matter():
    pts, areas = grid_slab(0.5, 12.0)
    rng = np.random.default_rng(5)
    e1 = rng.uniform(0.0, 1.0, (len(pts), 3))
    e2 = np.exp(-np.sum(pts**2, 1) / 20.0)[:, None] * [1.0, 0.5, 0.2]
    q = pts[rng.choice(len(pts), 200, replace=False)]
    tree = ss.build_tree(pts, areas, e1)
    m_swapped = ss.integrate(tree.with_irradiance(e2), q, [1.0, 1.2, 1.5], [0.05, 0.1, 0.3])
    m_direct = ss.integrate(ss.build_tree(pts, areas, e2), q, [1.0, 1.2, 1.5], [0.05, 0.1, 0.3])
    np.testing.assert_array_equal(m_swapped, m_direct)
    perm = rng.permutation(len(pts))
    m_perm = ss.integrate(ss.build_tree(pts[perm], areas[perm], e2[perm]), q, [1.0, 1.2, 1.5], [0.05, 0.1, 0.3])
    np.testing.assert_allclose(m_perm, m_direct, rtol=1e-12)


# ----------------------------------------------------------------------------
# physics
# ----------------------------------------------------------------------------
@pytest.mark.parametrize("rd", [(0.2, 0.5, 0.8), (0.8, 0.2, 0.5)])
def test_uniform_slab_gives_rd_total_over_pi(rd):
    """Uniform E on a plane: M = Rd_total E / pi within 1 %, at surfels and between them.

    0.5 mm surfel spacing, 1/sigma_tr = 1, 2, 4 mm (the brief's skin-like range).
    """
    rd = np.array(rd)
    tr = np.array([1.0, 2.0, 4.0])
    s, a = dipole.coefficients_from_rd_translucency(rd, tr)
    pts, areas = grid_slab(0.5, 40.0)
    e = np.full((len(pts), 3), 2.5)
    tree = ss.build_tree(pts, areas, e)
    rng = np.random.default_rng(0)
    q = np.column_stack([rng.uniform(-3.0, 3.0, (60, 2)), np.zeros(60)])
    q = np.vstack([q, pts[np.all(np.abs(pts[:, :2]) < 3.0, axis=1)][::7]])
    m = ss.integrate(tree, q, s, a)
    err = np.abs(m * np.pi / (rd * 2.5) - 1.0)
    assert np.max(err) < 0.01
    # without the near-field treatment point sampling misses the profile's peak (why it exists)
    m_plain = ss.integrate(tree, q, s, a, near_radius=0.0)
    err_plain = np.abs(m_plain * np.pi / (rd * 2.5) - 1.0)
    assert np.max(err_plain) > max(0.015, 5.0 * np.max(err))


def test_single_lit_surfel_gives_the_radial_profile():
    """Power P in one surfel: M(r) = Rd(r) P / pi at 1-10 mm (2 %), hierarchy included."""
    s, a = dipole.coefficients_from_rd_translucency(RD_SKIN, TR_SKIN)
    pts, areas = grid_slab(0.25, 14.0)
    j = int(np.argmin(np.sum((pts - [0.25, -0.5, 0.0]) ** 2, axis=1)))
    e = np.zeros((len(pts), 3))
    e[j] = [40.0, 30.0, 20.0]
    tree = ss.build_tree(pts, areas, e)
    r = np.linspace(1.0, 10.0, 19)
    q = pts[j] + np.column_stack([r * np.cos(0.7), r * np.sin(0.7), np.zeros_like(r)])
    m = ss.integrate(tree, q, s, a)
    ref = dipole.radial_profile(r[:, None], s, a) * e[j] * areas[j] / np.pi
    np.testing.assert_allclose(m, ref, rtol=0.02)


def test_gaussian_spot_matches_quadrature():
    """A smooth spot E = exp(-|y|^2 / 2 s^2) at 0.25 mm spacing, exact sum (eps = 0) and the default.

    Reference: M(r) = 2 ∫ Rd(p) p exp(-(r - p)^2 / 2 s^2) i0e(r p / s^2) dp (the
    angular integral of the Gaussian in closed form), by scipy quad.
    """
    s, a = dipole.coefficients_from_rd_translucency(RD_SKIN, TR_SKIN)
    sg = 0.5
    pts, areas = grid_slab(0.25, 16.0)
    e = np.exp(-np.sum(pts[:, :2] ** 2, axis=1) / (2 * sg * sg))[:, None] * np.ones(3)
    tree = ss.build_tree(pts, areas, e)
    r = np.array([0.0, 0.3, 0.7, 1.0, 2.0, 3.0, 5.0])
    q = np.column_stack([r * np.cos(0.3), r * np.sin(0.3), np.zeros_like(r)])
    ref = np.empty((r.size, 3))
    for i, ri in enumerate(r):
        for c in range(3):
            def f(p, ri=ri, c=c):
                return (dipole.radial_profile(p, s[c], a[c]) * p
                        * np.exp(-((ri - p) ** 2) / (2 * sg * sg)) * special.i0e(ri * p / sg**2))
            ref[i, c] = 2.0 * sint.quad(f, 0.0, 40.0, points=[ri, ri + sg], limit=400, epsrel=1e-10)[0]
    exact = ss.integrate(tree, q, s, a, eps=0.0)
    np.testing.assert_allclose(exact, ref, rtol=0.005)
    # the hierarchy: within its reported max error (2 %) where M > 1 % of its peak
    hier = ss.integrate(tree, q, s, a)
    ok = ref > 0.01 * ref.max(axis=0)
    assert np.count_nonzero(ok) >= 15
    np.testing.assert_allclose(hier[ok], ref[ok], rtol=0.02)


def test_half_and_half_albedo_uses_the_query_point_parameters():
    """Params at xo: under uniform E each half gives its own Rd E / pi, at and away from the seam."""
    pts, areas = grid_slab(0.5, 25.0)
    e = np.ones((len(pts), 3))
    tree = ss.build_tree(pts, areas, e)
    q = pts[(np.abs(pts[:, 1]) < 1.0) & (np.abs(pts[:, 0]) < 6.0)]
    rd = np.where(q[:, :1] < 0.0, [[0.6, 0.4, 0.3]], [[0.2, 0.15, 0.1]])
    s, a = dipole.coefficients_from_rd_translucency(rd, np.array([1.8, 1.0, 0.65]))
    m = ss.integrate(tree, q, s, a)
    np.testing.assert_allclose(m * np.pi / rd, 1.0, atol=0.01)


def test_constants_path_equals_coefficient_path():
    pts, areas = grid_slab(0.5, 8.0)
    e = np.random.default_rng(2).uniform(0, 1, (len(pts), 3))
    tree = ss.build_tree(pts, areas, e)
    s, a = dipole.coefficients_from_rd_translucency(RD_SKIN, TR_SKIN)
    q = pts[::11]
    k = ss.dipole_constants(s, a, eta=1.4)
    np.testing.assert_array_equal(
        ss.integrate(tree, q, constants=k), ss.integrate(tree, q, s, a, eta=1.4)
    )
    np.testing.assert_array_equal(
        ss.brute_force(pts, areas, e, q, constants=k), ss.brute_force(pts, areas, e, q, s, a, eta=1.4)
    )


# ----------------------------------------------------------------------------
# hierarchy error at the default eps (the bound reported in the module docstring)
# ----------------------------------------------------------------------------
def errors(h, b):
    rms = np.sqrt(np.mean((h - b) ** 2) / np.mean(b**2))
    ok = b > 0.01 * b.max(axis=0)
    return rms, np.max(np.abs(h - b)[ok] / b[ok])


def test_hierarchy_error_flat_slab_with_shadow():
    s, a = dipole.coefficients_from_rd_translucency(RD_SKIN, TR_SKIN)
    pts, areas = grid_slab(0.5, 30.0)
    nrm = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    e = point_light_irradiance(pts, nrm, np.array([0.0, 0.0, 30.0]), (pts[:, 0] < 8.0).astype(float))
    rng = np.random.default_rng(7)
    lit = np.flatnonzero((e[:, 0] > 0) & (np.abs(pts[:, 0]) < 14) & (np.abs(pts[:, 1]) < 14))
    q = pts[np.concatenate([rng.choice(len(pts), 300, replace=False), rng.choice(lit, 300, replace=False)])]
    b = ss.brute_force(pts, areas, e, q, s, a)
    tree = ss.build_tree(pts, areas, e)
    rms, mx = errors(ss.integrate(tree, q, s, a), b)
    assert rms < 0.001 and mx < 0.015, (rms, mx)  # the default (order 2, eps 0.2)
    rms0, mx0 = errors(ss.integrate(tree, q, s, a, eps=0.1, order=0), b)
    assert rms0 < 0.005 and mx0 < 0.05, (rms0, mx0)  # Jensen & Buhler's monopole
    assert rms0 > 3 * rms  # the second-order term is what buys the accuracy
    # the exact limit is the brute force
    h0 = ss.integrate(tree, q, s, a, eps=0.0)
    np.testing.assert_allclose(h0, b, rtol=1e-10, atol=1e-14)


def test_hierarchy_error_sphere_with_shadow():
    s, a = dipole.coefficients_from_rd_translucency(RD_SKIN, TR_SKIN)
    pts, nrm, areas = fibonacci_sphere(9000, 30.0)
    light = np.array([0.0, 0.0, 100.0])
    t = (60.0 - pts[:, 2]) / (100.0 - pts[:, 2])
    vis = np.where(pts[:, 1] * (1.0 - t) > 10.0, 0.0, 1.0)  # half-plane occluder at z = 60, y > 0
    e = point_light_irradiance(pts, nrm, light, vis)
    rng = np.random.default_rng(8)
    lit = np.flatnonzero(e[:, 0] > 0)
    q = pts[np.concatenate([rng.choice(len(pts), 300, replace=False), rng.choice(lit, 300, replace=False)])]
    b = ss.brute_force(pts, areas, e, q, s, a)
    tree = ss.build_tree(pts, areas, e)
    rms, mx = errors(ss.integrate(tree, q, s, a), b)
    assert rms < 0.001 and mx < 0.015, (rms, mx)
    rms0, mx0 = errors(ss.integrate(tree, q, s, a, eps=0.1, order=0), b)
    assert rms0 < 0.005 and mx0 < 0.05, (rms0, mx0)
    coarse = errors(ss.integrate(tree, q, s, a, eps=1.0), b)
    assert coarse[0] > rms


# ----------------------------------------------------------------------------
# bad input
# ----------------------------------------------------------------------------
def test_bad_input_raises_typed_errors():
    pts, areas = grid_slab(0.5, 2.0)
    e = np.ones((len(pts), 3))
    tree = ss.build_tree(pts, areas, e)
    with pytest.raises(InputError, match=r"positions must have shape \(N, 3\)"):
        ss.build_tree(pts[:, :2], areas, e)
    with pytest.raises(InputError, match="areas must be > 0"):
        ss.build_tree(pts, -areas, e)
    with pytest.raises(InputError, match="irradiance must be >= 0"):
        ss.build_tree(pts, areas, -e)
    with pytest.raises(InputError, match="NaN"):
        ss.build_tree(np.full_like(pts, np.nan), areas, e)
    with pytest.raises(InputError, match="empty"):
        ss.build_tree(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)))
    with pytest.raises(InputError, match="leaf_size"):
        ss.build_tree(pts, areas, e, leaf_size=0)
    with pytest.raises(InputError, match="eps"):
        ss.integrate(tree, pts, [1, 1, 1], [0.1, 0.1, 0.1], eps=-1.0)
    with pytest.raises(InputError, match="not both"):
        ss.integrate(tree, pts, [1, 1, 1], [0.1, 0.1, 0.1], constants=ss.dipole_constants(1.0, 0.1))
    with pytest.raises(InputError, match="give sigma_s_prime"):
        ss.integrate(tree, pts)
    with pytest.raises(InputError, match="do not broadcast"):
        ss.integrate(tree, pts, np.ones((2, 3)), np.ones((2, 3)))
    with pytest.raises(InputError, match="order"):
        ss.integrate(tree, pts, [1, 1, 1], [0.1, 0.1, 0.1], order=1)
    with pytest.raises(InputError, match="near_radius"):
        ss.integrate(tree, pts, [1, 1, 1], [0.1, 0.1, 0.1], near_radius=-1.0)
    with pytest.raises(InputError, match="SurfelTree"):
        ss.integrate("tree", pts, [1, 1, 1], [0.1, 0.1, 0.1])
    assert issubclass(InputError, FaceskinError)
    assert ss.integrate(tree, np.zeros((0, 3)), [1, 1, 1], [0.1, 0.1, 0.1]).shape == (0, 3)
