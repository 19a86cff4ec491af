"""Synthetic subjects as SkinModels: procedural, on the real head scan, on user meshes; sensor sites."""

import json

import numpy as np
import pytest
import trimesh

from faceskin.errors import GeometryError, InputError, MissingFileError
from faceskin.geometry.raycast import RayCaster
from faceskin.io.mesh import read_mesh
from faceskin.model.library import library_specs, tabulate_lobes
from faceskin.model.mesh import TriMesh
from faceskin.model.skin import SkinModel
from faceskin.synth.face import procedural_face
from faceskin.synth.subject import make_subject, read_color_map, sensor_sites
from faceskin.synth.traits import Traits

SIZE = 128


@pytest.fixture(scope="module")
def basis():
    """A few GGX lobes of the default library plus its first sheen lobe, tabulated exactly."""
    specs = [s for s in library_specs() if s.family == "ggx"][::2]
    specs.append(next(s for s in library_specs() if s.family == "charlie"))
    return tabulate_lobes(specs)


@pytest.fixture(scope="module")
def subject(basis):
    return make_subject(Traits(31, "male", "caucasian"), seed=11, size=SIZE, basis=basis, resolution_mm=4.0, shape="procedural")


@pytest.fixture(scope="module")
def head(head_obj):
    return read_mesh(head_obj, scale=53.0)


def test_procedural_subject_is_a_skin_model(subject, basis):
    assert isinstance(subject, SkinModel)
    assert subject.eta == 1.3 and subject.basis is basis
    assert subject.albedo.shape == subject.translucency.shape == subject.normal.shape == (SIZE, SIZE, 3)
    assert subject.coeffs.shape == (SIZE, SIZE, basis.n_basis)
    for m in (subject.albedo, subject.translucency, subject.normal, subject.coeffs):
        assert m.dtype == np.float32 and np.isfinite(m).all()
    assert subject.mesh.uvs is not None and subject.mesh.uvs.min() >= 0 and subject.mesh.uvs.max() <= 1
    prov = json.loads(json.dumps(subject.provenance))  # JSON-serialisable as a bundle needs it
    assert prov["traits"] == {"age": 31, "gender": "male", "skin_type": "caucasian", "condition": "normal"}
    assert prov["seed"] == 11 and prov["mesh"]["kind"] == "procedural"
    assert prov["features"]["follicles"] > 0
    assert set(prov["sigma_tr_sites_per_mm"]) == {"cheek", "forehead", "neck"}
    assert prov["uv_distortion"]["n_flipped"] == 0


def test_same_seed_same_bytes(subject, basis):
    again = make_subject(Traits(31, "male", "caucasian"), seed=11, size=SIZE, basis=basis, resolution_mm=4.0, shape="procedural")
    assert again.mesh.vertices.tobytes() == subject.mesh.vertices.tobytes()
    for name in ("albedo", "translucency", "normal", "coeffs"):
        assert getattr(again, name).tobytes() == getattr(subject, name).tobytes()
    other = make_subject(Traits(31, "male", "caucasian"), seed=12, size=SIZE, basis=basis, resolution_mm=4.0, shape="procedural")
    assert not np.array_equal(other.albedo, subject.albedo)


def test_sensor_sites_lie_on_the_skin(subject):
    sites = sensor_sites(subject)
    assert set(sites) == {"forehead", "cheek", "below_chin"}
    caster = RayCaster(subject.mesh)
    for name, (p, n) in sites.items():
        assert np.linalg.norm(n) == pytest.approx(1.0)
        # on the surface: a short ray back along the normal hits it within 0.01 mm
        t, face, _ = caster.intersect(p + 1.0 * n, -n)
        assert face[0] >= 0 and abs(t[0] - 1.0) < 1e-2, name
    assert sites["forehead"][1][2] > 0.8  # faces forwards
    assert sites["below_chin"][1][1] < -0.3  # under the jaw, faces down
    assert sites["forehead"][0][1] > sites["cheek"][0][1] > sites["below_chin"][0][1]
    assert sites["cheek"][0][0] > 20.0  # the subject's left cheek (+x)
    # the same sites from the landmarks recorded in the provenance, or found again on the mesh
    bare = SkinModel(subject.mesh, subject.albedo, subject.translucency, subject.normal, subject.coeffs,
                     subject.basis)
    for name, (p, _) in sensor_sites(bare).items():
        assert np.linalg.norm(p - sites[name][0]) < 12.0, name


