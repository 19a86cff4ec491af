"""Subsurface scattering models by name: the paper's dipole, photon beam diffusion, tabulated transport.

One place from which the renderer, the fit and the virtual dome take their
subsurface term (issue "an honest virtual world"; PAPER.md §1). A model is a
radial profile ``Rd(r)`` (mm^-2: the radiant exitance at distance ``r`` from a
narrow beam, per unit power that entered the medium) and its integral over the
plane, the total diffuse reflectance ``Rd = ∫ Rd(r) 2 pi r dr`` of the light
that entered, for a semi-infinite homogeneous medium with reduced coefficients
``sigma_s'``, ``sigma_a`` (mm^-1), an isotropic phase function and a smooth
boundary of relative index ``eta``:

* ``"dipole"`` -- Jensen et al. 2001 (the paper's; :mod:`faceskin.model.dipole`):
  the classical dipole, no single scattering.
* ``"pbd"`` -- photon beam diffusion (Habel, Christensen, Jarosz 2013) as pbrt
  builds its ``TabulatedBSSRDF`` (pbrt-v3 §15.5, pbrt-v4 ``BeamDiffusionMS`` /
  ``BeamDiffusionSS``): the multiple scattering is a sum of dipoles along the
  refracted beam with Grosjean's diffusion coefficient
  ``D_G = (2 sigma_a + sigma_s') / (3 sigma_t'^2)``, the extrapolated boundary
  ``z_e = -2 D_G (1 + 3 F_2) / (1 - 2 F_1)`` and the exitance
  ``c_phi phi + c_E E.n`` (``c_phi = (1 - 2 F_1) / 4``, ``c_E = (1 - 3 F_2) / 2``,
  ``F_i`` the internal Fresnel moments, :func:`faceskin.model.fresnel.fresnel_moment`),
  each dipole weighted by ``kappa = 1 - exp(-2 sigma_t' (d_r + z_r))``; plus
  the exact single scattering of the beam. Tabulated once per ``eta`` in
  optical units (``sigma_t' = 1``) over the albedo ``rho = sigma_s' / sigma_t'``
  and the radius, ``Rd(r) = sigma_t'^2 Rd_1(rho, r sigma_t')``; its total is
  the quadrature of the table.
* ``"transport"`` -- the transport solution itself for the same half-space,
  tabulated once by Monte Carlo (:mod:`faceskin.synth.transport`, checked
  against exact theory and Mitsuba's volpath) and shipped with faceskin
  (``data/transport_eta1.3.npz``, eta = 1.3 only): what the virtual world's
  subsurface light is made of.

The directional weighting of the exitant radiance, ``L_o = W(wi, wo) ∫ Rd(r) E dA``:

* ``"paper"`` -- ``Ft(wi) Ft(wo) / pi`` (Jensen 2001; Weyrich 2006 Eq. 2);
* ``"normalized"`` -- ``Ft(wi) Ft(wo) / (c pi)`` with
  ``c = 1 - F_dr,ext(eta)`` (pbrt's ``SeparableBSSRDF::Sw``): ``∫ Ft cos / (c pi) dω = 1``,
  so that ``Rd`` is the fraction of the entered light that leaves. The paper's
  form loses that fraction ``1 - c`` (6 % at eta = 1.3) a second time
  (``benchmarks/dipole_vs_volpath.py``);
* ``"angular"`` -- the normalised form times the incidence gain and exit shape
  of transport (:mod:`faceskin.model.angular`, a shipped Monte Carlo table,
  eta = 1.3 only), ``a(alpha'_i, mu_i) b(alpha'_o, mu_o)``: the light that
  enters at a grazing angle re-emerges more, and it leaves less nearly as
  ``Ft(wo)`` than diffusion says. What the virtual world renders with.

Lengths are millimetres, coefficients mm^-1.

>>> names()
('dipole', 'pbd', 'transport')
>>> round(float(get("dipole").total_reflectance(0.5)), 6)
0.074507
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from scipy.interpolate import PchipInterpolator

from faceskin.errors import FileFormatError, InputError
from faceskin.model import angular, dipole
from faceskin.model.checks import as_real, broadcast
from faceskin.model.fresnel import (
    ETA_SKIN,
    check_eta,
    diffuse_fresnel_reflectance_exact,
    fr_dielectric_scalar,
    fresnel_moment,
    fresnel_transmittance,
)
from faceskin.model.tables import read_table

__all__ = [
    "WEIGHTINGS",
    "ClassicalDipole",
    "angular_albedo",
    "PhotonBeamDiffusion",
    "ProfileTable",
    "SubsurfaceModel",
    "TRANSPORT_TABLE",
    "TabulatedTransport",
    "check_weighting",
    "directional_weight",
    "get",
    "names",
    "transport_decay_rate",
    "weighting_scale",
]

WEIGHTINGS = ("paper", "normalized", "angular")
"""Directional weightings of the subsurface radiance (module docstring), the paper's first."""

