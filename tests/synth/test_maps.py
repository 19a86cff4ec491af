"""Chromophore albedo, traits, and the ground-truth maps of synthetic subjects."""

import math

import numpy as np
import pytest

from faceskin.errors import InputError
from faceskin.model.brdf import BRDFBasis, directional_albedo
from faceskin.model.halfdiff import merl_bin_directions
from faceskin.model.library import evaluate_lobe, library_specs, lobe_specs_of
from faceskin.synth import chromophores as chrom
from faceskin.synth.face import procedural_face
from faceskin.synth.lobes import lobe_weights
from faceskin.synth.maps import ground_truth_maps
from faceskin.synth.regions import region_masks
from faceskin.synth.traits import Traits, appearance_parameters
from faceskin.synth.translucency import SIGMA_TR_TABLE2, sample_sigma_tr

SIZE = 128


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def basis():
    """The default library's GGX lobes plus one sheen and one Lambertian lobe, tabulated exactly."""
    specs = [s for s in library_specs() if s.family == "ggx"]
    specs += [next(s for s in library_specs() if s.family == "charlie"),
              next(s for s in library_specs() if s.family == "lambert")]
    wi, wo = merl_bin_directions()
    tables = np.stack([evaluate_lobe(s, wi, wo) for s in specs], axis=1).astype(np.float32)
    meta = {"lobes": [{"name": s.name, "family": s.family, "params": list(s.params)} for s in specs]}
    return BRDFBasis(tables, tuple(s.name for s in specs), "linear", meta)


@pytest.fixture(scope="module")
def face():
    return procedural_face(resolution_mm=3.0, seed=2)


@pytest.fixture(scope="module")
def male(face, basis):
    return ground_truth_maps(*face, Traits(45, "male", "II"), seed=7, size=SIZE, basis=basis)


@pytest.fixture(scope="module")
def female(face, basis):
    return ground_truth_maps(*face, Traits(45, "female", "II"), seed=7, size=SIZE, basis=basis)


# ----------------------------------------------------------------------------- chromophores
def test_white_reflector_is_white_and_d65_white_point():
    ones = np.ones(chrom.WAVELENGTHS_NM.size)
    for ill in chrom.ILLUMINANTS:
        np.testing.assert_allclose(chrom.spectrum_to_rgb(ones, illuminant=ill), 1.0, atol=1e-12)
    # chromaticity of D65 through the Wyman et al. colour matching functions: CIE (0.3127, 0.3290)
    xyz = chrom.illuminant_spd("D65") @ chrom.cie_xyz_cmf()
    assert xyz[0] / xyz.sum() == pytest.approx(0.3127, abs=0.002)
    assert xyz[1] / xyz.sum() == pytest.approx(0.3290, abs=0.002)
    # CIE 1931 tabulated values: ybar(555) = 1.000, xbar(600) = 1.0622, zbar(450) = 1.7721
    cmf = chrom.cie_xyz_cmf(np.array([555.0, 600.0, 450.0]))
    np.testing.assert_allclose([cmf[0, 1], cmf[1, 0], cmf[2, 2]], [1.0, 1.0622, 1.7721], rtol=0.03)


def test_light_and_dark_skin_in_the_measured_range():
    light = chrom.albedo_rgb_exact(0.015, 0.005)
    assert 0.40 < light[0] < 0.65 and 0.25 < light[1] < 0.50 and 0.15 < light[2] < 0.40
    assert light[0] > light[1] > light[2]
    dark = chrom.albedo_rgb_exact(0.35, 0.005)
    assert (dark < 0.12).all() and (dark < 0.3 * light).all()


