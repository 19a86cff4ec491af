"""The dipole's deviation from volumetric path tracing (Mitsuba 3 ``volpath``), slab by slab.

faceskin's subsurface term (ARCHITECTURE.md "The model"; PAPER.md §1) is the
Jensen et al. 2001 dipole,

    L_sss(xo, wo) = Ft(eta, wo) (1/pi) ∫ Rd(|xi - xo|) Ft(eta, wi) E(xi) dA,

with ``Rd(r)`` of Eq. 4 (:func:`faceskin.model.dipole.radial_profile`) and its
integral ``Rd(alpha')`` of Eq. 5.  The reference is Mitsuba 3's volumetric
path tracer on a thick slab (200 x 200 x 100 mm) of the same homogeneous
medium (``sigma_s = sigma_s'``, isotropic phase, ``g = 0``) under a smooth
dielectric boundary, eta = 1.3 (:func:`faceskin.render.mitsuba.slab_scene_dict`),
one grey channel at a time, measured with a radiancemeter at the slab's
centre.  All transport is in the reference (single scattering included); the
dipole is faceskin's whole subsurface term.

Two measurements, both exact by reciprocity (``f(wi, wo) = f(wo, wi)``):

1. Uniform diffuse light (a constant environment of radiance 1), view angle
   ``theta``: the radiance seen is ``Fr(theta)`` (mirror image of the
   environment, subtracted exactly) plus the diffuse albedo ``rho(theta)``
   of the slab for a collimated beam arriving from ``theta``.
   faceskin predicts ``Ft(theta) (1 - F_dr,ext) Rd`` (``E_t = pi (1 - F_dr,ext)``
   for uniform light, ``F_dr,ext`` = 0.0611 the external diffuse Fresnel
   reflectance).  Reported: the radiance deviation ``L_fs / L_volpath - 1`` at
   0, 45, 70 degrees, and the total diffuse reflectance of the light that
   entered, ``Rd_volpath = rho(0) / Ft(0)`` against ``Rd(alpha')`` (Eq. 5).
2. Black, emitting rings on a plate 0.01 mm above the slab with a hole of
   radius ``r`` around the view point (view along the normal): ring ``k``
   ``[r_k, r_k+1)`` emits in RGB channel ``k`` only, so one render gives the
   fraction of a narrow normal beam leaving the slab in three rings, from the
   same paths.  faceskin predicts ``Ft(0) (1 - F_dr,ext) T(r)`` with the tail
   ``T(r) = ∫_r^inf Rd(r') 2 pi r' dr'`` (scipy ``quad`` of ``radial_profile``);
   the volpath tail is ``T_v(r) = L / Ft(0)``.  Reported: ``T / T_v - 1`` at
   r = 0.25 ... 16 mm and the ring-averaged profile ``<Rd>_[r1, r2]`` (what
   the contact sensor of Weyrich et al. §8 sees) ``<Rd> / <Rd>_v - 1``.

Table 3 repeats the comparison for every subsurface option of
:mod:`faceskin.model.bssrdf` (the dipole, photon beam diffusion, the
random-walk table) with every directional weighting (the paper's, the
normalised one, the angular one of :mod:`faceskin.model.angular`): total Rd,
the radiance at the three view angles and the ring-averaged profile, for the
cheek, forehead and neck of Weyrich et al. Table 2 (the cheek's albedo for all
three) and Jensen et al.'s materials.

Also printed per channel: the asymptotic decay rate of the exact transport
solution for isotropic scattering, ``nu = kappa sigma_t`` with
``(alpha / (2 kappa)) ln((1 + kappa) / (1 - kappa)) = 1`` (Case & Zweifel
1967), against the dipole's ``sigma_tr``: a slower true decay makes the
dipole's far tail too dark.

Run (about 11 minutes on the shared 2-core VM at the default; ``--spp`` scales the time):

    .venv/bin/python benchmarks/dipole_vs_volpath.py
    .venv/bin/python benchmarks/dipole_vs_volpath.py --spp 16384 --materials skin_cheek
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.integrate import quad

from faceskin.model import angular, bssrdf
from faceskin.model.dipole import (
    coefficients_from_rd_translucency,
    radial_profile,
    sigma_tr,
    total_diffuse_reflectance,
)
from faceskin.model.fresnel import diffuse_fresnel_reflectance_exact, fresnel_reflectance

ETA = 1.3
REFDATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "refdata" / "dipole_reference.json"
CHEEK_RD = (0.55, 0.35, 0.25)  # Weyrich et al. 2006 Table 2, cheek means (ARCHITECTURE.md / brief)
CHEEK_TRANSLUCENCY_MM = (1.8, 1.0, 0.65)
# 1 / sigma_tr of Weyrich et al. 2006 Table 2's forehead and neck means (PAPER.md §7); the paper gives no
# albedo per region, so these two take the cheek's
SKIN_TRANSLUCENCY_MM = {"skin_cheek": CHEEK_TRANSLUCENCY_MM,
                        "skin_forehead": tuple(1.0 / np.array([0.5443, 0.9831, 1.5499])),
                        "skin_neck": tuple(1.0 / np.array([0.6911, 1.2488, 1.9159]))}
JENSEN_MATERIALS = ("Skin1", "Skimmilk", "Marble", "Ketchup")
VIEW_ANGLES_DEG = (0.0, 45.0, 70.0)
RING_RENDERS_MM = ((0.25, 0.5, 1.0), (1.0, 2.0, 4.0), (4.0, 8.0, 16.0))


def materials(names) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``name -> (sigma_s', sigma_a)`` (3,) mm^-1 each: the cheek skin and Jensen et al. 2001's table."""
    table = json.loads(REFDATA.read_text())["materials_mm_inv"]
    out = {}
    for name in names:
        if name in SKIN_TRANSLUCENCY_MM:
            out[name] = coefficients_from_rd_translucency(CHEEK_RD, SKIN_TRANSLUCENCY_MM[name], ETA)
        else:
            out[name] = (np.asarray(table[name]["sigma_s_prime"]), np.asarray(table[name]["sigma_a"]))
    return out


