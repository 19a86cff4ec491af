"""faceskin's dipole against Mitsuba 3 volumetric path tracing of the same slab.

faceskin's subsurface term (ARCHITECTURE.md "The model") is the Jensen et al.
2001 dipole, ``L = Ft(wo) (1/pi) ∫ Rd(r) Ft(wi) E dA``.  The reference is
Mitsuba 3's ``volpath`` (scalar_rgb) on a 200 x 200 x 100 mm slab of the same
homogeneous medium (``sigma_s = sigma_s'``, isotropic phase) under a smooth
eta = 1.3 dielectric (:func:`faceskin.render.mitsuba.slab_scene_dict`), one
grey channel per render, read by a radiancemeter at the slab's centre.  By
reciprocity:

* under uniform diffuse light of radiance 1 the radiance seen from ``theta``
  is ``Fr(theta)`` (the boundary's mirror image) plus the diffuse albedo for a
  beam arriving from ``theta``; the dipole's total diffuse reflectance of the
  light that entered is compared with ``Rd_v = (L - Fr) / Ft``, and
  faceskin's radiance ``Ft (1 - F_dr,ext) Rd`` with ``L - Fr``;
* under emitting rings on a plate just above the slab (hole ``r < r_0``),
  channel ``k`` is the fraction of a narrow normal beam leaving between
  ``r_k`` and ``r_k+1``, compared with ``Ft(0) ∫ Rd 2 pi r dr`` over the ring.

What is asserted is what is physically certain, with bounds stated per test;
the measured deviations are printed and recorded (``record_property``).  The
full table (five materials, per channel, three view angles, profile from 0.25
to 16 mm) is ``benchmarks/dipole_vs_volpath.py`` (benchmarks/README.md).
Seeds are fixed; renders are deterministic.
"""

import json

import numpy as np
import pytest
from scipy.integrate import quad

from faceskin.errors import InputError
from faceskin.model.dipole import coefficients_from_rd_translucency, radial_profile, total_diffuse_reflectance
from faceskin.model.fresnel import diffuse_fresnel_reflectance_exact, fresnel_reflectance
from faceskin.render import mitsuba as fm

ETA = 1.3
SPP = 65536
CHEEK_RD = (0.55, 0.35, 0.25)  # Weyrich et al. 2006, cheek means
CHEEK_TRANSLUCENCY_MM = (1.8, 1.0, 0.65)


@pytest.fixture(scope="module")
def mi():
    return fm.load_mitsuba("scalar_rgb")


@pytest.fixture(scope="module")
def cheek():
    """(sigma_s', sigma_a) (3,) mm^-1 of the cheek: alpha' = (0.980, 0.928, 0.861)."""
    return coefficients_from_rd_translucency(CHEEK_RD, CHEEK_TRANSLUCENCY_MM, ETA)


@pytest.fixture(scope="module")
def marble(refdata):
    m = json.loads((refdata / "dipole_reference.json").read_text())["materials_mm_inv"]["Marble"]
    return np.asarray(m["sigma_s_prime"]), np.asarray(m["sigma_a"])


def _rd_volpath(mi, s, a, *, spp=SPP, seed=1):
    """(Rd_v, its standard error, the diffuse radiance L - Fr): uniform light, normal view."""
    m = fm.render_slab_radiance(s, a, spp=spp, n_batches=8, seed=seed, eta=ETA)
    fr = float(fresnel_reflectance(1.0, ETA))
    diffuse = m.mean[0] - fr
    return diffuse / (1.0 - fr), m.stderr[0] / (1.0 - fr), diffuse


@pytest.fixture(scope="module")
def cheek_red_total(mi, cheek):
    s, a = float(cheek[0][0]), float(cheek[1][0])
    return _rd_volpath(mi, s, a)


def _dipole_tail(r_mm, s, a):
    """``T(r) = ∫_r^inf Rd 2 pi r' dr'`` of faceskin's profile, by quadrature (independent of Eq. 5)."""
    val, _ = quad(lambda x: float(radial_profile(x, s, a, ETA)) * 2.0 * np.pi * x, r_mm, r_mm + 100.0,
                  limit=400, epsabs=0.0, epsrel=1e-10)
    return val


@pytest.mark.parametrize("theta_deg", [0.0, 45.0, 70.0])
def test_boundary_reflection_is_fresnel(mi, theta_deg, record_property):
    """A purely absorbing slab under uniform light shows only the boundary's mirror image: ``L = Fr(theta)``.

    This is the term the other tests subtract; it checks faceskin's
    ``fresnel_reflectance`` against Mitsuba's ``dielectric`` (independent
    code).  Each path is a Bernoulli trial (reflected with probability
    ``Fr``, radiance 1; refracted and absorbed, 0), so the standard error is
    ``sqrt(Fr (1 - Fr) / N)`` exactly; bound: 5 standard errors.
    """
    n = 200_000
    m = fm.render_slab_radiance(0.0, 10.0, spp=n, n_batches=4, seed=3, eta=ETA, theta_o_deg=theta_deg)
    fr = float(fresnel_reflectance(np.cos(np.radians(theta_deg)), ETA))
    se = np.sqrt(fr * (1.0 - fr) / n)
    print(f"theta {theta_deg:g}: volpath {m.mean[0]:.5f}, Fr {fr:.5f}, "
          f"({m.mean[0] / fr - 1:+.2%}, {abs(m.mean[0] - fr) / se:.1f} s.e.)")
    record_property(f"fresnel_rel_dev_{theta_deg:g}deg", float(m.mean[0] / fr - 1.0))
    assert np.allclose(m.mean, m.mean[0])  # grey: the three channels are the same paths
    assert abs(m.mean[0] - fr) < 5.0 * se