_N_RHO = 128
_N_RADIUS = 256
_R_MIN, _R_MAX = 1e-4, 256.0  # optical radii (units of 1 / sigma_t') of the table
_N_BEAM = 512  # depth samples along the beam per profile value (pbrt: 100)
_ALPHA_GRID = 1.0 - np.geomspace(1.0, 1e-6, 600)  # 0 ... 0.999999, dense near 1: the inversion's nodes


def _scalar_eta(eta) -> float:
    e = check_eta(eta)
    if e.ndim != 0:
        raise InputError(f"eta must be one number for a tabulated model, got shape {e.shape}")
    return float(e)


def _profile_arguments(r_mm, sigma_s_prime, sigma_a):
    """``(r, sigma_s', sigma_a, sigma_t')`` checked and broadcast (InputError naming the bad one)."""
    r = dipole.check_distances(r_mm)
    s, a = dipole.check_coefficients(sigma_s_prime, sigma_a)
    r, s, a = broadcast(r_mm=r, sigma_s_prime=s, sigma_a=a)
    return r, s, a, s + a


class SubsurfaceModel:
    """A radial profile and its total reflectance (module docstring); subclasses name one model."""

    name: str = ""
    reference: str = ""

    def total_reflectance(self, alpha_prime, eta=ETA_SKIN) -> np.ndarray:
        """Fraction of the light that enters which re-emerges (normal incidence), shape of ``alpha_prime``."""
        raise NotImplementedError

    def profile(self, r_mm, sigma_s_prime, sigma_a, eta=ETA_SKIN) -> np.ndarray:
        """``Rd(r)`` in mm^-2, the arguments broadcast (per-channel coefficients: pass ``r_mm[:, None]``)."""
        raise NotImplementedError

    def reduced_albedo_from_rd(self, rd, eta=ETA_SKIN) -> np.ndarray:
        """The inverse of :meth:`total_reflectance`: ``alpha'`` with ``Rd(alpha') = rd`` (``rd`` in [0, Rd(1)])."""
        r = as_real(rd, "rd")
        inverse = _inverse_of(self, _scalar_eta(eta))
        top = float(inverse.x[-1])
        if not (np.isfinite(r).all() and ((r >= 0.0) & (r <= top)).all()):
            raise InputError(f"rd must lie in [0, {top:.4g}] for the {self.name!r} model")
        return inverse(r)

    def largest_rd(self, eta=ETA_SKIN) -> float:
        """``0.999 Rd(alpha' = 1)``: the largest diffuse reflectance :meth:`reduced_albedo_clipped` inverts."""
        return 0.999 * float(self.total_reflectance(1.0, eta))

    def reduced_albedo_clipped(self, rd, eta=ETA_SKIN) -> np.ndarray:
        """:meth:`reduced_albedo_from_rd` of ``rd`` clipped to ``[0, largest_rd]``.

        For maps and estimates that may stray past what the model can reflect
        (an albedo the dipole never reaches, fitted noise): they take the
        nearest invertible value instead of an error.
        """
        return self.reduced_albedo_from_rd(np.clip(rd, 0.0, self.largest_rd(eta)), eta)

    def coefficients_from_rd_translucency(self, rd, translucency_mm, eta=ETA_SKIN):
        """The model's maps to coefficients, ``(Rd, 1/sigma_tr) -> (sigma_s', sigma_a)`` mm^-1.

        ``alpha'`` from this model's total reflectance, then the relations
        every model's maps share (:func:`faceskin.model.dipole.coefficients_from_alpha_translucency`).
        """
        dipole.check_translucency(translucency_mm)  # before the inversion, as the dipole's does
        return dipole.coefficients_from_alpha_translucency(self.reduced_albedo_from_rd(rd, eta), translucency_mm)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


