"""Simulated sensors: the dome cameras' imagers (bracketed exposures merged to HDR)
and the contact scattering sensor (PAPER.md §2, §5).

Camera imager
-------------
Radiance ``L`` (linear, the renderer's units) becomes electrons
``e = L * exposure * electrons_per_unit``; shot noise is Poisson (drawn
exactly below ``POISSON_EXACT_BELOW`` expected electrons, by its Gaussian
limit ``N(lambda, lambda)`` above, where the two differ by less than the
quantisation step), read noise Gaussian (``read_noise_e`` electrons RMS), the well clips at ``full_well_e``,
and a ``bits``-bit ADC quantises ``e / gain`` with ``gain = full_well_e /
(2^bits - 1)`` electrons per count. Each (camera, light) image is taken at
every exposure of ``exposures`` and merged (Debevec & Malik 1997 style, with
the weights of an unbiased radiance estimate: a sample's weight is its
exposure time, i.e. its electron count's inverse relative variance under shot
noise, and saturated samples get weight 0). Pixels saturated in every
exposure are flagged; their merged value is the saturation level of the
shortest exposure (a lower bound), so a fitter must drop them. The
arithmetic runs in serial numba kernels (the virtual dome calls them on its
writer thread beside the renderer's parallel kernels); the random draws are
numpy's, in a fixed order, so a seed gives the same bytes.

Contact sensor
--------------
One source fibre and ``N_FIBRES = 28`` detector fibres in a line at
distances ``FIBRE_DISTANCES_MM`` (0.6 to 7.62 mm, 0.26 mm pitch: the pitch of
a 250 um fibre bundle; the paper gives the count, not the layout). The
reading at a fibre is the dipole profile ``Rd(r)`` (mm^-2) of the skin under
the sensor, averaged over the fibre's core (``FIBRE_CORE_MM`` diameter),
with multiplicative noise (HDR imaging of the fibre ends: 23 bracketed
exposures in the paper, hence a small relative error) and an additive floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from faceskin.errors import InputError
from faceskin.model.dipole import coefficients_from_rd_translucency, radial_profile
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
    def saturation_radiance(self) -> float:
        """Radiance that fills the well at the shortest exposure."""
        return self.full_well_e / (self.electrons_per_unit * min(self.exposures))


@numba.njit(cache=True, nogil=True)
def _electrons_mean_kernel(radiance, scale, lam, small):
    """``lam = max(L, 0) * scale`` (float32, flat), ``small[i]`` where ``0 < lam < POISSON_EXACT_BELOW``.

    Returns the number of small pixels. The product is numpy's
    ``(np.clip(L, 0, None) * scale).astype(np.float32)``: in float32 for
    float32 ``L`` (``scale`` float32), in float64 then rounded for float64.
    """
    n = radiance.size
    n_small = 0
    for i in range(n):
        v = radiance[i]
        if not v > 0.0:
            v = 0.0
        lv = np.float32(v * scale)  # float32 data: the float32 product (exact in float64, then rounded)
        lam[i] = lv
        s = lv > np.float32(0.0) and lv < np.float32(POISSON_EXACT_BELOW)
        small[i] = s
        n_small += 1 if s else 0
    return n_small


@numba.njit(cache=True, nogil=True)
def _small_indices(small, n_small, lam):
    """Flat indices of the small pixels in order, and their ``lam``."""
    idx = np.empty(n_small, dtype=np.int64)
    vals = np.empty(n_small, dtype=np.float32)
    k = 0
    for i in range(small.size):
        if small[i]:
            idx[k] = i
            vals[k] = lam[i]
            k += 1
    return idx, vals


@numba.njit(cache=True, nogil=True)
def _counts_kernel(lam, z, read_var, idx, poisson, z_small, read_noise, full_well, gain, sat_level, counts, sat):
    """Electrons -> clipped well -> ADC counts (float32 steps of :func:`expose`, numpy's order)."""
    n = lam.size
    for i in range(n):
        lv = lam[i]
        e = lv + z[i] * np.sqrt(lv + read_var)
        lam[i] = e  # lam now holds the electrons
    for k in range(idx.size):
        lam[idx[k]] = np.float32(poisson[k]) + z_small[k] * read_noise
    for i in range(n):
        e = lam[i]
        e = e if e > np.float32(0.0) else np.float32(0.0)
        e = e if e < full_well else full_well
        c = np.uint16(np.floor(e / gain + np.float32(0.5)))
        counts[i] = c
        sat[i] = c >= sat_level


def expose(radiance: np.ndarray, exposure: float, imager: ImagerModel, rng: np.random.Generator):
    """One exposure: counts (uint16 array like ``radiance``) and a saturation mask.

    The random draws, in order: one float32 standard normal per value (shot
    noise ``N(lam, lam)`` and read noise in one Gaussian), then where ``0 < lam
    < POISSON_EXACT_BELOW`` an exact Poisson draw and a float32 standard
    normal (read noise) per such value; the arithmetic is float32.
    """
    r = np.asarray(radiance)
    single = r.dtype == np.float32
    r = np.ascontiguousarray(r, dtype=np.float32 if single else np.float64)
    shape = r.shape
    r = r.reshape(-1)
    lam = np.empty(r.size, dtype=np.float32)
    small = np.empty(r.size, dtype=np.bool_)
    scale = exposure * imager.electrons_per_unit
    n_small = _electrons_mean_kernel(r, np.float32(scale) if single else np.float64(scale), lam, small)
    z = rng.standard_normal(size=shape, dtype=np.float32).reshape(-1)
    idx, lam_small = _small_indices(small, n_small, lam)
    if n_small:
        pois = rng.poisson(lam_small)
        z_small = rng.standard_normal(n_small, dtype=np.float32)
    else:
        pois, z_small = np.empty(0, dtype=np.int64), np.empty(0, dtype=np.float32)
    counts = np.empty(r.size, dtype=np.uint16)
    sat = np.empty(r.size, dtype=np.bool_)
    _counts_kernel(lam, z, np.float32(imager.read_noise_e ** 2), idx, pois, z_small, np.float32(imager.read_noise_e),
                   np.float32(imager.full_well_e), np.float32(imager.gain), np.uint16((2 ** imager.bits - 1) - 1),
                   counts, sat)
    return counts.reshape(shape), sat.reshape(shape)


@numba.njit(cache=True, nogil=True)
def _merge_kernel(counts, saturated, exposures, gain, electrons_per_unit, saturation_radiance, merged, all_sat):
    """float64 weighted merge of :func:`merge_hdr` (same steps and order), float32 out."""
    n = counts.shape[1]
    for i in range(n):
        num = 0.0
        den = 0.0
        for k in range(counts.shape[0]):
            t = exposures[k]
            w = 0.0 if saturated[k, i] else t
            num += w * (np.float64(counts[k, i]) * gain / (t * electrons_per_unit))
            den += w
        a = den <= 0.0
        all_sat[i] = a
        merged[i] = np.float32(saturation_radiance if a else num / den)


def merge_hdr(counts: list[np.ndarray], saturated: list[np.ndarray], imager: ImagerModel):
    """Merge bracketed exposures into linear radiance; returns ``(radiance float32, all_saturated bool)``.

    ``L = sum_k w_k c_k gain / (t_k e_per_unit) / sum_k w_k`` with ``w_k = t_k``
    (0 where exposure ``k`` saturated), in float64; pixels saturated in every
    exposure get ``imager.saturation_radiance``.
    """
    shape = np.shape(counts[0])
    c = np.stack([np.asarray(x).reshape(-1) for x in counts]).astype(np.uint16, copy=False)
    s = np.stack([np.asarray(x, dtype=bool).reshape(-1) for x in saturated])
    merged = np.empty(c.shape[1], dtype=np.float32)
    all_sat = np.empty(c.shape[1], dtype=np.bool_)
    _merge_kernel(c, s, np.asarray(imager.exposures[:len(counts)], dtype=np.float64), float(imager.gain),
                  float(imager.electrons_per_unit), float(imager.saturation_radiance), merged, all_sat)
    return merged.reshape(shape), all_sat.reshape(shape)


def photograph(radiance: np.ndarray, imager: ImagerModel, rng: np.random.Generator):
    """Bracketed exposures of one image, merged: ``(hdr (H, W, 3) float32, saturated (H, W) bool)``."""
    counts, sats = [], []
    for t in imager.exposures:
        c, s = expose(radiance, t, imager, rng)
        counts.append(c)
        sats.append(s)
    hdr, all_sat = merge_hdr(counts, sats, imager)
    return hdr, all_sat.any(axis=-1) if all_sat.ndim == 3 else all_sat


def contact_profile(rd: np.ndarray, translucency_mm: np.ndarray, *, eta: float = ETA_SKIN,
                    distances_mm: np.ndarray = FIBRE_DISTANCES_MM, noise: float = 0.01,
                    floor: float = 1e-6, rng: np.random.Generator | None = None) -> np.ndarray:
    """Simulated contact-sensor reading (N_FIBRES, 3) of skin with albedo ``rd`` and translucency (RGB).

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
    ssp, sa = coefficients_from_rd_translucency(rd, tr, eta)
    x, w = np.polynomial.legendre.leggauss(5)
    r = np.asarray(distances_mm, dtype=np.float64)[:, None] + 0.5 * FIBRE_CORE_MM * x[None]
    prof = np.einsum("nk,nkc->nc", np.broadcast_to(w / 2.0, r.shape),
                     radial_profile(r[..., None], ssp[None, None], sa[None, None], eta))
    if rng is None:
        return prof
    return (prof * (1.0 + noise * rng.standard_normal(prof.shape))
            + floor * prof.max(axis=0, keepdims=True) * rng.standard_normal(prof.shape))
