"""Figure 19 of the paper: progressions of one face edited towards traits, rendered under one light.

:func:`edit_progression_figure` edits a face at weights ``0, 1/3, 2/3, 1``
(``steps``) towards each of two or three traits
(:func:`faceskin.edit.apply.edit_face`: albedo, surface BRDF and
translucency; a fresh seed per step, the same for every row) and renders
every edit with the texture-space subsurface renderer
(``Renderer(model, RenderOptions(subsurface="texture"))``) from one camera
(:func:`faceskin.render.cameras.default_camera`) under one point light
(:func:`faceskin.render.cameras.light_from_text`), tone-mapped with one
exposure for the whole figure (the 99th percentile of the unedited render at
0.8, sRGB): a row per trait, a column per weight.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from faceskin.edit.apply import EditRequest, edit_face
from faceskin.errors import InputError
from faceskin.io.atomic import atomic_file
from faceskin.model.color import srgb_encode

__all__ = ["DEFAULT_LIGHT", "edit_progression_figure"]

DEFAULT_LIGHT = "-250,200,600"
"""Key light (mm, upper left of the camera), as ``light_from_text`` reads it."""


def edit_progression_figure(model, traits, names, out_png, *, steps=(0.0, 1 / 3, 2 / 3, 1.0), size: int = 256,
                            light: str = DEFAULT_LIGHT, seed: int = 0) -> Path:
    """Render ``model`` edited towards each trait of ``names`` at ``steps`` (module docstring) -> ``out_png``.

    Parameters
    ----------
    model : SkinModel, the source face (a face of the database or not)
    traits : faceskin.analysis.trait_vectors.TraitVectors, the database's
    names : list of 1-3 trait names (``traits.names``)
    out_png : path of the PNG
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from faceskin.render.cameras import default_camera, light_from_text
    from faceskin.render.renderer import Renderer, RenderOptions

    names = list(names)
    if not 1 <= len(names) <= 3:
        raise InputError(f"a progression figure shows 1 to 3 traits, got {len(names)}")
    for n in names:
        traits.index(n)
    camera = default_camera(model, size)
    lit = light_from_text(light)
    base = Renderer(model, RenderOptions(subsurface="texture")).render(camera, [lit]).radiance
    scale = 0.8 / max(float(np.percentile(base[base > 0], 99.0)) if (base > 0).any() else 1.0, 1e-9)
    rows = []
    for n in names:
        row = []
        for s, w in enumerate(steps):
            if w == 0:
                img = base
            else:
                edited = edit_face(model, traits, EditRequest(traits={n: float(w)}, seed=seed + s)).model
                img = Renderer(edited, RenderOptions(subsurface="texture")).render(camera, [lit]).radiance
            row.append(np.clip(srgb_encode(np.clip(img * scale, 0.0, 1.0)), 0.0, 1.0))
        rows.append(row)
    fig = Figure(figsize=(2.4 * len(steps), 2.5 * len(rows)), dpi=100, facecolor="white")
    FigureCanvasAgg(fig)
    for i, (n, row) in enumerate(zip(names, rows)):
        for j, (w, img) in enumerate(zip(steps, row)):
            ax = fig.add_subplot(len(rows), len(steps), i * len(steps) + j + 1)
            ax.imshow(img)
            ax.set_axis_off()
            ax.set_title(f"{n} x {w:.2f}", fontsize=8)
    fig.suptitle("edits towards traits (cf. Weyrich et al. 2006, Fig. 19)", fontsize=9)
    fig.tight_layout()
    out_png = Path(out_png)
    with atomic_file(out_png) as tmp:
        fig.savefig(os.fspath(tmp), format="png", facecolor="white")
    return out_png
