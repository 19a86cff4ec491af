"""Simulated sensors: the dome cameras' imagers (bracketed exposures merged to HDR)
and the contact scattering sensor (PAPER.md §2, §5).

Camera imager
-------------
Radiance ``L`` (linear, the renderer's units) becomes electrons
``e = L * exposure * electrons_per_unit``; shot noise is Poisson (drawn
exactly below ``POISSON_EXACT_BELOW`` expected electrons, by its Gaussian
limit ``N(lambda, lambda)`` above, where the two differ by less than the
quantisation step), read noise Gaussian (``read_noise_e`` electrons RMS), the
well clips at ``full_well_e``, and a ``bits``-bit ADC quantises ``e / gain``
with ``gain = full_well_e / (2^bits - 1)`` electrons per count. Each (camera,
light) image is taken at every exposure of ``exposures`` and merged (Debevec
& Malik 1997 style, with the weights of an unbiased radiance estimate: a
sample's weight is its exposure time, i.e. its electron count's inverse
relative variance under shot noise, and saturated samples get weight 0).
Pixels saturated in every exposure are flagged; their merged value is the
saturation level of the shortest exposure (a lower bound), so a fitter must
drop them.

Values that see no light (``L <= 0``: the background, shadowed texels) read
read noise alone, the same distribution in every exposure; with the weights
above their merged value is ``gain * S / (electrons_per_unit * sum_k t_k)``,
``S`` the sum of the exposures' counts. ``S`` is drawn directly, by inversion
of its distribution (the exposures' count distribution ``P(c = k) =
Phi((k + 1/2) gain / sigma) - Phi((k - 1/2) gain / sigma)``, convolved
``len(exposures)`` times; :func:`dark_sum_cdf`): the same distribution as
exposing them, one uniform draw instead of one normal per exposure. The
arithmetic runs in serial numba kernels (the virtual dome calls them from
its writer threads beside the renderer's parallel kernels); the random draws
are numpy's, in the order :func:`photograph` states, so a seed gives the same
bytes.

Contact sensor
--------------
One source fibre and ``N_FIBRES = 28`` detector fibres in a line at
distances ``FIBRE_DISTANCES_MM`` (0.6 to 7.62 mm, 0.26 mm pitch: the pitch of
a 250 um fibre bundle; the paper gives the count, not the layout). The
reading at a fibre is the profile ``Rd(r)`` (mm^-2) of the skin under the
sensor (the subject's subsurface model, :mod:`faceskin.model.bssrdf`), averaged over the fibre's core (``FIBRE_CORE_MM`` diameter),
with multiplicative noise (HDR imaging of the fibre ends: 23 bracketed
exposures in the paper, hence a small relative error) and an additive floor.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numba
import numpy as np
from scipy import special

from faceskin.errors import InputError
from faceskin.model import bssrdf
from faceskin.model.fresnel import ETA_SKIN

N_FIBRES = 28
FIBRE_PITCH_MM = 0.26
FIBRE_DISTANCES_MM = 0.6 + FIBRE_PITCH_MM * np.arange(N_FIBRES)
FIBRE_CORE_MM = 0.2
POISSON_EXACT_BELOW = 50.0


@dataclass(frozen=True)
class ImagerModel:
    """A 12-bit-like camera sensor (see the module docstring)."""

    bits: int = 12
    full_well_e: float = 20000.0
    read_noise_e: float = 6.0
    electrons_per_unit: float = 40000.0  # electrons per unit radiance at exposure 1
    exposures: tuple[float, ...] = (1.0, 1.0 / 16.0)

    @property
    def gain(self) -> float:
        return self.full_well_e / (2 ** self.bits - 1)

    @property
    def saturation_count(self) -> int:
        """ADC count at and above which a sample counts as saturated (one below the top code)."""
        return (2 ** self.bits - 1) - 1

    @property
    def saturation_radiance(self) -> float:
        """Radiance that fills the well at the shortest exposure."""
        return self.full_well_e / (self.electrons_per_unit * min(self.exposures))


@numba.njit(cache=True, nogil=True)
def _lit_values_kernel(radiance, scales, small_below):
    """The lit values of an image and their expected electrons per exposure.

    Returns ``lit`` (flat indices of ``radiance > 0``, in order), ``lam``
    (float32 ``(K, n_lit)``, ``radiance * scales[k]`` in the input's
    precision, then rounded), ``small`` (flat indices into ``lam`` of the
    values with ``0 < lam < small_below``, exposure-major) and their ``lam``.
    """
    n = radiance.size
    n_exp = scales.size
    n_lit = 0
    for i in range(n):
        if radiance[i] > 0.0:
            n_lit += 1
    lit = np.empty(n_lit, dtype=np.int64)
    lam = np.empty((n_exp, n_lit), dtype=np.float32)
    j = 0
    for i in range(n):
        v = radiance[i]
        if v > 0.0:
            lit[j] = i
            for k in range(n_exp):
                lam[k, j] = np.float32(v * scales[k])
            j += 1
    n_small = 0
    for k in range(n_exp):
        for j in range(n_lit):
            lv = lam[k, j]
            if lv > np.float32(0.0) and lv < small_below:
                n_small += 1
    small = np.empty(n_small, dtype=np.int64)
    small_lam = np.empty(n_small, dtype=np.float32)
    m = 0
    for k in range(n_exp):
        for j in range(n_lit):
            lv = lam[k, j]
            if lv > np.float32(0.0) and lv < small_below:
                small[m] = k * n_lit + j
                small_lam[m] = lv
                m += 1
    return lit, lam, small, small_lam


@numba.njit(cache=True, nogil=True)
def _develop_kernel(lit, lam, z, small, poisson, z_small, dark_cdf, u, read_var, read_noise, full_well, gain,
                    gain64, sat_level, exposures, electrons_per_unit, saturation_radiance, n_channels, merged,
                    saturated):
    """Electrons -> clipped well -> ADC counts of every exposure (float32), merged (float64), float32 out.

    Lit values: ``e = lam + z sqrt(lam + read_var)`` (the small ones: their
    Poisson draw plus ``z_small * read_noise``), clipped to ``[0, full_well]``,
    counts ``floor(e / gain + 1/2)``; merged with weights ``t_k`` (0 where
    saturated; ``gain64`` is ``gain`` in float64). Dark values: the count sum ``S`` is the number of entries of
    ``dark_cdf`` at or below their uniform ``u``. ``saturated`` (one flag per
    pixel of ``n_channels`` values, False on entry) is set where a value
    saturated in every exposure.
    """
    n_exp, n_lit = lam.shape
    flat = lam.reshape(-1)
    zf = z.reshape(-1)
    for i in range(flat.size):
        lv = flat[i]
        flat[i] = lv + zf[i] * np.sqrt(lv + read_var)
    for m in range(small.size):
        flat[small[m]] = np.float32(poisson[m]) + z_small[m] * read_noise
    for j in range(n_lit):
        num = 0.0
        den = 0.0
        for k in range(n_exp):
            e = lam[k, j]
            e = e if e > np.float32(0.0) else np.float32(0.0)
            e = e if e < full_well else full_well
            c = np.floor(e / gain + np.float32(0.5))
            if c < sat_level:
                t = exposures[k]
                num += t * (np.float64(c) * gain64 / (t * electrons_per_unit))
                den += t
        a = den <= 0.0
        if a:
            saturated[lit[j] // n_channels] = True
        merged[lit[j]] = np.float32(saturation_radiance if a else num / den)
    dark_scale = gain64 / (electrons_per_unit * exposures.sum())
    last = dark_cdf.size - 1
    d = 0
    j = 0
    for i in range(merged.size):
        if j < n_lit and lit[j] == i:
            j += 1
            continue
        ud = u[d]
        d += 1
        s = 0
        for q in range(last):  # branch-free: the table is a dozen entries
            s += 1 if dark_cdf[q] <= ud else 0
        merged[i] = np.float32(s * dark_scale)


def dark_sum_cdf(imager: ImagerModel) -> np.ndarray:
    """CDF of the summed counts ``S`` of a value that sees no light, over all exposures (float64).

    One exposure's count is ``c = floor(max(0, sigma z) / gain + 1/2)``: ``P(c
    = 0) = Phi(gain / (2 sigma))``, ``P(c = k) = Phi((k + 1/2) gain / sigma) -
    Phi((k - 1/2) gain / sigma)``, carried to where the tail is below 1e-18;
    ``S`` is the sum of ``len(exposures)`` independent such counts. The last
    entry is 1 exactly.
    """
    return _dark_sum_cdf(imager.read_noise_e, imager.gain, len(imager.exposures), imager.saturation_count)


@functools.lru_cache(maxsize=8)
def _dark_sum_cdf(sigma: float, gain: float, n_exposures: int, sat_level: int) -> np.ndarray:
    if sigma <= 0:
        pmf = np.array([1.0])
    else:
        k_max = int(np.ceil((9.0 * sigma) / gain)) + 1  # Phi(-9) ~ 1e-19
        if k_max >= sat_level:
            raise InputError(f"imager read noise {sigma} e- reaches the saturation level: dark pixels would clip")
        edges = (np.arange(k_max + 1) + 0.5) * gain / sigma
        upper = special.ndtr(edges)
        pmf = np.diff(np.concatenate([[0.0], upper]))
        pmf[-1] += special.ndtr(-edges[-1])  # the far tail onto the last count
    total = np.array([1.0])
    for _ in range(n_exposures):
        total = np.convolve(total, pmf)
    cdf = np.cumsum(total)
    cdf /= cdf[-1]
    cdf[-1] = 1.0
    cdf.setflags(write=False)
    return cdf


def photograph(radiance: np.ndarray, imager: ImagerModel, rng: np.random.Generator):
    """Bracketed exposures of one image, merged: ``(hdr (H, W, 3) float32, saturated (H, W) bool)``.

    The random draws, in order: a float32 standard normal per lit value
    (``radiance > 0``) and exposure, exposure-major (shot noise ``N(lam,
    lam)`` and read noise in one Gaussian); where ``0 < lam <
    POISSON_EXACT_BELOW``, exposure-major, an exact Poisson draw each, then a
    float32 standard normal each (their read noise); then a float64 uniform
    per dark value (its count sum, see the module docstring). The
    arithmetic is float32 to the counts, float64 in the merge. NaN reads as
    dark.
    """
    r = np.asarray(radiance)
    single = r.dtype == np.float32
    r = np.ascontiguousarray(r, dtype=np.float32 if single else np.float64)
    shape = r.shape
    r = r.reshape(-1)
    exposures = np.asarray(imager.exposures, dtype=np.float64)
    scales = exposures * imager.electrons_per_unit
    lit, lam, small, small_lam = _lit_values_kernel(r, scales.astype(np.float32) if single else scales,
                                                    np.float32(POISSON_EXACT_BELOW))
    z = rng.standard_normal(size=lam.shape, dtype=np.float32)
    if small.size:
        pois = rng.poisson(small_lam)
        z_small = rng.standard_normal(small.size, dtype=np.float32)
    else:
        pois, z_small = np.empty(0, dtype=np.int64), np.empty(0, dtype=np.float32)
    u = rng.random(r.size - lit.size)
    merged = np.empty(r.size, dtype=np.float32)
    n_channels = shape[-1] if len(shape) == 3 else 1
    saturated = np.zeros(r.size // n_channels, dtype=np.bool_)
    _develop_kernel(lit, lam, z, small, pois, z_small, dark_sum_cdf(imager), u, np.float32(imager.read_noise_e ** 2),
                    np.float32(imager.read_noise_e), np.float32(imager.full_well_e), np.float32(imager.gain),
                    float(imager.gain), np.float32(imager.saturation_count), exposures, float(imager.electrons_per_unit),
                    float(imager.saturation_radiance), n_channels, merged, saturated)
    return merged.reshape(shape), saturated.reshape(shape[:2] if len(shape) == 3 else shape)


def contact_profile(rd: np.ndarray, translucency_mm: np.ndarray, *, eta: float = ETA_SKIN,
                    distances_mm: np.ndarray = FIBRE_DISTANCES_MM, noise: float = 0.01,
                    floor: float = 1e-6, rng: np.random.Generator | None = None,
                    subsurface: str = "dipole") -> np.ndarray:
    """Simulated contact-sensor reading (N_FIBRES, 3) of skin with albedo ``rd`` and translucency (RGB).

    ``subsurface`` names the model (:mod:`faceskin.model.bssrdf`) whose maps
    ``rd`` and ``translucency_mm`` are and whose profile the fibres read: the
    subject's own (``"transport"`` for the virtual world's ground truth).

    The profile is averaged over each fibre's core (5-point Gauss-Legendre in
    the radial direction across the core diameter), then perturbed by
    multiplicative Gaussian noise of relative size ``noise`` and an additive
    Gaussian floor of standard deviation ``floor`` times the channel's
    largest reading (the HDR imaging's dynamic range; values may come out
    <= 0 at the far fibres, which a fit must skip).
    """
    rd = np.asarray(rd, dtype=np.float64).reshape(3)
    tr = np.asarray(translucency_mm, dtype=np.float64).reshape(3)
    if np.any(~np.isfinite(rd)) or np.any((rd <= 0) | (rd >= 1)) or np.any(tr <= 0):
        raise InputError(f"contact_profile needs 0 < Rd < 1 and translucency > 0, got {rd}, {tr}")
    model = bssrdf.get(subsurface)
    ssp, sa = model.coefficients_from_rd_translucency(rd, tr, eta)
    x, w = np.polynomial.legendre.leggauss(5)
    r = np.asarray(distances_mm, dtype=np.float64)[:, None] + 0.5 * FIBRE_CORE_MM * x[None]
    prof = np.einsum("nk,nkc->nc", np.broadcast_to(w / 2.0, r.shape),
                     model.profile(r[..., None], ssp[None, None], sa[None, None], eta))
    if rng is None:
        return prof
    return (prof * (1.0 + noise * rng.standard_normal(prof.shape))
            + floor * prof.max(axis=0, keepdims=True) * rng.standard_normal(prof.shape))
