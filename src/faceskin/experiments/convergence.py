"""Converged renders: a render against a brute-force reference of the same scene (issue 17).

The reference of a render made with :class:`~faceskin.render.renderer.RenderOptions` ``options``
(:func:`reference_options`) is the same scene with

* 4 x 4 stratified samples per pixel (``REFERENCE_SPP``; box filter, as the render),
* in the ``"hierarchical"`` mode a hierarchy tolerance ``REFERENCE_EPS_FACTOR`` times smaller,
* in the ``"texture"`` mode (and for the hierarchy's surfels) an irradiance texture twice as fine
  (``REFERENCE_IRRADIANCE_FACTOR``, at most 4096^2), its texels the area means of as many sub-texel
  samples as the render's (``irradiance_supersampling``: sub-texels twice as fine too), and the
  ``"texture"`` mode's sharp and gathered Gaussians chosen in its own texels (``sharp_sigma_texels``,
  ``gather_sigma_texels``; the hierarchical mode's near field over its own sub-texels).

:func:`image_errors` compares the two on *skin pixels* (pixels the reference's face covers at
all): the relative RMSE over all of them, and the worst relative RMSE of a ``block x block``
pixel block (blocks catch what a global RMSE hides: shadow edges, silhouettes). A block's error
is its RMS difference over its own RMS reference radiance, the latter floored at
``BLOCK_FLOOR`` times the image's, so that a block in deep shadow does not divide by ~0; blocks
with fewer than a quarter of their pixels on skin are left out.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from faceskin.errors import InputError
from faceskin.render.renderer import Renderer, RenderOptions
from faceskin.render.subsurface import DEFAULT_EPS

__all__ = ["BLOCK_FLOOR", "REFERENCE_EPS_FACTOR", "REFERENCE_IRRADIANCE_FACTOR", "REFERENCE_SPP", "ImageErrors",
           "convergence_case", "image_errors", "reference_options"]

REFERENCE_SPP = 16
REFERENCE_EPS_FACTOR = 0.25
REFERENCE_IRRADIANCE_FACTOR = 2
BLOCK_FLOOR = 0.25


@dataclass(frozen=True)
class ImageErrors:
    """Relative RMSE of a render against its reference on skin pixels.

    ``worst_at``: (row, col) of the worst block's top-left pixel.
    """

    global_rmse: float
    worst_block: float
    worst_at: tuple
    n_blocks: int


def reference_options(options: RenderOptions, model_size: int) -> RenderOptions:
    """The brute-force reference's options for a render with ``options`` of a model with ``model_size`` maps."""
    irr = options.irradiance_size or min(model_size, 1024)
    eps = options.eps if options.eps is not None else DEFAULT_EPS
    return replace(options, spp=REFERENCE_SPP, adaptive_spp=None, eps=eps * REFERENCE_EPS_FACTOR,
                   irradiance_size=min(REFERENCE_IRRADIANCE_FACTOR * irr, 4096))


def image_errors(image: np.ndarray, reference: np.ndarray, coverage: np.ndarray, *, block: int = 16) -> ImageErrors:
    """Global and worst-block relative RMSE of ``image`` against ``reference`` (module docstring).

    Parameters
    ----------
    image, reference : (H, W, 3) ndarray
        Linear radiance.
    coverage : (H, W) ndarray
        The reference's face coverage; skin pixels are those with coverage > 0.
    block : int, keyword-only
        Block side in pixels.
    """
    image = np.asarray(image, np.float64)
    reference = np.asarray(reference, np.float64)
    if image.shape != reference.shape or image.ndim != 3:
        raise InputError(f"image {image.shape} and reference {reference.shape} must be the same (H, W, 3)")
    skin = np.asarray(coverage) > 0
    if not skin.any():
        raise InputError("no skin pixel in the reference")
    d2 = np.where(skin[..., None], (image - reference) ** 2, 0.0).sum(axis=2)
    r2 = np.where(skin[..., None], reference ** 2, 0.0).sum(axis=2)
    ref_ms = r2[skin].mean()
    global_rmse = float(np.sqrt(d2[skin].mean() / ref_ms))
    h, w = skin.shape
    worst, at, n_blocks = 0.0, (0, 0), 0
    for r0 in range(0, h - block + 1, block):
        for c0 in range(0, w - block + 1, block):
            s = skin[r0:r0 + block, c0:c0 + block]
            k = int(s.sum())
            if 4 * k < block * block:
                continue
            n_blocks += 1
            ms = max(r2[r0:r0 + block, c0:c0 + block][s].mean(), BLOCK_FLOOR ** 2 * ref_ms)
            e = float(np.sqrt(d2[r0:r0 + block, c0:c0 + block][s].mean() / ms))
            if e > worst:
                worst, at = e, (r0, c0)
    return ImageErrors(global_rmse=global_rmse, worst_block=worst, worst_at=at, n_blocks=n_blocks)


def convergence_case(model, camera, lights, options: RenderOptions, *, block: int = 16):
    """Render ``model`` with ``options`` and with :func:`reference_options`; returns ``(errors, render, reference)``."""
    res = Renderer(model, options).render(camera, lights)
    ref = Renderer(model, reference_options(options, model.size)).render(camera, lights)
    return image_errors(res.radiance, ref.radiance, ref.coverage, block=block), res, ref