@pytest.mark.parametrize("material, channel", [("cheek", 0), ("cheek", 1), ("marble", 1)],
                         ids=["cheek-R", "cheek-G", "marble-G"])
def test_total_diffuse_reflectance_at_high_albedo(mi, cheek, marble, cheek_red_total, material, channel,
                                                  record_property):
    """Total diffuse reflectance: the dipole's closed form (Eq. 5) against volpath at alpha' >= 0.93.

    Bounds.  ``|Rd / Rd_v - 1| <= 10 %``: diffusion theory with Jensen et
    al.'s extrapolated boundary is a few-percent approximation of transport
    in total reflectance when scattering dominates absorption (Jensen et al.
    2001 §2.4 and their Monte Carlo comparison); measured here (65,536 paths,
    s.e. 0.2-0.4 %): -2.3 % (cheek R, alpha' 0.980), +0.3 % (cheek G,
    0.928), -1.1 % (Marble G, 0.998); the benchmark finds -0.8 to -1.7 % for
    every channel with alpha' >= 0.958, +1.2 % at 0.928, +5 to +6.5 % at
    0.84-0.86 and +11 to +13.5 % at 0.68-0.75, so 10 % is about four times
    the worst case at alpha' >= 0.93.  faceskin's radiance
    ``Ft(0) (1 - F_dr,ext) Rd`` is in addition dimmed by the
    ``1 - F_dr,ext = 0.939`` that Jensen's ``Ft(wi) Ft(wo) / pi``
    normalisation loses (the dipole's ``Rd`` already is the flux through the
    boundary): measured -8.3 %, -5.8 %, -7.1 %; bound 15 % (6.1 % + the
    10 % above, rounded down).  Also certain: 0 < Rd_v < 1.
    """
    sp, sa = cheek if material == "cheek" else marble
    s, a = float(sp[channel]), float(sa[channel])
    if (material, channel) == ("cheek", 0):
        rd_v, se, diffuse = cheek_red_total
    else:
        rd_v, se, diffuse = _rd_volpath(mi, s, a)
    alpha = s / (s + a)
    rd = float(total_diffuse_reflectance(alpha, ETA))
    ft0 = 1.0 - float(fresnel_reflectance(1.0, ETA))
    f_ext = float(diffuse_fresnel_reflectance_exact(ETA, inside=False))
    radiance_fs = ft0 * (1.0 - f_ext) * rd
    print(f"{material} ch{channel} alpha' {alpha:.4f}: Rd dipole {rd:.4f}, volpath {rd_v:.4f} +- {se:.4f} "
          f"({rd / rd_v - 1:+.2%}); faceskin radiance / volpath {radiance_fs / diffuse - 1:+.2%}")
    record_property("rd_rel_dev", float(rd / rd_v - 1.0))
    record_property("radiance_rel_dev", float(radiance_fs / diffuse - 1.0))
    assert 0.0 < rd_v < 1.0
    assert abs(rd / rd_v - 1.0) <= 0.10
    assert abs(radiance_fs / diffuse - 1.0) <= 0.15