def test_more_melanin_darker_more_haemoglobin_redder():
    cm = np.linspace(0.0, 0.5, 41)
    for ch in (0.002, 0.01, 0.05):
        rgb = chrom.albedo_rgb_exact(cm, ch)
        assert (np.diff(rgb, axis=0) < 0).all()  # every channel, every step
    ch = np.linspace(0.0, 0.05, 41)  # physiological blood volume fractions (up to 5 %)
    for cm in (0.005, 0.02, 0.05):  # light to medium skin (darker: the epidermis dominates G/R)
        rgb = chrom.albedo_rgb_exact(cm, ch)
        assert (np.diff(rgb[:, 1] / rgb[:, 0]) < 0).all()  # green relative to red falls
        assert (np.diff(rgb[:, 0]) < 0).all()


def test_lookup_table_matches_the_spectral_model():
    rng = np.random.default_rng(0)
    cm, ch = rng.uniform(0, chrom.MELANIN_MAX, 4000), rng.uniform(0, chrom.HAEMOGLOBIN_MAX, 4000)
    np.testing.assert_allclose(chrom.albedo_rgb(cm, ch), chrom.albedo_rgb_exact(cm, ch), atol=1e-3)
    assert chrom.albedo_rgb(np.zeros((2, 3)), 0.01).shape == (2, 3, 3)


def test_fit_chromophores_round_trip():
    cm, ch = np.array([0.01, 0.05, 0.2]), np.array([0.004, 0.02, 0.01])
    fm, fh = chrom.fit_chromophores(chrom.albedo_rgb_exact(cm, ch))
    np.testing.assert_allclose(np.sqrt(fm), np.sqrt(cm), atol=0.01)  # LUT grid step in sqrt: 0.0074
    np.testing.assert_allclose(np.sqrt(fh), np.sqrt(ch), atol=0.01)


def test_oxygenation_and_scattering():
    # reduced scattering of skin at 500 nm is Jacques' a' = 4.60 / mm
    assert chrom.reduced_scattering_skin(np.array([500.0]))[0] == pytest.approx(4.60)
    # deoxygenated blood: bluer (B/R up)
    a = chrom.albedo_rgb_exact(0.02, 0.02, params=chrom.ChromophoreParams(oxygenation=0.9))
    b = chrom.albedo_rgb_exact(0.02, 0.02, params=chrom.ChromophoreParams(oxygenation=0.4))
    assert b[2] / b[0] > a[2] / a[0]
    with pytest.raises(InputError, match="melanin_fraction"):
        chrom.albedo_rgb(0.7, 0.01)
    with pytest.raises(InputError, match="oxygenation"):
        chrom.ChromophoreParams(oxygenation=1.5)


# ----------------------------------------------------------------------------- traits
def test_traits_validation_and_groups():
    assert Traits(31, "male", "caucasian").fitzpatrick == "II"
    assert Traits(31, "Female", 5).skin_type == "V"
    assert Traits(31, "female", "Asian Subcontinental").group == "asian-subcontinental"
    assert Traits.from_dict(Traits(20, "male", "IV", "lotion").to_dict()) == Traits(20, "male", "IV", "lotion")
    assert Traits(80).age == 80  # the inclusive dataset reaches 80
    for bad, match in (({"age": 81}, "age"), ({"age": 12}, "age"), ({"gender": "x"}, "gender"), ({"skin_type": "VII"}, "skin_type"),
                       ({"condition": "wet"}, "condition"), ({"age": 30.5}, "age")):
        with pytest.raises(InputError, match=match):
            Traits(**{**Traits().to_dict(), **bad})
    rng = np.random.default_rng(0)
    assert appearance_parameters(Traits(30, "female"), rng).beard == 0.0


