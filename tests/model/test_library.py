"""The default 59-BRDF basis: physics (reciprocity, energy, non-negativity), rank, determinism, MERL folders.

Its on-disk cache is tested in ``tests/io/test_basis_cache.py``.
"""

import math

import numpy as np
import pytest
from scipy.special import erf

from faceskin.errors import FileFormatError, InputError, MissingFileError
from faceskin.io import merl as merl_io
from faceskin.io.basis_cache import cached_default_basis
from faceskin.io.merl import read_merl, write_merl
from faceskin.model import brdf
from faceskin.model import halfdiff as hd
from faceskin.model import library as lib
from faceskin.model.fresnel import fresnel_reflectance

N = hd.N_SAMPLES
SPECS = lib.library_specs()
MICROFACET = ("ggx", "beckmann", "ward", "vcavity", "gtr1")


@pytest.fixture(scope="module")
def basis():
    return cached_default_basis()


def _pairs(rng, n):
    def hemi():
        v = rng.normal(size=(n, 3))
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        v[:, 2] = np.abs(v[:, 2]) + 1e-3
        return v / np.linalg.norm(v, axis=1, keepdims=True)

    return hemi(), hemi()


def test_names_families_and_docstring_table():
    names = [s.name for s in SPECS]
    assert len(names) == 59 and len(set(names)) == 59
    for i, name in enumerate(names):  # every lobe is documented in the module's table, in order
        assert f" {i:<4d} {name} " in lib.__doc__, name
    n_micro = sum(s.family in MICROFACET for s in SPECS)
    assert n_micro == 32  # the bulk
    assert {s.family for s in SPECS} >= {"hg", "retro", "charlie", "velvet", "lambert", "oren_nayar", "disney"}



def test_lobe_kinds_and_parameters_follow_the_family_tables():
    assert set(lib.FAMILY_KINDS) == {s.family for s in SPECS}  # every family generated has a kind
    assert {s.family for s in SPECS if s.kind == "microfacet"} == set(MICROFACET)  # vcavity included
    assert {s.family for s in SPECS if s.kind == "sheen"} == {"charlie", "velvet"}
    assert all(s.normalised == (s.kind != "microfacet") for s in SPECS)
    by_name = {s.name: s for s in SPECS}
    vc = by_name["vcavity_a0.200_eta1.30"]
    assert (vc.kind, vc.roughness, vc.eta) == ("microfacet", 0.2, 1.3)
    assert vc.f0 == pytest.approx(((1.3 - 1) / (1.3 + 1)) ** 2)
    assert (by_name["velvet_s0.35_eta1.40"].roughness, by_name["velvet_s0.35_eta1.40"].eta) == (0.35, 1.4)
    assert by_name["lambert_ft_eta1.50"].eta == 1.5 and by_name["hg_back_g0.40"].eta == 1.4
    for name in ("lambert", "retro_n5", "charlie_a0.30", "oren_nayar_s0.30"):
        assert math.isnan(by_name[name].eta), name
    assert math.isnan(by_name["disney_r0.50"].roughness)
    with pytest.raises(InputError, match="unknown family"):
        lib.LobeSpec("x", "phong", (10.0,)).kind


def test_lobe_specs_of_reads_records_then_names():
    names = ("ggx_a0.030_eta1.30", "custom", "alum-bronze", "lambert")
    records = [{"name": "custom", "family": "vcavity", "params": [0.15, 1.5]},
               {"name": "lambert", "family": "not-a-family", "params": []}]
    tables = np.zeros((N, len(names)), np.float32)
    specs = lib.lobe_specs_of(brdf.BRDFBasis(tables, names, "linear", {"lobes": records}))
    assert specs[0] == SPECS[0]  # by name
    assert specs[1] == lib.LobeSpec("custom", "vcavity", (0.15, 1.5))  # by record
    assert specs[2] is None  # a measured BRDF
    assert specs[3] == SPECS[49]  # a record of an unknown family is passed over for the name
    with pytest.raises(InputError, match="BRDFBasis"):
        lib.lobe_specs_of(tables)

def test_tables_finite_non_negative_and_equal_to_the_analytic_lobes(basis):
    assert basis.tables.shape == (N, 59) and basis.tables.dtype == np.float32
    assert basis.names == tuple(s.name for s in SPECS)
    basis.validate()  # finite and non-negative everywhere, below-horizon bins included
    rows = np.random.default_rng(0).choice(N, 20000, replace=False)
    wi, wo = hd.merl_bin_directions(0.0)
    wi, wo = wi[rows], wo[rows]
    for k, spec in enumerate(SPECS):
        f = lib.evaluate_lobe(spec, wi, wo)
        f = np.where(f < lib.FLUSH_BELOW, 0.0, f)  # the tables store no subnormals
        np.testing.assert_allclose(basis.tables[rows, k], f, rtol=1e-6, err_msg=spec.name)
        # tabulated at (wi, wo) = analytic at (wo, wi): the table is reciprocal
        np.testing.assert_allclose(basis.tables[rows, k], lib.evaluate_lobe(spec, wo, wi), rtol=1e-6,
                                   atol=lib.FLUSH_BELOW, err_msg=spec.name)


