"""How the subsurface light of a half-space depends on the directions: incidence gain and exit shape.

Diffusion theory, and with it the paper's Eq. 2, makes the subsurface radiance
separable with the Fresnel transmittances as its only angular factors,
``L_o = Ft(wi) Ft(wo) / pi * ∫ Rd(r) E dA`` (or over ``c pi``, the normalised
form of :func:`faceskin.model.bssrdf.directional_weight`). Transport is not:

* the incidence gain ``a(rho, mu_i) = Rd(rho, mu_i) / Rd(rho, 1)``: a beam
  refracted at a grazing angle runs shallower, so more of the light that
  entered re-emerges (Monte Carlo, :func:`faceskin.synth.transport.tabulate_angular`:
  +4 % at 70 deg for ``alpha' = 0.99``, +16 % for 0.7);
* the exit shape ``b(rho, mu_o)``: the exitant radiance relative to
  ``Ft(mu_o)``, normalised so that ``2 ∫ Ft(mu) b(mu) mu dmu = 1 - F_dr,ext``
  (the light leaves in the same total): 1-6 % above 1 at 70 deg and 1-7 %
  below it at normal exit for skin's albedos (0.995-0.7)
  (``benchmarks/dipole_vs_volpath.py`` measured the same against Mitsuba's volpath).

The ``"angular"`` weighting is their product,
``W = Ft(mu_i) a(rho_i, mu_i) Ft(mu_o) b(rho_o, mu_o) / (c pi)``, each factor
taken with the reduced albedo ``rho = alpha'`` where the light enters or
leaves: it gives the exact total at every incidence and the exact exit
distribution of a normal beam, for a homogeneous half-space with an
isotropic phase function and ``eta`` = 1.3. The product form is not exactly
reciprocal: at 70 deg the Monte Carlo incidence gain exceeds the exit
shape's ratio ``b(mu) / b(1)`` by 0.1 % (``alpha'`` 0.99) to 4 % (0.7),
which a symmetric separable factor cannot hold.

Both factors come from one shipped table (``data/transport_angular_eta1.3.npz``,
28 albedos from 0.3 to 0.999, nine incidence cosines, 4e5 paths each):
the gain is interpolated linearly in ``log(1 - rho)`` and ``mu_i`` (held
constant outside the table), the exit shape is a quadratic in ``mu_o``
fitted per albedo to 32 bins (weighted least squares, then normalised).

>>> round(float(incidence_gain(0.95, 1.0)), 6)
1.0
>>> bool(incidence_gain(0.95, 0.34) > 1.0)
True
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np

from faceskin.errors import FileFormatError, InputError
from faceskin.model import dipole
from faceskin.model.checks import as_real
from faceskin.model.fresnel import ETA_SKIN, fresnel_transmittance
from faceskin.model.tables import read_table

__all__ = ["ANGULAR_TABLE", "AngularTable", "IncidenceGain", "exit_shape", "incidence_gain", "load_table", "mean_incidence_gain",
           "sample_factors"]

ANGULAR_TABLE = Path(__file__).with_name("data") / "transport_angular_eta1.3.npz"
"""The shipped angular Monte Carlo table (``python -m faceskin.synth.transport OUT --angular`` writes it)."""

_MU = np.linspace(0.0, 1.0, 2001)  # quadrature nodes on [0, 1] for the exit shape's normalisation


@dataclass(frozen=True)
class AngularTable:
    """The angular factors' nodes (module docstring).

    Attributes
    ----------
    x : (n,) float64
        ``log(1 - rho)`` of the tabulated albedos, increasing.
    cos_i : (m,) float64
        Incidence cosines, increasing, the last 1.
    gain : (n, m) float64
        ``a(rho, cos_i)``; 1 at ``cos_i = 1``.
    exit_coeffs : (n, 3) float64
        ``b(rho, mu) = c0 + c1 mu + c2 mu^2``.
    mean_gain : (n,) float64
        The gain's mean over light uniform from the hemisphere (:func:`mean_incidence_gain`).
    eta : float
    """

    x: np.ndarray
    cos_i: np.ndarray
    gain: np.ndarray
    exit_coeffs: np.ndarray
    mean_gain: np.ndarray
    eta: float


def _exit_coefficients(edges: np.ndarray, fraction: np.ndarray, eta: float) -> np.ndarray:
    """The normalised quadratic exit shape of one albedo from its exit-cosine histogram."""
    ft_mu = fresnel_transmittance(_MU, eta) * _MU
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (ft_mu[1:] + ft_mu[:-1]) * np.diff(_MU))])
    pred = np.diff(np.interp(edges, _MU, cum))
    pred /= pred.sum()
    g = (fraction / fraction.sum()) / pred
    centres = 0.5 * (edges[1:] + edges[:-1])
    c2, c1, c0 = np.polyfit(centres, g, 2, w=np.sqrt(np.maximum(fraction, 1e-12)))
    norm = np.trapezoid((c0 + c1 * _MU + c2 * _MU ** 2) * ft_mu, _MU) / np.trapezoid(ft_mu, _MU)
    return np.array([c0, c1, c2]) / norm


@functools.lru_cache(maxsize=2)
def load_table(path=ANGULAR_TABLE) -> AngularTable:
    """The angular table at ``path``; FileFormatError naming the file if it is not one."""
    path = str(path)
    d = read_table(path, "angular transport table", ("rho", "cos_i", "total", "cos_edges", "angle_fraction", "eta"))
    rho, cos_i, total, edges, frac = d["rho"], d["cos_i"], d["total"], d["cos_edges"], d["angle_fraction"]
    eta = float(d["eta"])
    if (total.shape != (rho.size, cos_i.size) or frac.shape != (rho.size, edges.size - 1) or cos_i[-1] != 1.0
            or np.any(np.diff(rho) <= 0) or np.any(np.diff(cos_i) <= 0) or not np.all(total > 0)):
        raise FileFormatError(path, "angular transport table: inconsistent shapes or values")
    coeffs = np.array([_exit_coefficients(edges, f, eta) for f in frac])
    gain = total / total[:, -1:]
    # the gain is linear in each row, so its hemispherical mean interpolates as the rows' means do
    w = fresnel_transmittance(_MU, eta) * _MU
    rows = np.array([np.interp(np.maximum(_MU, cos_i[0]), cos_i, g) for g in gain])
    mean = np.trapezoid(rows * w, _MU, axis=1) / np.trapezoid(w, _MU)
    return AngularTable(x=np.log1p(-rho), cos_i=cos_i, gain=gain, exit_coeffs=coeffs, mean_gain=mean, eta=eta)


def _table(eta) -> AngularTable:
    t = load_table()
    e = float(eta)
    if abs(e - t.eta) > 1e-9:
        raise InputError(f"the angular transport table {ANGULAR_TABLE} is for eta = {t.eta}, not {e}")
    return t


def _albedo_weights(t: AngularTable, alpha_prime: np.ndarray):
    """Indices and weights of linear interpolation in ``log(1 - alpha')``, clamped to the table."""
    x = np.clip(np.log1p(-np.minimum(alpha_prime, 1.0 - 1e-12)), t.x[-1], t.x[0])
    # t.x decreases with rho: search on the reversed, increasing axis
    xr = t.x[::-1]
    k = np.clip(np.searchsorted(xr, x) - 1, 0, xr.size - 2)
    f = (x - xr[k]) / (xr[k + 1] - xr[k])
    n = t.x.size
    return n - 1 - k, n - 2 - k, f  # rows of xr[k] and xr[k + 1] in the table's order


def incidence_gain(alpha_prime, cos_i, eta=ETA_SKIN) -> np.ndarray:
    """``a(alpha', mu_i)``: the entered light's re-emerging fraction at incidence ``mu_i`` over its value at normal.

    Broadcasts ``alpha_prime`` (in [0, 1]) against ``cos_i`` (clipped to the
    table's cosines, 0.05 ... 1).
    """
    ap = dipole.check_alpha_prime(alpha_prime)
    mu = as_real(cos_i, "cos_i")
    ap, mu = np.broadcast_arrays(ap, mu)
    return IncidenceGain(ap[..., None], eta)(mu)[..., 0]  # one channel: the kernel's interpolation, once


class IncidenceGain:
    """:func:`incidence_gain` of fixed albedos at many incidences: the albedo interpolation found once.

    ``alpha_prime`` (N, 3) (or any shape ``S``); calling the object with ``cos_i`` of shape ``S[:-1]``
    (one cosine per point, broadcast over its channels) gives ``a`` of shape ``S``, equal to
    ``incidence_gain(alpha_prime, cos_i[..., None])`` (a renderer's loop over light samples: the
    albedo's table search is light independent).
    """

    def __init__(self, alpha_prime, eta=ETA_SKIN):
        ap = dipole.check_alpha_prime(alpha_prime)
        if ap.ndim < 1:
            raise InputError("IncidenceGain needs albedos with a channel axis, e.g. (N, 3)")
        self.table = _table(eta)
        r0, r1, f = _albedo_weights(self.table, ap)
        self.shape = ap.shape
        self._r0 = np.ascontiguousarray(r0.reshape(-1, ap.shape[-1]), dtype=np.int64)
        self._r1 = np.ascontiguousarray(r1.reshape(-1, ap.shape[-1]), dtype=np.int64)
        self._f = np.ascontiguousarray(f.reshape(-1, ap.shape[-1]), dtype=np.float64)

    def __call__(self, cos_i) -> np.ndarray:
        mu = np.ascontiguousarray(np.broadcast_to(as_real(cos_i, "cos_i"), self.shape[:-1]), dtype=np.float64)
        out = np.empty(self._f.shape)
        _gain_kernel(self._r0, self._r1, self._f, mu.reshape(-1), np.ascontiguousarray(self.table.gain),
                     np.ascontiguousarray(self.table.cos_i), out)
        return out.reshape(self.shape)


@numba.njit(cache=True, nogil=True)
def _gain_kernel(r0, r1, f, mu, gain, cos_nodes, out):  # pragma: no cover - numba kernel
    """``out[q, k]``: the gain's rows ``r0``, ``r1`` mixed by ``f``, each linear in ``mu[q]`` (clamped)."""
    m = cos_nodes.shape[0]
    for q in range(mu.shape[0]):
        x = min(max(mu[q], cos_nodes[0]), 1.0)
        t = 0
        while t < m - 2 and cos_nodes[t + 1] < x:
            t += 1
        u = (x - cos_nodes[t]) / (cos_nodes[t + 1] - cos_nodes[t])
        for k in range(f.shape[1]):
            a0 = (1.0 - u) * gain[r0[q, k], t] + u * gain[r0[q, k], t + 1]
            a1 = (1.0 - u) * gain[r1[q, k], t] + u * gain[r1[q, k], t + 1]
            out[q, k] = (1.0 - f[q, k]) * a0 + f[q, k] * a1


def exit_shape(alpha_prime, cos_o, eta=ETA_SKIN) -> np.ndarray:
    """``b(alpha', mu_o)``: the exitant radiance over what ``Ft(mu_o) / (c pi)`` predicts; broadcasts."""
    ap = dipole.check_alpha_prime(alpha_prime)
    mu = np.clip(as_real(cos_o, "cos_o"), 0.0, 1.0)
    ap, mu = np.broadcast_arrays(ap, mu)
    t = _table(eta)
    r0, r1, f = _albedo_weights(t, ap)
    c = (1.0 - f)[..., None] * t.exit_coeffs[r0] + f[..., None] * t.exit_coeffs[r1]
    return c[..., 0] + mu * (c[..., 1] + mu * c[..., 2])


def mean_incidence_gain(alpha_prime, eta=ETA_SKIN) -> np.ndarray:
    """``∫ a(mu) Ft(mu) mu dmu / ∫ Ft(mu) mu dmu``: the gain averaged over light uniform from the hemisphere.

    What an albedo estimated under an angle-free weighting from a dome's
    many lights is, to first order, too high by; the BRDF approximation's
    incidence factor.
    """
    ap = dipole.check_alpha_prime(alpha_prime)
    t = _table(eta)
    r0, r1, f = _albedo_weights(t, ap)
    return (1.0 - f) * t.mean_gain[r0] + f * t.mean_gain[r1]


@numba.njit(cache=True, nogil=True)
def _factors_kernel(gain_rows, exit_rows, cos_nodes, index, cos_i, cos_o, out):  # pragma: no cover - numba kernel
    """``out[q, k] = a_jk(cos_i[q]) b_jk(cos_o[q])``, ``j = index[q]``: the rows already interpolated in albedo."""
    m = cos_nodes.shape[0]
    for q in range(index.shape[0]):
        j = index[q]
        mu = min(max(cos_i[q], cos_nodes[0]), 1.0)
        t = 0
        while t < m - 2 and cos_nodes[t + 1] < mu:
            t += 1
        u = (mu - cos_nodes[t]) / (cos_nodes[t + 1] - cos_nodes[t])
        mo = min(max(cos_o[q], 0.0), 1.0)
        for k in range(3):
            a = (1.0 - u) * gain_rows[j, k, t] + u * gain_rows[j, k, t + 1]
            b = exit_rows[j, k, 0] + mo * (exit_rows[j, k, 1] + mo * exit_rows[j, k, 2])
            out[q, k] = a * b


def sample_factors(alpha_prime, index, cos_i, cos_o, eta=ETA_SKIN) -> np.ndarray:
    """``a(alpha'_j, cos_i) b(alpha'_j, cos_o)`` (M, 3) for samples ``q`` of points ``j = index[q]``.

    ``alpha_prime`` (n, 3) per point and channel; the same values as
    :func:`incidence_gain` times :func:`exit_shape`, with the albedo
    interpolation done once per point (a lumitexel's many samples share it).
    """
    ap = dipole.check_alpha_prime(alpha_prime)
    if ap.ndim != 2 or ap.shape[1] != 3:
        raise InputError(f"alpha_prime must have shape (n, 3), got {ap.shape}")
    idx = np.ascontiguousarray(index, dtype=np.int64)
    ci = np.ascontiguousarray(cos_i, dtype=np.float64)
    co = np.ascontiguousarray(cos_o, dtype=np.float64)
    if not (idx.shape == ci.shape == co.shape and idx.ndim == 1):
        raise InputError("index, cos_i and cos_o must be one-dimensional and of one length")
    if idx.size and (idx.min() < 0 or idx.max() >= ap.shape[0]):
        raise InputError(f"index must lie in [0, {ap.shape[0]})")
    t = _table(eta)
    r0, r1, f = _albedo_weights(t, ap)
    gain_rows = (1.0 - f)[..., None] * t.gain[r0] + f[..., None] * t.gain[r1]
    exit_rows = (1.0 - f)[..., None] * t.exit_coeffs[r0] + f[..., None] * t.exit_coeffs[r1]
    out = np.empty((idx.size, 3))
    _factors_kernel(np.ascontiguousarray(gain_rows), np.ascontiguousarray(exit_rows),
                    np.ascontiguousarray(t.cos_i), idx, ci, co, out)
    return out