# ----------------------------------------------------------------------------- basis lobes
def test_lobe_weights_reproduce_a_basis_lobe_and_interpolate(basis):
    specs = lobe_specs_of(basis)
    micro = [k for k, s in enumerate(specs) if s.kind == "microfacet"]
    assert len(micro) == sum(s.family == "ggx" for s in library_specs())
    k = max(micro, key=lambda k: specs[k].roughness)
    c = lobe_weights(basis, specs[k].roughness, specs[k].f0, 2.0)
    expected = np.zeros(basis.n_basis)
    expected[k] = 2.0
    np.testing.assert_allclose(c, expected, atol=1e-12)
    # between two lobes: weights split in log(alpha) and sum to the request (Fresnel corrected)
    c = lobe_weights(basis, np.array([0.1, 0.3]), 0.03, 1.5)
    f0k = np.array([s.f0 for s in specs])
    for row in c:
        nz = np.flatnonzero(row)
        assert 1 <= nz.size <= 2
        assert np.sum(row[nz] * f0k[nz]) / 0.03 == pytest.approx(1.5)
    cube = BRDFBasis(basis.tables[:, :3], basis.names[:3], "cube-root", basis.metadata)
    s3 = lobe_specs_of(cube)[0]
    np.testing.assert_allclose(lobe_weights(cube, s3.roughness, s3.f0, 8.0)[0], 2.0)  # 8^(1/3)
    sheen = lobe_weights(basis, 0.3, 0.03, 1.0, sheen=0.01)
    assert sheen[[k for k, s in enumerate(specs) if s.kind == "sheen"][0]] == pytest.approx(0.01)


def test_lobe_weights_read_a_basis_of_names_only_as_its_records(basis):
    """A basis without metadata (tabulate_lobes) is read by the library's names: the same coefficients."""
    bare = BRDFBasis(basis.tables, basis.names, "linear", {})
    assert lobe_specs_of(bare) == lobe_specs_of(basis)
    a = np.array([0.04, 0.2, 0.7])
    np.testing.assert_array_equal(lobe_weights(bare, a, 0.03, 1.0, sheen=0.01, residual=0.1),
                                  lobe_weights(basis, a, 0.03, 1.0, sheen=0.01, residual=0.1))


def test_lobe_weights_need_microfacet_lobes(basis):
    other = BRDFBasis(basis.tables[:, -1:], ("white-paint",), "linear", {})
    with pytest.raises(InputError, match="no microfacet lobe"):
        lobe_weights(other, 0.3, 0.03, 1.0)
    with pytest.raises(InputError, match="no sheen lobe"):
        lobe_weights(basis.subset([0, 1]), 0.3, 0.03, 1.0, sheen=0.1)
    with pytest.raises(InputError, match="roughness"):
        lobe_weights(basis, -0.1, 0.03, 1.0)


# ----------------------------------------------------------------------------- maps
def test_maps_are_finite_and_in_range(male):
    for name in ("albedo", "translucency", "normal", "coeffs", "melanin", "haemoglobin", "height"):
        arr = getattr(male, name)
        assert arr.dtype == np.float32 and np.isfinite(arr).all(), name
        assert arr.shape[:2] == (SIZE, SIZE)
    assert male.albedo.min() >= 1e-4 and male.albedo.max() < 1.0
    lo = 1.0 / np.array(SIGMA_TR_TABLE2["max"])
    hi = 1.0 / np.array(SIGMA_TR_TABLE2["min"])
    assert (male.translucency >= lo * (1 - 1e-6)).all() and (male.translucency <= hi * (1 + 1e-6)).all()
    np.testing.assert_allclose(np.linalg.norm(male.normal, axis=-1), 1.0, atol=1e-5)
    assert (male.coeffs >= 0).all()
    assert male.valid.mean() > 0.6  # the chart covers most of the square


def test_oilier_forehead_and_nose_than_cheeks(male, female, basis):
    a0 = directional_albedo(basis, 0.0)  # (K,) normal-incidence albedo of each lobe
    for maps in (male, female):
        spec = maps.coeffs @ a0.astype(np.float32)
        region = {r: (maps.regions[r] > 0.7) & maps.valid for r in ("forehead", "nose", "cheeks")}
        s = {r: float(spec[m].mean()) for r, m in region.items()}
        w = {r: float(maps.surface.weight[m].mean()) for r, m in region.items()}
        assert s["forehead"] > 1.3 * s["cheeks"] and s["nose"] > 1.3 * s["cheeks"]
        assert w["forehead"] > w["cheeks"] and w["nose"] > w["cheeks"]
        for r in s:  # plausible oil layer: total specular albedo at normal incidence 0.02-0.08
            assert 0.02 < s[r] < 0.08, (r, s[r])