@functools.lru_cache(maxsize=32)
def _inverse_of(model: SubsurfaceModel, eta: float) -> PchipInterpolator:
    """``Rd -> alpha'`` of ``model`` at ``eta``: monotone cubic through ``_ALPHA_GRID`` (built once)."""
    return PchipInterpolator(model.total_reflectance(_ALPHA_GRID, eta), _ALPHA_GRID)


class ClassicalDipole(SubsurfaceModel):
    """Jensen et al. 2001, Eqs. 4-5: :func:`faceskin.model.dipole.radial_profile` and its closed-form total."""

    name = "dipole"
    reference = "H. W. Jensen et al., A Practical Model for Subsurface Light Transport, SIGGRAPH 2001"

    def reduced_albedo_from_rd(self, rd, eta=ETA_SKIN) -> np.ndarray:
        return dipole.reduced_albedo_from_rd(rd, eta)

    def coefficients_from_rd_translucency(self, rd, translucency_mm, eta=ETA_SKIN):
        return dipole.coefficients_from_rd_translucency(rd, translucency_mm, eta)

    def total_reflectance(self, alpha_prime, eta=ETA_SKIN) -> np.ndarray:
        return dipole.total_diffuse_reflectance(alpha_prime, eta)

    def profile(self, r_mm, sigma_s_prime, sigma_a, eta=ETA_SKIN) -> np.ndarray:
        return dipole.radial_profile(r_mm, sigma_s_prime, sigma_a, eta)


# ---------------------------------------------------------------------------------------- photon beam diffusion ---
@numba.njit(cache=True, nogil=True)
def _pbd_ms(rho, r, fm1, fm2, n_beam):  # pragma: no cover - numba kernel
    """Multiple scattering of a normal beam at optical radius ``r`` (pbrt-v4 ``BeamDiffusionMS``, sigma_t' = 1)."""
    sigma_a = 1.0 - rho
    d_g = (2.0 * sigma_a + rho) / 3.0
    sigma_tr = math.sqrt(sigma_a / d_g)
    ze = -2.0 * d_g * (1.0 + 3.0 * fm2) / (1.0 - 2.0 * fm1)
    c_phi = 0.25 * (1.0 - 2.0 * fm1)
    c_e = 0.5 * (1.0 - 3.0 * fm2)
    ed = 0.0
    for i in range(n_beam):
        zr = -math.log(1.0 - (i + 0.5) / n_beam)  # exponentially distributed depth of the real source
        zv = -zr + 2.0 * ze
        dr = math.sqrt(r * r + zr * zr)
        dv = math.sqrt(r * r + zv * zv)
        er, ev = math.exp(-sigma_tr * dr), math.exp(-sigma_tr * dv)
        phi = (er / dr - ev / dv) / (4.0 * math.pi * d_g)
        e_n = (zr * (1.0 + sigma_tr * dr) * er / (dr * dr * dr)
               - zv * (1.0 + sigma_tr * dv) * ev / (dv * dv * dv)) / (4.0 * math.pi)
        kappa = 1.0 - math.exp(-2.0 * (dr + zr))
        ed += kappa * rho * rho * (phi * c_phi + e_n * c_e)
    return ed / n_beam


@numba.njit(cache=True, nogil=True)
def _pbd_ss(rho, r, eta, n_beam):  # pragma: no cover - numba kernel
    """Single scattering of a normal beam at optical radius ``r`` (pbrt-v4 ``BeamDiffusionSS``, isotropic phase)."""
    t_crit = r * math.sqrt(max(eta * eta - 1.0, 0.0))  # shallower scattering leaves beyond the critical angle
    ess = 0.0
    for i in range(n_beam):
        t = t_crit - math.log(1.0 - (i + 0.5) / n_beam)
        d = math.sqrt(r * r + t * t)
        cos_o = t / d
        ess += rho * math.exp(-(d + t_crit)) / (d * d) * (1.0 - fr_dielectric_scalar(cos_o, 1.0 / eta)) * cos_o
    return ess / (n_beam * 4.0 * math.pi)


@numba.njit(cache=True, nogil=True, parallel=False)
def _pbd_table_kernel(rho_grid, r_grid, eta, fm1, fm2, n_beam, ms, ss):  # pragma: no cover - numba kernel
    for i in range(rho_grid.shape[0]):
        for j in range(r_grid.shape[0]):
            ms[i, j] = _pbd_ms(rho_grid[i], r_grid[j], fm1, fm2, n_beam)
            ss[i, j] = _pbd_ss(rho_grid[i], r_grid[j], eta, n_beam)