def test_every_lobe_reciprocal_and_isotropic_analytically():
    rng = np.random.default_rng(1)
    wi, wo = _pairs(rng, 5000)
    rot = rng.uniform(-np.pi, np.pi)
    c, s = math.cos(rot), math.sin(rot)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    for spec in SPECS:
        f = lib.evaluate_lobe(spec, wi, wo)
        assert np.isfinite(f).all() and (f >= 0).all(), spec.name
        np.testing.assert_allclose(lib.evaluate_lobe(spec, wo, wi), f, rtol=1e-10, atol=1e-300, err_msg=spec.name)
        np.testing.assert_allclose(lib.evaluate_lobe(spec, wi @ R.T, wo @ R.T), f, rtol=1e-9, err_msg=spec.name)


def test_table_lookups_reciprocal(basis):
    rng = np.random.default_rng(2)
    wi, wo = _pairs(rng, 20000)
    for interp in ("nearest", "trilinear"):
        a = basis.gather(wi, wo, interpolation=interp)
        b = basis.gather(wo, wi, interpolation=interp)
        np.testing.assert_allclose(a, b, rtol=2e-5, atol=1e-30)


def _ggx_reference(wi, wo, alpha, eta):
    """Independent numpy GGX microfacet BRDF (Walter et al. 2007; Heitz 2014 height-correlated Smith)."""
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    ct = h[:, 2]
    d = alpha ** 2 / (np.pi * (ct ** 2 * (alpha ** 2 - 1) + 1) ** 2)

    def lam(c):
        return 0.5 * (np.sqrt(1 + alpha ** 2 * (1 - c ** 2) / c ** 2) - 1)

    g2 = 1 / (1 + lam(wi[:, 2]) + lam(wo[:, 2]))
    f = fresnel_reflectance(np.sum(wi * h, 1), eta)
    return f * d * g2 / (4 * wi[:, 2] * wo[:, 2])


def _beckmann_reference(wi, wo, alpha, eta):
    h = wi + wo
    h /= np.linalg.norm(h, axis=1, keepdims=True)
    c2 = h[:, 2] ** 2
    d = np.exp(-(1 - c2) / c2 / alpha ** 2) / (np.pi * alpha ** 2 * c2 ** 2)

    def lam(c):
        a = c / (alpha * np.sqrt(1 - c ** 2))
        return 0.5 * (erf(a) - 1) + np.exp(-a * a) / (2 * a * np.sqrt(np.pi))

    g2 = 1 / (1 + lam(wi[:, 2]) + lam(wo[:, 2]))
    return fresnel_reflectance(np.sum(wi * h, 1), eta) * d * g2 / (4 * wi[:, 2] * wo[:, 2])


def test_microfacet_kernels_match_independent_numpy():
    rng = np.random.default_rng(3)
    wi, wo = _pairs(rng, 4000)
    for spec in SPECS:
        if spec.family == "ggx":
            ref = _ggx_reference(wi, wo, *spec.params)
        elif spec.family == "beckmann":
            ref = _beckmann_reference(wi, wo, *spec.params)
        elif spec.family == "lambert_ft":
            eta = spec.params[0]
            ref = (1 - fresnel_reflectance(wi[:, 2], eta)) * (1 - fresnel_reflectance(wo[:, 2], eta)) / np.pi
        else:
            continue
        np.testing.assert_allclose(lib.evaluate_lobe(spec, wi, wo, scaled=False), ref, rtol=1e-9, err_msg=spec.name)


def test_directional_albedo_at_most_one(basis):
    """∫ f cos dω_o <= 1 at every incoming angle, from table lookups (half-vector quadrature, 64 x 128)."""
    theta = np.deg2rad(np.concatenate([np.linspace(0, 85, 35), [86, 87, 88, 89, 89.5, 89.9]]))
    a = brdf.directional_albedo(basis, theta, n=64, interpolation="trilinear")
    assert a.shape == (theta.size, 59)
    worst = a.max(axis=0)
    assert worst.max() <= 1.0, dict(zip(basis.names, np.round(worst, 3)))
    for k, spec in enumerate(SPECS):
        if spec.normalised:  # scaled to a largest albedo of 0.9 (up to the table's discretisation)
            assert 0.85 <= worst[k] <= 0.92, (spec.name, worst[k])
        else:  # single-scattering microfacet lobes: F <= 1 and masking keep them well below 1
            assert 0.05 <= worst[k] <= 0.95, (spec.name, worst[k])  # measured max 0.93 (beckmann_a0.030 at 89.5 deg)
    # the quadrature is converged: 128 x 256 nodes agree (the trilinear table is only piecewise smooth;
    # measured worst difference 0.016, ward_a0.850 at 89.9 deg) and stay below 1 as well
    a128 = brdf.directional_albedo(basis, theta[::4], n=128)
    np.testing.assert_allclose(a128, a[::4], atol=0.02)
    assert a128.max() <= 1.0