def dipole_tail(r_mm: float, s: float, a: float) -> float:
    """``T(r) = ∫_r^inf Rd(r') 2 pi r' dr'`` of faceskin's profile (Jensen et al. 2001 Eq. 4), by quadrature."""
    s_tr = float(sigma_tr(s, a))
    upper = r_mm + 60.0 / max(s_tr, 1e-3)  # e^-60 of the tail is left out
    val, _ = quad(lambda x: float(radial_profile(x, s, a, ETA)) * 2.0 * np.pi * x, r_mm, upper,
                  limit=400, epsabs=0.0, epsrel=1e-10)
    return val


def transport_decay_rate(s: float, a: float) -> float:
    """Asymptotic decay rate ``kappa sigma_t`` (mm^-1) of the exact isotropic-scattering transport solution."""
    alpha = s / (s + a)
    if alpha <= 0.0:
        return np.inf
    return float(bssrdf.transport_decay_rate(alpha)) * (s + a)


def channel_spp(base: int, max_depth: int) -> int:
    """More paths for short-path (low-albedo) media: the cost of a path grows with its length."""
    return int(base * int(np.clip(1000 // max(max_depth, 1), 1, 64)))


def option_tail(model, r_mm: float, s: float, a: float) -> float:
    """``T(r) = ∫_r^inf Rd 2 pi r' dr'`` of a subsurface model (model.bssrdf), Simpson's rule in ``ln r``."""
    from scipy.integrate import simpson

    x = np.geomspace(r_mm, r_mm + 200.0 / (s + a), 4000)
    return float(simpson(2.0 * np.pi * x * x * model.profile(x, s, a, ETA), x=np.log(x)))


def weighting_factor(weighting: str, alpha: float, cos_v: np.ndarray, c_paper: float) -> np.ndarray:
    """The option's radiance under uniform light over ``Ft(theta) Rd``, per view cosine (module docstring).

    Uniform light of radiance 1 transmits ``∫ Ft a mu dw = pi c a_mean``, so the
    angular weighting sees ``Ft(theta) b(theta) a_mean Rd``; the normalised one
    ``Ft Rd``, the paper's ``c Ft Rd``.
    """
    if weighting == "paper":
        return np.full_like(cos_v, c_paper)
    if weighting == "normalized":
        return np.ones_like(cos_v)
    return angular.exit_shape(alpha, cos_v, ETA) * angular.mean_incidence_gain(alpha, ETA)


def option_rows(name, channel, s, a, rd_v, ring_row, c_paper, cos_v):
    """Every model.bssrdf option and weighting against volpath: total, radiance at the view angles, rings."""
    alpha = s / (s + a)
    out = []
    for opt in bssrdf.names():
        m = bssrdf.get(opt)
        rd = float(m.total_reflectance(alpha, ETA))
        rings = []
        for r1, r2, _p_d, p_v, p_se in ring_row:
            p_o = (option_tail(m, r1, s, a) - option_tail(m, r2, s, a)) / (np.pi * (r2 * r2 - r1 * r1))
            rings.append(p_o / p_v - 1.0 if p_v > 3 * p_se else np.nan)
        for weighting in bssrdf.WEIGHTINGS:
            cw = weighting_factor(weighting, alpha, cos_v, c_paper)
            out.append((name, channel, alpha, opt, weighting, rd / rd_v[0] - 1.0, cw * rd / rd_v - 1.0, rings))
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--spp", type=int, default=65536, help="paths per render (x1-64 for low albedo)")
    parser.add_argument("--batches", type=int, default=8, help="batches per render, for the standard errors")
    parser.add_argument("--materials", nargs="+", default=[*SKIN_TRANSLUCENCY_MM, *JENSEN_MATERIALS])
    parser.add_argument("--threads", type=int, default=0, help="Mitsuba threads (0: all cores)")
    parser.add_argument("--plate-check", action="store_true",
                        help="also render the skin's green channel with plates at 0.005 / 0.01 / 0.02 mm")
    args = parser.parse_args(argv)

    from faceskin.render import mitsuba as fm

    fm.load_mitsuba("scalar_rgb")
    if args.threads > 0:
        import drjit as dr

        dr.set_thread_count(args.threads)

    f_ext = float(diffuse_fresnel_reflectance_exact(ETA, inside=False))
    cos_v = np.cos(np.radians(VIEW_ANGLES_DEG))
    fr_v = fresnel_reflectance(cos_v, ETA)
    ft_v = 1.0 - fr_v
    t_start = time.time()
    rows_total, rows_tail, rows_opt = [], [], []
    for name, (sp, sa) in materials(args.materials).items():
        for c, channel in enumerate("RGB"):
            s, a = float(sp[c]), float(sa[c])
            alpha = s / (s + a)
            rd = float(total_diffuse_reflectance(alpha, ETA))
            depth = fm.default_max_depth(alpha)
            n_spp = channel_spp(args.spp, depth)
            kw = dict(spp=n_spp, n_batches=args.batches, eta=ETA)
            # 1. uniform diffuse light, three view angles
            env = [fm.render_slab_radiance(s, a, theta_o_deg=th, **kw) for th in VIEW_ANGLES_DEG]
            l_v = np.array([e.mean[0] for e in env]) - fr_v  # diffuse radiance (mirror part removed)
            l_se = np.array([e.stderr[0] for e in env])
            l_fs = ft_v * (1.0 - f_ext) * rd
            rd_v = l_v / ft_v
            rows_total.append((name, channel, alpha, rd, rd_v[0], l_se[0] / ft_v[0], rd_v[1], rd_v[2],
                               *(l_fs / l_v - 1.0), *(l_fs * l_se / l_v**2), depth, n_spp))
            # 2. rings around a narrow normal beam
            tails: dict[float, list[tuple[float, float]]] = {}
            rings = []
            for radii in RING_RENDERS_MM:
                m = fm.render_slab_radiance(s, a, ring_radii_mm=radii, **kw)
                b = m.batches / ft_v[0]  # fraction of the entering beam, per batch and ring
                cum = np.cumsum(b[:, ::-1], axis=1)[:, ::-1]  # T_v(r_k) per batch
                for k, r in enumerate(radii):
                    tails.setdefault(r, []).append((cum[:, k].mean(), cum[:, k].std(ddof=1) / np.sqrt(len(b))))
                for k in range(2):
                    r1, r2 = radii[k], radii[k + 1]
                    area = np.pi * (r2 * r2 - r1 * r1)
                    rings.append((r1, r2, b[:, k].mean() / area, b[:, k].std(ddof=1) / np.sqrt(len(b)) / area))
            tail_row = []
            for r in sorted(tails):
                est = np.array(tails[r])
                if np.all(est[:, 1] > 0.0):  # inverse-variance mean of the estimates of T_v(r)
                    w = 1.0 / est[:, 1] ** 2
                    t_v, t_se = float(np.sum(w * est[:, 0]) / np.sum(w)), float(1.0 / np.sqrt(np.sum(w)))
                else:
                    t_v, t_se = float(np.mean(est[:, 0])), float(np.max(est[:, 1]))
                t_d = dipole_tail(r, s, a)
                tail_row.append((r, t_d, t_v, t_se))
            ring_row = []
            for r1, r2, p_v, p_se in rings:
                p_d = (dipole_tail(r1, s, a) - dipole_tail(r2, s, a)) / (np.pi * (r2 * r2 - r1 * r1))
                ring_row.append((r1, r2, p_d, p_v, p_se))
            rows_tail.append((name, channel, s + a, float(sigma_tr(s, a)), transport_decay_rate(s, a),
                              tail_row, ring_row))
            rows_opt += option_rows(name, channel, s, a, rd_v, ring_row, 1.0 - f_ext, cos_v)
            print(f"  {name} {channel}: done ({time.time() - t_start:.0f} s)", flush=True)

    print(f"\nMitsuba {fm.load_mitsuba().__version__} scalar_rgb volpath, eta = {ETA}, slab "
          f"{fm.SLAB_WIDTH_MM:g} x {fm.SLAB_WIDTH_MM:g} x {fm.SLAB_DEPTH_MM:g} mm, plate "
          f"{fm.PLATE_HEIGHT_MM} mm, {args.spp} paths/render (x1-64 for short paths), "
          f"{args.batches} batches; F_dr,ext = {f_ext:.4f}; total {time.time() - t_start:.0f} s\n")
    print("Table 1. Total diffuse reflectance (uniform diffuse light; by reciprocity a collimated beam at theta)")
    print("Rd_v(theta) = volpath diffuse albedo / Ft(theta); dev = faceskin radiance / volpath diffuse radiance - 1\n")
    print("| material | ch | alpha' | Rd dipole | Rd_v(0) | Rd dev | Rd_v(45) | Rd_v(70) "
          "| L dev 0 deg | L dev 45 deg | L dev 70 deg | max_depth | spp |")
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for row in rows_total:
        (name, ch, alpha, rd, rd0, rd0_se, rd45, rd70, d0, d45, d70, s0, s45, s70, depth, n_spp) = row
        print(f"| {name} | {ch} | {alpha:.4f} | {rd:.4f} | {rd0:.4f} ± {rd0_se:.4f} | "
              f"{100 * (rd / rd0 - 1):+.1f} % | {rd45:.4f} | {rd70:.4f} | "
              f"{100 * d0:+.1f} ± {100 * s0:.1f} % | {100 * d45:+.1f} ± {100 * s45:.1f} % | "
              f"{100 * d70:+.1f} ± {100 * s70:.1f} % | {depth} | {n_spp} |")
    print("\nTable 2. Narrow normal beam: tail T(r) = fraction of the entering light leaving beyond r, "
          "dipole / volpath - 1 (volpath value); ring-averaged profile <Rd> dipole / volpath - 1")
    print("(nu = exact transport decay rate, sigma_tr = dipole's; r in mm, mfp = 1/sigma_t')\n")
    radii = [r for r, *_ in rows_tail[0][5]]
    ring_edges = [(r1, r2) for r1, r2, *_ in rows_tail[0][6]]
    print("| material | ch | mfp mm | nu / sigma_tr | " + " | ".join(f"T({r:g})" for r in radii) + " |")
    print("| --- | --- | ---: | ---: | " + " | ".join("---:" for _ in radii) + " |")
    for name, ch, sigma_t_prime, s_tr, nu, tail_row, _ in rows_tail:
        cells = []
        for _r, t_d, t_v, t_se in tail_row:
            cells.append(f"{100 * (t_d / t_v - 1):+.1f} % ({t_v:.3g})" if t_v > 3 * t_se else f"n/a ({t_v:.1g})")
        print(f"| {name} | {ch} | {1 / sigma_t_prime:.3f} | {nu / s_tr:.3f} | " + " | ".join(cells) + " |")
    print("\n| material | ch | " + " | ".join(f"<Rd>[{r1:g},{r2:g}]" for r1, r2 in ring_edges) + " |")
    print("| --- | --- | " + " | ".join("---:" for _ in ring_edges) + " |")
    for name, ch, *_, ring_row in rows_tail:
        cells = []
        for _r1, _r2, p_d, p_v, p_se in ring_row:
            if p_v > 3 * p_se:
                cells.append(f"{100 * (p_d / p_v - 1):+.1f} ± {100 * p_d * p_se / p_v**2:.1f} %")
            else:
                cells.append(f"n/a ({p_v:.1g})")
        print(f"| {name} | {ch} | " + " | ".join(cells) + " |")

    print("\nTable 3. Every subsurface option (faceskin.model.bssrdf) and weighting against volpath: total Rd "
          "dev, radiance dev at " + " / ".join(f"{t:g}" for t in VIEW_ANGLES_DEG) + " deg (uniform light), "
          "ring-averaged profile dev\n")
    print("| material | ch | alpha' | model | weighting | Rd dev | L dev | "
          + " | ".join(f"<Rd>[{r1:g},{r2:g}]" for r1, r2 in ring_edges) + " |")
    print("| --- | --- | ---: | --- | --- | ---: | ---: | " + " | ".join("---:" for _ in ring_edges) + " |")
    for name, ch, alpha, opt, weighting, d_rd, d_l, rings in rows_opt:
        print(f"| {name} | {ch} | {alpha:.3f} | {opt} | {weighting} | {100 * d_rd:+.1f} % | "
              + " / ".join(f"{100 * x:+.1f}" for x in d_l) + " % | "
              + " | ".join("n/a" if np.isnan(x) else f"{100 * x:+.1f} %" for x in rings) + " |")

    if args.plate_check:
        sp, sa = materials(["skin_cheek"])["skin_cheek"]
        print("\nPlate-height check (skin_cheek G, T(0.5 mm) / Ft(0), 8x paths):")
        for h in (0.005, 0.01, 0.02):
            m = fm.render_slab_radiance(float(sp[1]), float(sa[1]), spp=8 * args.spp, n_batches=args.batches,
                                        ring_radii_mm=(0.5,), plate_height_mm=h, eta=ETA)
            print(f"  h = {h:5.3f} mm: T_v = {m.mean[0] / ft_v[0]:.5f} ± {m.stderr[0] / ft_v[0]:.5f}")


if __name__ == "__main__":
    main()