@dataclass(frozen=True)
class ProfileTable:
    """A radial profile tabulated in optical units: ``Rd_1(rho, r)`` with ``sigma_t' = 1``.

    Attributes
    ----------
    rho : (n_rho,) float64
        Albedos, increasing from 0 to 1 (dense near 1, pbrt's spacing).
    radius : (n_r,) float64
        Optical radii, geometric from ``1e-4`` to ``256``.
    rd : (n_rho, n_r) float64
        The profile, per unit optical area.
    total : (n_rho,) float64
        ``∫ Rd_1 2 pi r dr`` by Simpson's rule in ``ln r`` (the part below the
        first radius, where ``2 pi r^2 Rd_1 -> 0``, by the trapezoid to 0).
    """

    rho: np.ndarray
    radius: np.ndarray
    rd: np.ndarray
    total: np.ndarray


def _integrate_log(radius: np.ndarray, rd: np.ndarray) -> np.ndarray:
    """``∫ rd 2 pi r dr`` over the table's radii (Simpson's rule in ln r), rows of ``rd``."""
    from scipy.integrate import simpson

    f = 2.0 * math.pi * radius * radius * rd  # d(r) = r d(ln r)
    head = 0.5 * f[..., 0]  # ∫_0^r0 2 pi r Rd dr for a flat Rd near 0; < 1e-6 of the total at r0 = 1e-4
    return simpson(f, x=np.log(radius), axis=-1) + head


@functools.lru_cache(maxsize=8)
def _pbd_tables(eta: float) -> tuple[ProfileTable, ProfileTable]:
    """(multiple scattering, single scattering) tables of photon beam diffusion at ``eta`` (~0.5 s once)."""
    i = np.arange(_N_RHO)
    rho = (1.0 - np.exp(-8.0 * i / (_N_RHO - 1))) / (1.0 - np.exp(-8.0))
    radius = np.geomspace(_R_MIN, _R_MAX, _N_RADIUS)
    ms = np.empty((_N_RHO, _N_RADIUS))
    ss = np.empty((_N_RHO, _N_RADIUS))
    _pbd_table_kernel(rho, radius, eta, float(fresnel_moment(eta, 1)), float(fresnel_moment(eta, 2)), _N_BEAM, ms, ss)
    return (ProfileTable(rho, radius, ms, _integrate_log(radius, ms)),
            ProfileTable(rho, radius, ss, _integrate_log(radius, ss)))


@numba.njit(cache=True, nogil=True, inline="always")
def _row_value(table, i, j, fu):  # pragma: no cover - numba kernel
    """Row ``i`` of the table between radii ``j`` and ``j + 1`` (fraction ``fu``), log-log where positive."""
    y0, y1 = table[i, j], table[i, j + 1]
    if y0 > 0.0 and y1 > 0.0:
        return math.exp((1.0 - fu) * math.log(y0) + fu * math.log(y1))
    return (1.0 - fu) * y0 + fu * y1


@numba.njit(cache=True, nogil=True)
def _lookup_kernel(rho_grid, log_r0, dlog_r, table, rho, r_opt, out):  # pragma: no cover - numba kernel
    """``out[q] = Rd_1(rho[q], r_opt[q])``: log-log in r, geometric in rho; 0 beyond the table, flat below it."""
    n_rho, n_r = table.shape
    for q in range(rho.shape[0]):
        p, x = rho[q], r_opt[q]
        if x <= 0.0:
            x = 1e-300
        u = (math.log(x) - log_r0) / dlog_r
        if u > n_r - 1:
            out[q] = 0.0
            continue
        if u < 0.0:
            u = 0.0
        j = min(int(u), n_r - 2)
        fu = u - j
        i = np.searchsorted(rho_grid, p) - 1
        i = min(max(i, 0), n_rho - 2)
        fr = (p - rho_grid[i]) / (rho_grid[i + 1] - rho_grid[i])
        fr = min(max(fr, 0.0), 1.0)
        ya = _row_value(table, i, j, fu)
        yb = _row_value(table, i + 1, j, fu)
        if ya > 0.0 and yb > 0.0:  # geometric in the albedo too: far tails change by decades between rows
            v = math.exp((1.0 - fr) * math.log(ya) + fr * math.log(yb))
        else:
            v = (1.0 - fr) * ya + fr * yb
        out[q] = v