def test_tabulated_albedo_matches_the_analytic_lobes(basis):
    """Table (trilinear) vs. the analytic lobes, same quadrature: the tabulation error away from grazing."""
    theta = np.deg2rad([0.0, 20.0, 45.0, 60.0, 75.0])
    table = brdf.directional_albedo(basis, theta, n=48)
    for k, spec in enumerate(SPECS):
        ref = []
        for t in theta:
            wo, w = brdf.halfvector_quadrature(float(t), 48, 96)
            wi = np.broadcast_to([math.sin(t), 0.0, math.cos(t)], wo.shape)
            ref.append(w @ lib.evaluate_lobe(spec, wi, wo))
        np.testing.assert_allclose(table[:, k], ref, atol=0.01, rtol=0.03, err_msg=spec.name)


def test_rank_59_and_condition_number(basis, capsys):
    """Numerical rank of the basis on 20,000 random above-horizon bins, columns normalised."""
    wi, wo = hd.merl_bin_directions(0.0)
    valid = np.flatnonzero((wi[:, 2] > 0) & (wo[:, 2] > 0))
    rows = np.sort(np.random.default_rng(4).choice(valid, 20000, replace=False))
    conds = {}
    for space, a in (("linear", basis.tables[rows].astype(np.float64)),
                     ("cube-root", np.cbrt(basis.tables[rows].astype(np.float64)))):
        a /= np.linalg.norm(a, axis=0)
        sv = np.linalg.svd(a, compute_uv=False)
        # float32 rounding perturbs the normalised matrix by ||E||_2 <~ 6e-8 * sqrt(59) ~ 5e-7:
        # singular values above 1e-6 * s_max are data, not noise
        assert int(np.sum(sv > 1e-6 * sv[0])) == 59, space
        conds[space] = sv[0] / sv[-1]
    with capsys.disabled():
        print(f"\n  default basis condition number: linear {conds['linear']:.3g}, cube-root {conds['cube-root']:.3g}")
    assert conds["linear"] < 1e5 and conds["cube-root"] < 1e5  # measured: 5.0e4 and 3.7e4


def test_cube_root_space(basis):
    cube = lib.default_basis("cube-root", tables=basis.tables.copy())
    assert cube.space == "cube-root" and cube.names == basis.names
    rows = np.random.default_rng(5).choice(N, 50000, replace=False)
    np.testing.assert_allclose(cube.tables[rows].astype(np.float64) ** 3, basis.tables[rows], rtol=2e-6, atol=1e-36)
    assert (basis.tables[rows][basis.tables[rows] > 0] >= lib.FLUSH_BELOW).all()  # no subnormals


def test_generation_is_deterministic(basis):
    fresh = lib.default_basis()  # generated here, no file read or written
    np.testing.assert_array_equal(fresh.tables, basis.tables)
    assert fresh.metadata["cache_key"] == lib.default_basis_key() == basis.metadata["cache_key"]
    meta = fresh.metadata["lobes"]
    assert [m["name"] for m in meta] == list(basis.names)
    assert all(m["max_albedo"] <= 0.9 + 1e-12 for m in meta)


@pytest.mark.parametrize("tables", [np.zeros((N, 58), np.float32), np.zeros((N, 59), np.float64), [[0.0] * 59]])
def test_default_basis_rejects_other_tables(tables):
    with pytest.raises(InputError, match="tables must be a"):
        lib.default_basis(tables=tables)


def test_default_basis_rejects_an_unknown_space():
    with pytest.raises(InputError, match="space must be one of"):
        lib.default_basis("log")


def test_load_basis_reproduces_written_basis(tmp_path, basis):
    sub = basis.subset(["ggx_a0.030_eta1.30", "hg_forward_g0.90", "lambert"])
    paths = merl_io.write_basis_merl(sub, tmp_path)
    assert [p.name for p in paths] == [f"{n}.binary" for n in sub.names]
    rgb = read_merl(paths[0])  # R, G, B replicate the monochrome value
    np.testing.assert_allclose(rgb, np.repeat(sub.tables[:, :1].astype(np.float64), 3, axis=1), rtol=1e-15)
    back = merl_io.load_basis(tmp_path)
    assert set(back.names) == set(sub.names)
    for k, name in enumerate(sub.names):
        np.testing.assert_allclose(back.tables[:, back.names.index(name)], sub.tables[:, k], rtol=1.2e-7)
    cube = merl_io.load_basis(paths[2], "cube-root")
    np.testing.assert_allclose(cube.tables[:, 0] ** 3, sub.tables[:, 2], rtol=1e-5)


