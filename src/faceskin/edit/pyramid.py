"""pyrtools' steerable pyramid as cached frequency responses: the same bands and reconstruction, ~15x faster.

Heeger-Bergen matching builds and inverts the pyramid of each channel 5
times; ``pyrtools.pyramids.SteerablePyramidFreq`` recomputes its raised-cosine
and angular masks on every call and works with complex full-plane FFTs
(about 7 s to build and 5 s to reconstruct a 2048^2 channel on the
development machine: 100 s of a 105 s edit). The pyramid is linear, and each
of its bands is a filter followed by an exact crop of the spectrum (the
low-pass masks vanish outside the cropped band), so

    band_b(x) = IDFT_n( R_b . crop_n(DFT_N x) ),

with ``R_b`` the band's frequency response on its own ``n x n`` grid. The
responses are *read off pyrtools itself*: the DFT of each band of the pyramid
of a unit impulse at texel (0, 0) (whose spectrum is 1). pyrtools' masks form
a tight frame, ``sum_b |R_b|^2 = 1`` (the high-pass, the oriented bands of
every level and the low-pass), and its reconstruction is

    x = IDFT_N( sum_b pad_N( conj(R_b) . DFT_n band_b ) ).

:class:`CachedSteerablePyramid` does both with real FFTs
(``scipy.fft.rfft2`` / ``irfft2``, ``workers`` threads); the responses are
computed once per (size, height) and kept (:func:`cached_pyramid`). The
bands and the reconstruction equal pyrtools' to rounding (the tests compare
them at 1e-12). Sizes must be divisible by ``2^(height + 1)`` (every level
even); others fall back to pyrtools in :func:`faceskin.edit.albedo.match_albedo`.
"""

from __future__ import annotations

import functools

import numpy as np

from faceskin.analysis.histograms import ORDER
from faceskin.errors import InputError

__all__ = ["CachedSteerablePyramid", "cached_pyramid", "supports"]


def supports(size: int, height: int) -> bool:
    """Whether a ``size x size`` map of ``height`` levels suits the cached pyramid (every level even)."""
    return int(size) % (1 << (int(height) + 1)) == 0


class CachedSteerablePyramid:
    """The pyramid of ``size x size`` images, ``height`` levels, order 3, as cached responses (module docstring)."""

    def __init__(self, size: int, height: int):
        import pyrtools as pt
        import scipy.fft as sfft

        self.size, self.height = int(size), int(height)
        if not supports(self.size, self.height):
            raise InputError(f"the cached pyramid needs a size divisible by 2^(height + 1), got {size}, {height}")
        self.keys = (["residual_highpass"] + [(lev, o) for lev in range(self.height) for o in range(ORDER + 1)]
                     + ["residual_lowpass"])
        impulse = np.zeros((self.size, self.size))
        impulse[0, 0] = 1.0
        pyr = pt.pyramids.SteerablePyramidFreq(impulse, height=self.height, order=ORDER)
        self.responses = {k: sfft.rfft2(np.asarray(pyr.pyr_coeffs[k], dtype=np.float64)) for k in self.keys}

    def _rows(self, n: int) -> np.ndarray:
        return np.r_[0:n // 2, self.size - n // 2:self.size]

    def bands(self, image, *, workers: int = 2) -> list[np.ndarray]:
        """The bands of ``image`` in pyrtools' order (high-pass, levels x orientations, low-pass)."""
        import scipy.fft as sfft

        x = np.asarray(image, dtype=np.float64)
        if x.shape != (self.size, self.size):
            raise InputError(f"image {x.shape} does not match the pyramid's {self.size}^2")
        X = sfft.rfft2(x, workers=workers)
        out = []
        for k in self.keys:
            R = self.responses[k]
            n = R.shape[0]
            sub = X if n == self.size else X[self._rows(n)][:, :n // 2 + 1]
            out.append(sfft.irfft2(R * sub, s=(n, n), workers=workers))
        return out

    def reconstruct(self, bands, *, workers: int = 2) -> np.ndarray:
        """The image of ``bands`` (the list :meth:`bands` returns, possibly modified)."""
        import scipy.fft as sfft

        if len(bands) != len(self.keys):
            raise InputError(f"{len(bands)} bands for a pyramid of {len(self.keys)}")
        acc = np.zeros((self.size, self.size // 2 + 1), dtype=np.complex128)
        for k, b in zip(self.keys, bands):
            R = self.responses[k]
            n = R.shape[0]
            Y = np.conj(R) * sfft.rfft2(np.asarray(b, dtype=np.float64), workers=workers)
            if n == self.size:
                acc += Y
            else:
                acc[np.ix_(self._rows(n), np.arange(n // 2 + 1))] += Y
        return sfft.irfft2(acc, s=(self.size, self.size), workers=workers)


@functools.lru_cache(maxsize=4)
def cached_pyramid(size: int, height: int) -> CachedSteerablePyramid:
    """One :class:`CachedSteerablePyramid` per (size, height), kept."""
    return CachedSteerablePyramid(size, height)