def test_beard_follicles_only_for_men(male, female):
    beard = (male.regions["beard"] > 0.7) & male.valid
    assert beard.sum() > 200
    assert male.follicle_density[beard].mean() > 0.2  # per mm^2 (~35 per cm^2 designed)
    assert male.features["follicles"] > 1000
    assert female.follicle_density.max() == 0.0 and female.features["follicles"] == 0
    # the beard region is darker for the man (stubble), everything else is the same subject
    ratio = male.albedo[beard].mean(axis=0) / female.albedo[beard].mean(axis=0)
    assert (ratio < 0.9).all()
    forehead = (male.regions["forehead"] > 0.7) & male.valid
    np.testing.assert_allclose(male.albedo[forehead].mean(axis=0), female.albedo[forehead].mean(axis=0), rtol=0.02)


def test_region_colour_and_conditions(face, basis, male):
    v = male.valid
    cheeks = (male.regions["cheeks"] > 0.7) & v
    forehead = (male.regions["forehead"] > 0.7) & v
    lips = (male.regions["lips"] > 0.7) & v
    redness = male.albedo[..., 1] / male.albedo[..., 0]  # green / red
    assert redness[cheeks].mean() < redness[forehead].mean()
    assert redness[lips].mean() < redness[cheeks].mean()
    hot = ground_truth_maps(*face, Traits(45, "male", "II", "hot"), seed=7, size=64, basis=basis)
    cold = ground_truth_maps(*face, Traits(45, "male", "II", "cold"), seed=7, size=64, basis=basis)
    makeup = ground_truth_maps(*face, Traits(45, "male", "II", "makeup"), seed=7, size=64, basis=basis)
    normal = ground_truth_maps(*face, Traits(45, "male", "II"), seed=7, size=64, basis=basis)
    vv = normal.valid
    assert hot.haemoglobin[vv].mean() > 1.5 * cold.haemoglobin[vv].mean()
    assert (cold.albedo[vv, 2] / cold.albedo[vv, 0]).mean() > (hot.albedo[vv, 2] / hot.albedo[vv, 0]).mean()
    assert hot.surface.weight[vv].mean() > normal.surface.weight[vv].mean() > cold.surface.weight[vv].mean()
    assert (makeup.albedo[vv].std(axis=0) < 0.6 * normal.albedo[vv].std(axis=0)).all()  # evened


def test_freckles_follow_skin_type(face, basis):
    light = ground_truth_maps(*face, Traits(25, "female", "I"), seed=3, size=32, basis=basis)
    dark = ground_truth_maps(*face, Traits(25, "female", "V"), seed=3, size=32, basis=basis)
    assert light.features["freckles"] > 40 > 10 > dark.features["freckles"]  # 120 vs 3 expected


def test_translucency_hits_the_sampled_sites(male, face):
    mesh, lm = face
    for site, name in (("cheek", "cheek_left"), ("forehead", "forehead"), ("neck", "below_chin")):
        # the texel nearest to the landmark holds ~1/sigma_tr of that site (Shepard weights)
        from faceskin.geometry.surfels import surfels_from_texture

        surf, texels = surfels_from_texture(mesh, SIZE)
        i = np.argmin(np.linalg.norm(surf.position - getattr(lm, name), axis=1))
        got = male.translucency[texels[i, 0], texels[i, 1]]
        np.testing.assert_allclose(got, 1.0 / male.sigma_tr_sites[site], rtol=0.05)