def test_subject_on_the_head_scan_keeps_its_uvs(head, head_obj, basis):
    model = make_subject(Traits(31, "male", "caucasian"), seed=0, size=SIZE, mesh=head, basis=basis)
    assert np.array_equal(model.mesh.uvs, head.uvs) and np.array_equal(model.mesh.vertices, head.vertices)
    assert model.provenance["mesh"] == {"kind": "user", "name": head.name, "uvs": "kept"}
    # independently: every uv is a (u, 1 - v) pair of the file's vt lines (the glTF flip)
    vt = np.array([line.split()[1:3] for line in head_obj.read_text().splitlines() if line.startswith("vt ")],
                  dtype=np.float64)
    flipped = {(u, 1.0 - v) for u, v in vt}
    assert {tuple(uv) for uv in model.mesh.uvs} <= flipped
    np.testing.assert_allclose(head.vertices / 53.0, read_mesh(head_obj).vertices, rtol=1e-12)
    sites = sensor_sites(model)
    assert sites["forehead"][0][1] - sites["below_chin"][0][1] > 120.0  # mm on the scaled scan
    assert np.isfinite(model.albedo).all() and (model.coeffs >= 0).all()


def test_colour_map_seeds_the_large_scale_albedo(head, basis, refdata):
    path = refdata / "heads" / "leeperrysmith" / "Map-COL.jpg"
    traits = Traits(31, "male", "caucasian")
    plain = make_subject(traits, seed=0, size=SIZE, mesh=head, basis=basis)
    seeded = make_subject(traits, seed=0, size=SIZE, mesh=head, basis=basis, color_map=path)
    img = read_color_map(path)
    assert img.shape == (1024, 1024, 3) and img.dtype == np.uint8
    # the modulation follows the colour map: log albedo ratio vs the map's log luminance (8x8 blocks)
    lum = (img.astype(np.float64) / 255.0) ** 2.2 @ np.array([0.2126, 0.7152, 0.0722])
    lum = np.log(lum.reshape(SIZE, 1024 // SIZE, SIZE, 1024 // SIZE).mean(axis=(1, 3)))
    ratio = np.log(seeded.albedo @ np.array([0.2126, 0.7152, 0.0722]) / (plain.albedo @ np.array([0.2126, 0.7152, 0.0722])))
    inside = np.abs(ratio) > 0  # texels the modulation touched
    assert np.corrcoef(ratio[inside], lum[inside])[0, 1] > 0.5
    with pytest.raises(MissingFileError):
        make_subject(traits, seed=0, size=SIZE, mesh=head, basis=basis, color_map=path.with_name("nope.jpg"))


def test_user_mesh_without_uvs(basis):
    mesh, _ = procedural_face(resolution_mm=4.0, seed=3)
    bare = TriMesh(mesh.vertices, mesh.faces, None, name="bare")
    model = make_subject(Traits(50, "female", "asian", "powder"), seed=1, size=64, mesh=bare, basis=basis)
    assert model.mesh.uvs is not None and model.mesh.uvs.min() >= 0 and model.mesh.uvs.max() <= 1
    assert model.provenance["mesh"]["uvs"] == "parameterised (slim)"
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=90.0)
    with pytest.raises(GeometryError, match="not disk-like"):
        make_subject(Traits(), seed=0, size=64, mesh=TriMesh(sphere.vertices, sphere.faces), basis=basis)


def test_bad_arguments(basis):
    with pytest.raises(InputError, match="seed"):
        make_subject(Traits(), seed=-1, size=64, basis=basis)
    with pytest.raises(InputError, match="traits"):
        make_subject({"age": 30}, seed=0, size=64, basis=basis)
    with pytest.raises(InputError, match="SkinModel or FaceLandmarks"):
        sensor_sites("forehead")


def test_transport_subject_holds_the_true_diffuse_reflectance(subject, basis):
    """``subsurface="transport"``: the same skin (coefficients), its light by transport, its albedo the true Rd."""
    from faceskin.model import bssrdf, dipole

    t = make_subject(Traits(31, "male", "caucasian"), seed=11, size=SIZE, basis=basis, resolution_mm=4.0, shape="procedural",
                     subsurface="transport")
    assert (t.subsurface, t.weighting) == ("transport", "angular") and t.provenance["subsurface"] == "transport"
    assert (subject.subsurface, subject.weighting) == ("dipole", "paper")
    np.testing.assert_array_equal(t.translucency, subject.translucency)
    np.testing.assert_array_equal(t.coeffs, subject.coeffs)
    ssp, sa = dipole.coefficients_from_rd_translucency(np.clip(subject.albedo, 0, 0.999), subject.translucency)
    expect = bssrdf.get("transport").total_reflectance(ssp / (ssp + sa))
    np.testing.assert_allclose(t.albedo, expect, rtol=1e-6)
    # transport returns more red and less blue light than the dipole for the same skin (cheek: +1.9 / -1.2 / -4.9 %)
    lit = subject.albedo > 0.05
    ratio = [float(np.median((t.albedo / subject.albedo)[..., c][lit[..., c]])) for c in range(3)]
    assert ratio[0] > 1.0 > ratio[1] > ratio[2]
    t.validate()
    with pytest.raises(InputError, match="subsurface"):
        make_subject(Traits(31, "male", "caucasian"), size=16, basis=basis, resolution_mm=5.0, shape="procedural", subsurface="pbd")


def test_physical_maps_of_the_honest_world():
    """The transport subject's coefficients reproduce its maps; the oil maps invert ``oil_weights``."""
    from faceskin.model import bssrdf
    from faceskin.synth.subject import physical_maps
    from faceskin.synth.surface import oil_weights

    m = make_subject(Traits(31, "male", "caucasian"), seed=0, size=32, resolution_mm=4.0, shape="procedural", subsurface="transport",
                     surface="oil")
    p = physical_maps(m)
    chart = m.albedo[..., 0] > 0
    ssp = np.stack([p[f"sigma_s_prime.{c}"] for c in "RGB"], -1)[chart].astype(np.float64)
    sa = np.stack([p[f"sigma_a.{c}"] for c in "RGB"], -1)[chart].astype(np.float64)
    # transport's total of those coefficients is the albedo map; 1 / sigma_tr the translucency map
    rd = bssrdf.get("transport").total_reflectance(ssp / (ssp + sa))
    np.testing.assert_allclose(rd, m.albedo[chart], rtol=2e-4)
    np.testing.assert_allclose(1.0 / np.sqrt(3 * sa * (sa + ssp)), m.translucency[chart], rtol=2e-4)
    back = oil_weights(p["oil.roughness"][chart], -np.log1p(-p["oil.coverage"][chart]))
    np.testing.assert_allclose(back, m.coeffs[chart], atol=2e-6)


def test_a_basis_surface_subject_conserves_energy_at_every_incidence():
    """``max_theta Fr(theta) sum_k c_k a_k(theta) <= ENERGY_CAP`` on every texel (finer quadrature than the cap's)."""
    from faceskin.model.brdf import directional_albedo
    from faceskin.model.fresnel import fresnel_reflectance
    from faceskin.synth.subject import ENERGY_CAP

    m = make_subject(Traits(31, "male", "caucasian"), seed=0, size=32, resolution_mm=4.0, shape="procedural")
    theta = np.radians(np.concatenate([np.linspace(0.0, 85.0, 18), [87.0, 88.0, 89.0, 89.5]]))
    a = directional_albedo(m.basis, theta, n=64)
    flat = m.coeffs.reshape(-1, m.basis.n_basis).astype(np.float64)
    albedo = fresnel_reflectance(np.cos(theta), m.eta)[None] * (flat @ a.T)
    print(f"largest surface albedo {albedo.max():.3f}; capped texels {m.provenance['energy_capped_texels']}")
    assert albedo.max() <= 0.95  # measured 0.899 with this finer quadrature
    assert albedo.max() > 0.8 and m.provenance["energy_capped_texels"] > 0
