"""Per-sample values into pixels: the renderer's box filter, in the order and precision of its images.

A pixel's value is the float64 sum of its samples in sample order, times
``1 / spp``, rounded to float32 (:meth:`faceskin.render.renderer.Renderer.to_images`);
:func:`radiance_kernel` does the same for ``surface + Ft(wo) M`` in one pass
(the virtual dome's path, :meth:`~faceskin.render.renderer.Renderer.shade_radiance`).
"""

from __future__ import annotations

import numba
import numpy as np

from faceskin.model.texture import bilinear_channel, bilinear_weights
from faceskin.render.camera_samples import CHUNK

__all__ = ["radiance_kernel", "splat_kernel"]


@numba.njit(cache=True, nogil=True)
def splat_kernel(pixel, values, out):
    """``out[pixel[i]] += values[i]`` in sample order (float64), as ``numpy.bincount`` with weights."""
    for i in range(pixel.shape[0]):
        p = pixel[i]
        for k in range(values.shape[1]):
            out[p, k] += values[i, k]


@numba.njit(cache=True, nogil=True, parallel=True)
def radiance_kernel(pixel, weight, surface, ft_o, uv, m_tex, m_samples, from_texture, out):
    """``radiance = surface + Ft(wo) M`` splatted into ``out`` (npx, 3) float32, as ``Renderer.to_images`` does it.

    ``pixel`` is sorted (a View's samples are ordered by pixel): each run of
    one pixel's samples is summed in sample order in float64 from 0, scaled
    by ``weight`` and rounded to float32, per component, and the two float32
    images are added -- the arithmetic of ``to_images(view, surface, Ft M,
    brdf).radiance``. ``M`` is the bilinear lookup of ``m_tex`` at ``uv``
    (``from_texture``, as :func:`~faceskin.model.texture.sample_bilinear`) or
    ``m_samples`` (N, 3). Pixels without samples are left as they are.
    """
    n = pixel.shape[0]
    n_chunks = (n + CHUNK - 1) // CHUNK
    h, w = m_tex.shape[0], m_tex.shape[1]
    for c in numba.prange(n_chunks):
        lo = c * CHUNK
        hi = min(n, lo + CHUNK)
        while lo < hi and lo > 0 and pixel[lo] == pixel[lo - 1]:  # a run belongs to the chunk where it starts
            lo += 1
        while hi < n and pixel[hi] == pixel[hi - 1]:
            hi += 1
        i = lo
        while i < hi:
            p = pixel[i]
            s0 = s1 = s2 = 0.0
            t0 = t1 = t2 = 0.0
            while i < hi and pixel[i] == p:
                s0 += surface[i, 0]
                s1 += surface[i, 1]
                s2 += surface[i, 2]
                f = ft_o[i]
                if from_texture:
                    if not (np.isfinite(uv[i, 0] * w - 0.5) and np.isfinite(uv[i, 1] * h - 0.5)):
                        m0 = m1 = m2 = np.nan
                    else:
                        x0, x1, y0, y1, fx, fy = bilinear_weights(h, w, uv[i, 0], uv[i, 1])
                        m0 = bilinear_channel(m_tex, x0, x1, y0, y1, fx, fy, 0)
                        m1 = bilinear_channel(m_tex, x0, x1, y0, y1, fx, fy, 1)
                        m2 = bilinear_channel(m_tex, x0, x1, y0, y1, fx, fy, 2)
                else:
                    m0, m1, m2 = m_samples[i, 0], m_samples[i, 1], m_samples[i, 2]
                t0 += f * m0
                t1 += f * m1
                t2 += f * m2
                i += 1
            out[p, 0] = np.float32(s0 * weight) + np.float32(t0 * weight)
            out[p, 1] = np.float32(s1 * weight) + np.float32(t1 * weight)
            out[p, 2] = np.float32(s2 * weight) + np.float32(t2 * weight)