def _lookup(table: ProfileTable, rho: np.ndarray, r_opt: np.ndarray) -> np.ndarray:
    out = np.empty(rho.size)
    dlog = math.log(table.radius[1] / table.radius[0])
    _lookup_kernel(table.rho, math.log(table.radius[0]), dlog, table.rd, np.ascontiguousarray(rho.ravel()),
                   np.ascontiguousarray(r_opt.ravel()), out)
    return out.reshape(rho.shape)


@functools.lru_cache(maxsize=16)
def _total_of(single_scattering: bool, eta: float) -> PchipInterpolator:
    """``alpha' -> Rd`` of photon beam diffusion: monotone cubic through the table's totals."""
    ms, ss = _pbd_tables(eta)
    return PchipInterpolator(ms.rho, ms.total + ss.total if single_scattering else ms.total)


class PhotonBeamDiffusion(SubsurfaceModel):
    """Photon beam diffusion, multiple + single scattering (Habel et al. 2013; pbrt's tabulated BSSRDF).

    ``single_scattering=False`` keeps the multiple-scattering part alone
    (what a diffusion model is; the single-scattered light is then missing).
    """

    name = "pbd"
    reference = ("R. Habel, P. H. Christensen, W. Jarosz, Photon Beam Diffusion: A Hybrid Monte Carlo Method for "
                 "Subsurface Scattering, EGSR 2013; pbrt-v4 BeamDiffusionMS/SS")

    def __init__(self, single_scattering: bool = True):
        self.single_scattering = bool(single_scattering)

    def tables(self, eta=ETA_SKIN) -> tuple[ProfileTable, ...]:
        """The tables this model sums (multiple scattering, then single scattering if used)."""
        ms, ss = _pbd_tables(_scalar_eta(eta))
        return (ms, ss) if self.single_scattering else (ms,)

    def total_reflectance(self, alpha_prime, eta=ETA_SKIN) -> np.ndarray:
        ap = dipole.check_alpha_prime(alpha_prime)
        return _total_of(self.single_scattering, _scalar_eta(eta))(ap)

    def profile(self, r_mm, sigma_s_prime, sigma_a, eta=ETA_SKIN) -> np.ndarray:
        r, s, a, st = _profile_arguments(r_mm, sigma_s_prime, sigma_a)
        rho, r_opt = s / st, r * st
        return st * st * sum(_lookup(t, rho, r_opt) for t in self.tables(eta))

    def __repr__(self) -> str:
        return f"PhotonBeamDiffusion(single_scattering={self.single_scattering})"


# ------------------------------------------------------------------------------------------ tabulated transport ---
def transport_decay_rate(alpha) -> np.ndarray:
    """``kappa``: the far field of isotropic transport decays as ``exp(-kappa sigma_t r)`` (per ``sigma_t``).

    The root in (0, 1) of ``(alpha / (2 kappa)) ln((1 + kappa) / (1 - kappa)) = 1``
    (Case & Zweifel 1967, the discrete eigenvalue of isotropic scattering);
    with ``kappa = tanh(y)``: ``alpha y / tanh(y) = 1``. ``kappa -> sqrt(3 (1 - alpha))``
    (the classical diffusion's ``sigma_tr / sigma_t``) as ``alpha -> 1``.

    >>> round(float(transport_decay_rate(0.99) / np.sqrt(3 * 0.01)), 4)
    0.996
    """
    from scipy.optimize import brentq

    al = as_real(alpha, "alpha")
    if not (np.isfinite(al).all() and ((al > 0.0) & (al <= 1.0)).all()):
        raise InputError("alpha must lie in (0, 1]")
    out = np.empty(al.shape)
    for idx, a in np.ndenumerate(al):
        a = float(a)
        out[idx] = 0.0 if a >= 1.0 else math.tanh(
            brentq(lambda t: a * t / math.tanh(t) - 1.0, 1e-9, 1.0 / a + 1.0, xtol=1e-14))
    return out


_TAIL_MIN_COUNT = 100.0  # ring weight x paths below which a Monte Carlo ring is noisier than ~10 %
_TAIL_FIT_RINGS = 3


