"""Recovery figures of a fitted model: relighting error against a capture's photographs.

Kept apart from the fit: it renders (``render`` is not a dependency of ``fit``
in ARCHITECTURE.md, so this module is imported by the demo and tests only).
"""

from __future__ import annotations

import numpy as np


def relighting_error(model, capture, pairs, *, subsurface: str = "texture") -> dict:
    """Relative RMSE of renders of ``model`` against the photographs ``capture.images[(cam, light)]``.

    Only fully covered, unsaturated face pixels count ("skin pixels").
    Returns ``{"per_pair": [...], "rmse_rel": float}`` (the pooled figure).
    """
    from faceskin.render.renderer import Renderer, RenderOptions

    ren = Renderer(model, RenderOptions(subsurface=subsurface))
    sat = capture.rig.full_well if np.isfinite(capture.rig.full_well) else np.inf
    num = den = 0.0
    per = []
    views = {}
    for cam, light in pairs:
        if cam not in views:
            views[cam] = ren.view(capture.rig.cameras[cam])
        res = ren.shade(views[cam], [capture.rig.lights[light]])
        photo = np.asarray(capture.images[(cam, light)], dtype=np.float64)
        skin = (res.coverage >= 1.0) & (photo.max(axis=2) < 0.999 * sat) & (res.radiance.max(axis=2) > 0)
        d = res.radiance[skin].astype(np.float64) - photo[skin]
        n_, d_ = float(np.sum(d ** 2)), float(np.sum(photo[skin] ** 2))
        per.append({"camera": cam, "light": light, "rmse_rel": np.sqrt(n_ / d_) if d_ > 0 else float("nan"),
                    "pixels": int(skin.sum())})
        num += n_
        den += d_
    return {"per_pair": per, "rmse_rel": float(np.sqrt(num / den)) if den > 0 else float("nan")}