def test_profile_far_field_and_near_source(mi, cheek, cheek_red_total, record_property):
    """The radial profile of a narrow normal beam: good beyond 2 mean free paths, poor within one.

    Cheek red channel (alpha' = 0.980, mfp = 1/sigma_t' = 0.44 mm,
    1/sigma_tr = 1.8 mm); one render with rings [0.44, 1), [1, 2), [2, inf) mm
    (the channels share their paths).  Asserted:

    * far field (r >= 1 mm = 2.3 mfp): the tail ``T(r)`` and the ring
      average of the profile agree within 10 % -- diffusion is the
      asymptotic solution there; the exact transport decay rate is 0.992
      sigma_tr for this albedo (benchmark), i.e. < 1 % over these ranges.
      Measured: T(1) -2.2 %, T(2) -3.2 %, <Rd>[1, 2] -1.3 % (s.e. 0.5-0.9 %).
    * near the source (r < 1 mfp): the dipole misses light there (no single
      scattering, a source smeared over one mfp): the fraction of the
      entering light leaving within 1 mfp is smaller for the dipole than for
      volpath by more than 5 standard errors (measured: 0.147 against
      0.188 +- 0.002, -22 %).  The plate 0.01 mm above the slab biases
      ``T_v(1 mfp)`` by about +0.7 % (benchmark), far below this margin.
    """
    s, a = float(cheek[0][0]), float(cheek[1][0])
    mfp = 1.0 / (s + a)
    radii = (mfp, 1.0, 2.0)
    m = fm.render_slab_radiance(s, a, spp=SPP, n_batches=8, seed=2, eta=ETA, ring_radii_mm=radii)
    ft0 = 1.0 - float(fresnel_reflectance(1.0, ETA))
    rings = m.batches / ft0  # (batches, 3): fraction of the entering beam per ring
    tail_v = np.cumsum(rings[:, ::-1], axis=1)[:, ::-1]  # T_v(r_k) per batch
    tail_d = np.array([_dipole_tail(r, s, a) for r in radii])
    t_v, t_se = tail_v.mean(0), tail_v.std(0, ddof=1) / np.sqrt(len(tail_v))
    ring_v = rings[:, 1].mean()
    ring_d = tail_d[1] - tail_d[2]
    rd = float(total_diffuse_reflectance(s / (s + a), ETA))
    rd_v, rd_se, _ = cheek_red_total
    near_v, near_d = rd_v - t_v[0], rd - tail_d[0]
    near_se = np.hypot(rd_se, t_se[0])
    dev_tail = tail_d / t_v - 1.0
    print(f"T(r) dipole / volpath - 1 at r = {np.round(radii, 3)} mm: {np.round(100 * dev_tail, 2)} % "
          f"(s.e. {np.round(100 * t_se / t_v, 2)} %); <Rd>[1, 2] {ring_d / ring_v - 1:+.2%}; "
          f"leaving within 1 mfp: dipole {near_d:.4f}, volpath {near_v:.4f} +- {near_se:.4f} "
          f"({near_d / near_v - 1:+.1%})")
    record_property("tail_rel_dev", [float(x) for x in dev_tail])
    record_property("near_source_rel_dev", float(near_d / near_v - 1.0))
    assert np.all(np.diff(t_v) < 0.0)  # a tail decreases
    assert np.all(np.abs(dev_tail[1:]) <= 0.10)
    assert abs(ring_d / ring_v - 1.0) <= 0.10
    assert near_v - near_d > 5.0 * near_se


def test_random_walk_agrees_with_volpath(cheek, cheek_red_total, record_property):
    """faceskin's own transport (the ground truth's subsurface physics) against Mitsuba's volpath: same physics.

    Cheek red (alpha' 0.980, eta 1.3): the fraction of the entering light that
    re-emerges, random walk (:func:`faceskin.synth.transport.simulate_beam`,
    200k paths) against volpath (65k paths): two codes for the same
    transport. Measured 0.5593 +- 0.0008 against 0.5630 +- 0.0010 (-0.66 %,
    -2.9 combined s.e.; volpath cuts paths at albedo^n < 1e-6, a bias low of
    its own; the benchmark's volpath run gave 0.560, and on Marble G, Skimmilk
    R, Skin1 G / B the two agree within -0.6 to +0.3 %). Bound: 1.3 %.
    """
    from faceskin.synth.transport import simulate_beam

    s, a = float(cheek[0][0]), float(cheek[1][0])
    rd_v, se_v, _ = cheek_red_total
    mc = simulate_beam(s / (s + a), ETA, n_paths=200_000, seed=11)
    se = np.hypot(se_v, mc.total_stderr)
    print(f"random walk {mc.total:.4f} +- {mc.total_stderr:.4f}, volpath {rd_v:.4f} +- {se_v:.4f} "
          f"({(mc.total - rd_v) / se:+.1f} s.e.)")
    record_property("deviation_in_stderr", float((mc.total - rd_v) / se))
    assert abs(mc.total / rd_v - 1.0) < 0.013


def test_slab_scene_rejects_bad_input(mi):
    """The scene helpers raise InputError naming the problem."""
    with pytest.raises(InputError, match="sigma_s_prime"):
        fm.slab_scene_dict(-1.0, 0.1)
    with pytest.raises(InputError, match="one grey channel"):
        fm.slab_scene_dict([1.0, 2.0], 0.1)
    with pytest.raises(InputError, match="increasing"):
        fm.slab_scene_dict(1.0, 0.1, ring_radii_mm=(2.0, 1.0))
    with pytest.raises(InputError, match="through the hole"):
        fm.slab_scene_dict(1.0, 0.1, ring_radii_mm=(0.01,), theta_o_deg=80.0)
    with pytest.raises(InputError, match="theta_o_deg"):
        fm.slab_scene_dict(1.0, 0.1, theta_o_deg=95.0)
    with pytest.raises(InputError, match="n_batches"):
        fm.render_slab_radiance(1.0, 0.1, spp=4, n_batches=1)
    assert fm.default_max_depth(0.98) == int(np.ceil(np.log(1e-6) / np.log(0.98))) + 16