def _with_tail(rho: np.ndarray, centres: np.ndarray, rd: np.ndarray, ring_fraction: np.ndarray,
               n_paths) -> np.ndarray:
    """Rings beyond the well-sampled ones replaced by the far field ``C exp(-kappa r) / r^(3/2)``.

    Transport's exact decay rate ``kappa`` (:func:`transport_decay_rate`); the
    power of ``r`` is what 8M-path walks show beyond ~5 mean free paths once
    ``exp(-kappa r)`` is divided out (local slopes -1.1 to -1.7 for albedos
    0.84-0.95; the dipole's far-field shape ``(1 + kappa r) / r^3`` falls
    faster than that, ``docs/experiments.md``).
    ``C`` is fitted (least squares in log) to the last ``_TAIL_FIT_RINGS``
    well-sampled rings. Applied per albedo where the tally runs thin.
    """
    out = rd.copy()
    kappa = transport_decay_rate(rho)
    for i in range(rho.size):
        good = np.flatnonzero(ring_fraction[i] * n_paths[i] >= _TAIL_MIN_COUNT)
        if good.size < _TAIL_FIT_RINGS or good[-1] == rd.shape[1] - 1:
            continue
        last = good[-1]
        fit = np.arange(last - _TAIL_FIT_RINGS + 1, last + 1)
        shape = -kappa[i] * centres - 1.5 * np.log(centres)
        log_c = np.mean(np.log(rd[i, fit]) - shape[fit])
        out[i, last + 1:] = np.exp(log_c + shape[last + 1:])
    return out

TRANSPORT_TABLE = Path(__file__).with_name("data") / "transport_eta1.3.npz"
"""The shipped Monte Carlo table (``python -m faceskin.synth.transport`` writes it)."""


@functools.lru_cache(maxsize=2)
def _transport_table(path: str) -> tuple[ProfileTable, float]:
    """The ring table as a :class:`ProfileTable` (ring averages at the rings' geometric centres) and its eta."""
    d = read_table(path, "transport table", ("rho", "radius_edges", "ring_fraction", "total", "eta"))
    rho, edges, rings, total = d["rho"], d["radius_edges"], d["ring_fraction"], d["total"]
    eta = float(d["eta"])
    if edges[0] != 0.0 or rings.shape != (rho.size, edges.size - 1) or total.shape != rho.shape:
        raise FileFormatError(path, "transport table: inconsistent shapes")
    lo, hi = edges[1:-1], edges[2:]  # the geometric rings (the first, [0, edges[1]), holds the core)
    area = math.pi * (hi * hi - lo * lo)
    centres = np.sqrt(lo * hi)
    n_paths = np.broadcast_to(np.asarray(d.get("n_paths", 1e6), dtype=np.float64), rho.shape)  # per albedo
    rd = _with_tail(rho, centres, rings[:, 1:] / area, rings[:, 1:], n_paths)
    table = ProfileTable(rho=rho, radius=centres, rd=rd, total=total)
    return table, eta


class TabulatedTransport(SubsurfaceModel):
    """The transport solution itself, tabulated by Monte Carlo (:mod:`faceskin.synth.transport`) and shipped.

    A normal beam into a half-space with an isotropic phase function under a
    smooth boundary, ``eta`` = 1.3: ring-averaged profiles over 80 geometric
    rings from 0.002 to 200 mean free paths for 28 albedos from 0.3 to 0.999
    (1M paths each); log-log in ``r`` and linear in the albedo between them;
    the total through ``(0, 0)``, the table and ``(1, 1)`` by a monotone
    cubic. What the virtual world's subsurface is made of; not one of the
    fit's defaults.
    """

    name = "transport"
    reference = "faceskin.synth.transport (analogue Monte Carlo; checked against Chandrasekhar's H and volpath)"

    def __init__(self, path=TRANSPORT_TABLE):
        self.path = str(path)

    def _table(self, eta) -> ProfileTable:
        table, table_eta = _transport_table(self.path)
        e = _scalar_eta(eta)
        if abs(e - table_eta) > 1e-9:
            raise InputError(f"the transport table {self.path} is for eta = {table_eta}, not {e}")
        return table

    def total_reflectance(self, alpha_prime, eta=ETA_SKIN) -> np.ndarray:
        ap = dipole.check_alpha_prime(alpha_prime)
        t = self._table(eta)
        return PchipInterpolator(np.r_[0.0, t.rho, 1.0], np.r_[0.0, t.total, 1.0])(ap)

    def profile(self, r_mm, sigma_s_prime, sigma_a, eta=ETA_SKIN) -> np.ndarray:
        r, s, a, st = _profile_arguments(r_mm, sigma_s_prime, sigma_a)
        t = self._table(eta)
        return st * st * _lookup(t, s / st, r * st)