def test_sigma_tr_samples_follow_table2():
    rng = np.random.default_rng(1)
    draws = np.array([sample_sigma_tr(rng)["forehead"] for _ in range(3000)])
    lo, hi = np.array(SIGMA_TR_TABLE2["min"]), np.array(SIGMA_TR_TABLE2["max"])
    assert (draws >= lo).all() and (draws <= hi).all()
    # mean of the truncated normal, by direct numerical integration of its density
    mean, sd = np.array(SIGMA_TR_TABLE2["mean"]["forehead"]), np.sqrt(SIGMA_TR_TABLE2["var"]["forehead"])
    for c in range(3):
        x = np.linspace(lo[c], hi[c], 20001)
        pdf = np.exp(-0.5 * ((x - mean[c]) / sd[c]) ** 2)
        expected = np.trapezoid(x * pdf, x) / np.trapezoid(pdf, x)
        std = math.sqrt(np.trapezoid((x - expected) ** 2 * pdf, x) / np.trapezoid(pdf, x))
        assert abs(draws[:, c].mean() - expected) < 4 * std / math.sqrt(len(draws))


def test_wrinkles_deepen_with_age(face, basis):
    young = ground_truth_maps(*face, Traits(15, "female", "II"), seed=4, size=256, basis=basis)
    old = ground_truth_maps(*face, Traits(70, "female", "II"), seed=4, size=256, basis=basis)
    fore = (young.regions["forehead"] > 0.7) & young.valid
    # forehead lines: a 15-year-old has none (pores and microrelief only; measured -0.008 mm)
    assert young.height[fore].min() > -0.02
    assert old.height[fore].min() < -0.05  # measured -0.069 mm at 1 mm texels (prefiltered)
    dev = np.degrees(np.arccos(np.clip(np.sum(old.normal * young.normal, axis=-1), -1, 1)))[fore]
    assert np.percentile(dev, 99) > 1.0  # the lines tilt the normals (measured 1.6 degrees)


def test_same_seed_same_bytes_and_size_independent_subject(face, basis, male):
    again = ground_truth_maps(*face, Traits(45, "male", "II"), seed=7, size=SIZE, basis=basis)
    for name in ("albedo", "translucency", "normal", "coeffs"):
        assert getattr(again, name).tobytes() == getattr(male, name).tobytes()
    small = ground_truth_maps(*face, Traits(45, "male", "II"), seed=7, size=64, basis=basis)
    assert small.features == male.features  # features are drawn on the surface, not per texel
    for site in male.sigma_tr_sites:
        np.testing.assert_array_equal(small.sigma_tr_sites[site], male.sigma_tr_sites[site])


def test_region_masks_at_the_landmarks(face):
    _, lm = face
    pts = np.stack([lm.forehead, lm.nose_tip, 0.5 * (lm.mouth_left + lm.mouth_right), lm.cheek_left, lm.chin])
    m = region_masks(pts, lm)
    assert m["forehead"][0] > 0.9 and m["nose"][1] > 0.9 and m["lips"][2] > 0.9
    assert m["cheeks"][3] > 0.9 and m["chin"][4] > 0.9
    assert m["beard"][4] > 0.5 and m["beard"][0] < 0.01 and m["beard"][2] < 0.1
    assert all(((v >= 0) & (v <= 1)).all() for v in m.values())


def test_normal_map_follows_the_interpolated_normal_not_the_facets(face, male):
    """Bump mapping perturbs the smooth normal (Blinn 1978): the 3 mm triangles of the face must not show.

    Measured at 128^2: angle to the mesh's interpolated normal p90 0.12 deg, median 0.05 deg (the
    detail's own bumps); the flat triangles' normals, which the map held before, were 4.1 / 0.96 deg.
    """
    from faceskin.fit.lumitexels import texture_surfels

    ss = texture_surfels(face[0], SIZE)
    n = male.normal[ss.texels[:, 0], ss.texels[:, 1]].astype(np.float64)
    ang = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", n, ss.surfels.normal), -1.0, 1.0)))
    assert np.percentile(ang, 90) < 0.3 and np.median(ang) < 0.15
