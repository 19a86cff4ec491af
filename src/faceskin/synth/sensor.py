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
shortest exposure (a lower bound), so a fitter must drop them.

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

import numpy as np

from faceskin.errors import InputError
from faceskin.model.dipole import coefficients_from_rd_translucency, radial_profile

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


def expose(radiance: np.ndarray, exposure: float, imager: ImagerModel, rng: np.random.Generator):
    """One exposure: counts (uint16 array like ``radiance``) and a saturation mask."""
    lam = (np.clip(radiance, 0.0, None) * (exposure * imager.electrons_per_unit)).astype(np.float32)
    # shot noise N(lam, lam) and read noise in one Gaussian draw; exact Poisson where lam is small
    z = rng.standard_normal(size=lam.shape, dtype=np.float32)
    electrons = lam + z * np.sqrt(lam + np.float32(imager.read_noise_e ** 2))
    small = np.nonzero((lam > 0) & (lam < POISSON_EXACT_BELOW))
    if small[0].size:
        electrons[small] = (rng.poisson(lam[small]).astype(np.float32)
                            + rng.standard_normal(small[0].size, dtype=np.float32) * np.float32(imager.read_noise_e))
    electrons = np.clip(electrons, 0.0, imager.full_well_e)
    counts = np.floor(electrons / imager.gain + 0.5).astype(np.uint16)
    return counts, counts >= (2 ** imager.bits - 1) - 1


def merge_hdr(counts: list[np.ndarray], saturated: list[np.ndarray], imager: ImagerModel):
    """Merge bracketed exposures into linear radiance; returns ``(radiance float32, all_saturated bool)``."""
    num = np.zeros(counts[0].shape, dtype=np.float64)
    den = np.zeros_like(num)
    for c, s, t in zip(counts, saturated, imager.exposures):
        w = np.where(s, 0.0, t)
        num += w * (c.astype(np.float64) * imager.gain / (t * imager.electrons_per_unit))
        den += w
    all_sat = den <= 0.0
    merged = np.where(all_sat, imager.saturation_radiance, num / np.where(all_sat, 1.0, den))
    return merged.astype(np.float32), all_sat


def photograph(radiance: np.ndarray, imager: ImagerModel, rng: np.random.Generator):
    """Bracketed exposures of one image, merged: ``(hdr (H, W, 3) float32, saturated (H, W) bool)``."""
    counts, sats = [], []
    for t in imager.exposures:
        c, s = expose(radiance, t, imager, rng)
        counts.append(c)
        sats.append(s)
    hdr, all_sat = merge_hdr(counts, sats, imager)
    return hdr, all_sat.any(axis=-1) if all_sat.ndim == 3 else all_sat


def contact_profile(rd: np.ndarray, translucency_mm: np.ndarray, *, eta: float = 1.3,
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