# ------------------------------------------------------------------------------------------------ the registry ---
_MODELS: dict[str, SubsurfaceModel] = {"dipole": ClassicalDipole(), "pbd": PhotonBeamDiffusion(),
                                       "transport": TabulatedTransport()}


def names() -> tuple[str, ...]:
    """The subsurface models by name, the paper's (``"dipole"``) first."""
    return tuple(_MODELS)


def get(name: str) -> SubsurfaceModel:
    """The model called ``name`` (one of :func:`names`); InputError naming the choices otherwise."""
    try:
        return _MODELS[name]
    except (KeyError, TypeError):
        raise InputError(f"unknown subsurface model {name!r}; choose one of {names()}") from None


def check_weighting(weighting) -> str:
    """``weighting`` if it is one of :data:`WEIGHTINGS`; InputError naming the choices otherwise."""
    if weighting not in WEIGHTINGS:
        raise InputError(f"weighting must be one of {WEIGHTINGS}, got {weighting!r}")
    return weighting


def weighting_scale(eta=ETA_SKIN, weighting: str = "paper") -> float:
    """The angle-free part of ``W / W_paper`` (:func:`directional_weight`): 1, or ``1 / (1 - F_dr,ext)``.

    What the integrators, which apply the paper's ``Ft Ft / pi``, multiply
    the subsurface term by for ``weighting``; an albedo estimated under the
    paper's weighting is divided by it. The ``"angular"`` weighting's factors
    ``a`` and ``b`` (:mod:`faceskin.model.angular`) come on top.
    """
    check_weighting(weighting)
    return 1.0 if weighting == "paper" else 1.0 / (1.0 - diffuse_fresnel_reflectance_exact(eta, inside=False))


def directional_weight(cos_i, cos_o, eta=ETA_SKIN, weighting: str = "paper", alpha_prime=None) -> np.ndarray:
    """``W(wi, wo)``, the factor of ``∫ Rd(r) E dA`` in the exitant radiance (module docstring), sr^-1.

    ``"paper"``: ``Ft(cos_i) Ft(cos_o) / pi``; ``"normalized"``: the same over
    ``c = 1 - F_dr,ext(eta)``, so that under uniform light of radiance 1 the
    exitant radiance is ``Ft(cos_o) Rd``: the light that entered leaves in the
    fraction ``Rd``, as the profile defines it; ``"angular"``: the normalised
    form times ``a(alpha', cos_i) b(alpha', cos_o)`` (:mod:`faceskin.model.angular`),
    which needs ``alpha_prime`` (broadcast against the cosines).
    """
    check_weighting(weighting)
    w = fresnel_transmittance(cos_i, eta) * fresnel_transmittance(cos_o, eta) / math.pi * weighting_scale(eta, weighting)
    if weighting == "angular":
        if alpha_prime is None:
            raise InputError("the 'angular' weighting needs alpha_prime (the reduced albedo)")
        w = w * angular.incidence_gain(alpha_prime, cos_i, eta) * angular.exit_shape(alpha_prime, cos_o, eta)
    return w


def angular_albedo(estimate, subsurface: str, eta=ETA_SKIN, *, iterations: int = 4) -> np.ndarray:
    """The diffuse reflectance ``Rd`` under the ``"angular"`` weighting of an albedo ``estimate`` made without it.

    An albedo estimated from a dome's lights under the normalised weighting
    sees ``Rd`` times the incidence gain averaged over the lights; to first
    order (lights uniform over the hemisphere) ``Rd a_mean(alpha'(Rd))`` with
    :func:`faceskin.model.angular.mean_incidence_gain`. Solved by fixed-point
    iteration (the gain's mean varies slowly with ``Rd``: 4 steps reach 1e-5).
    """
    model = get(subsurface)
    a = as_real(estimate, "estimate")
    top = model.largest_rd(eta)
    rd = np.clip(a, 0.0, top)
    for _ in range(int(iterations)):
        gain = angular.mean_incidence_gain(model.reduced_albedo_clipped(rd, eta), eta)
        rd = np.clip(a / gain, 0.0, top)
    return rd
