"""uv seams do not show: an ICT head (two islands, seams on the scalp and the neck) in texture-space diffusion."""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.render.cameras import default_camera, light_from_text
from faceskin.render.renderer import Renderer, RenderOptions
from faceskin.synth.subject import make_subject
from faceskin.synth.traits import Traits

SIZE = 128


def test_texture_diffusion_draws_no_dark_line_along_uv_seams():
    """Pixels within 2 texels of a chart's edge against the rest, texture-space diffusion over the BRDF mode.

    Both modes see the same irradiance; the BRDF mode has no seams (it looks
    nothing up across texels). Measured: the 5th percentile of the ratio on
    seam pixels is 0.95 of the rest's median (0.65 before the lookup read
    gutter-filled texels); bound 0.85.
    """
    m = make_subject(Traits(), seed=0, size=SIZE, shape="ict:0", subsurface="transport", surface="oil")
    cam = default_camera(m, 160, eye=(0, 300, 500))
    key = light_from_text("0,300,900")
    tex_ren = Renderer(m, RenderOptions(subsurface="texture", spp=1))
    tex, view = tex_ren.render(cam, [key]), tex_ren.view(cam)
    brdf = Renderer(m, RenderOptions(subsurface="brdf", spp=1)).render(cam, [key])
    face, _, _ = rasterize_uv(m.mesh, SIZE)
    chart = face >= 0
    border = chart & ~ndimage.binary_erosion(chart, iterations=2)
    rc = np.clip((view.uv * SIZE).astype(int), 0, SIZE - 1)
    seam = border[rc[:, 1], rc[:, 0]]
    a = tex.subsurface.reshape(-1, 3)[view.pixel].sum(axis=1)
    b = brdf.subsurface.reshape(-1, 3)[view.pixel].sum(axis=1)
    lit = b > 1e-3 * b.max()
    ratio = a[lit] / b[lit]
    on_seam = seam[lit]
    assert on_seam.sum() > 500  # the view sees the seams
    assert np.percentile(ratio[on_seam], 5) > 0.85 * np.median(ratio[~on_seam])