def test_load_basis_fills_missing_data(tmp_path):
    th, td, pd = hd.merl_bin_centers()
    value = 1.0 + th + 2 * td + 0.1 * pd
    rgb = np.repeat(value[:, None], 3, axis=1) * [1.0, 2.0, 4.0]
    no_data = th + td > 0.5 * np.pi  # below the horizon, as in measured MERL files
    rgb[no_data] = -1.0
    write_merl(tmp_path / "m.binary", rgb)
    weights = np.array([0.2126, 0.7152, 0.0722])
    mono = value * (weights @ [1.0, 2.0, 4.0])
    zero = merl_io.load_basis(tmp_path, fill="zero").tables[:, 0]
    np.testing.assert_allclose(zero[~no_data], mono[~no_data], rtol=1e-6)
    assert (zero[no_data] == 0).all()
    near = merl_io.load_basis(tmp_path).tables[:, 0]
    i, j, k = hd.bins_from_merl_index(np.arange(N))
    # independent: the last valid theta_d bin of each (theta_h, phi_d) row
    grid_valid = (~no_data).reshape(90, 90, 180)
    last_j = 89 - np.argmax(grid_valid[:, ::-1, :], axis=1)  # (90, 180)
    src = hd.merl_index_from_bins(i, last_j[i, k], k)
    np.testing.assert_allclose(near[no_data], mono[src][no_data], rtol=1e-6)
    mean = merl_io.load_basis(tmp_path, weights="mean").tables[:, 0]
    np.testing.assert_allclose(mean[~no_data], (value * 7 / 3)[~no_data], rtol=1e-6)


def test_load_basis_errors(tmp_path):
    with pytest.raises(MissingFileError, match="no such"):
        merl_io.load_basis(tmp_path / "absent")
    with pytest.raises(MissingFileError, match="no MERL .binary files"):
        merl_io.load_basis(tmp_path)
    bad = tmp_path / "bad.binary"
    bad.write_bytes(b"\0" * 100)
    with pytest.raises(FileFormatError, match="bad.binary"):
        merl_io.load_basis(tmp_path)


def test_sphere_rendering_puts_highlights_at_the_half_vector(basis):
    """The contact sheet's renderer: a narrow GGX lobe peaks where the sphere's normal is the half vector."""
    from faceskin.analysis.basis_plot import render_spheres

    lights = np.array([[-0.35, 0.40, 0.85], [0.90, 0.25, -0.35]])
    img = render_spheres(basis.subset(["ggx_a0.030_eta1.30", "lambert"]), light_dirs=lights, size=96)
    assert img.shape == (2, 2, 96, 96)
    for li, light in enumerate(lights / np.linalg.norm(lights, axis=1, keepdims=True)):
        h = light + [0.0, 0.0, 1.0]
        h /= np.linalg.norm(h)
        row, col = np.unravel_index(np.argmax(img[0, li]), (96, 96))
        x, y = (col + 0.5) / 48 - 1, 1 - (row + 0.5) / 48
        assert math.hypot(x - h[0], y - h[1]) < 0.05, (li, x, y, h)
        # Lambert: radiance = 0.9 / pi * cos(theta_i) at every lit pixel
        c = (np.arange(96) + 0.5) / 48 - 1
        X, Y = np.meshgrid(c, -c)
        inside = X ** 2 + Y ** 2 < 1
        n = np.stack([X, Y, np.sqrt(np.clip(1 - X ** 2 - Y ** 2, 0, 1))], -1)
        want = np.where(inside, 0.9 / np.pi * np.clip(n @ light, 0, None), 0)
        np.testing.assert_allclose(img[1, li], want, rtol=1e-4, atol=1e-6)


def test_contact_sheet_png(tmp_path, basis):
    import imageio.v3 as iio

    from faceskin.analysis.basis_plot import plot_basis_sheet

    out = tmp_path / "sheet.png"
    plot_basis_sheet(basis.subset([0, 32, 49]), out, size=32, columns=2)
    img = iio.imread(out)
    assert img.ndim == 3 and img.shape[0] > 64 and img.shape[1] > 128
    assert img[..., :3].std() > 10  # not blank
    assert [p.name for p in tmp_path.iterdir()] == ["sheet.png"]
