"""Which texels of a face's maps are skin, and where each lies on the face (the analysis' sampling domain).

A texel is *skin* when its centre lies inside a uv triangle of the mesh (the
charts; :func:`faceskin.geometry.uv_raster.rasterize_uv`) and its albedo is
positive and finite in every channel (fitted maps are filled by push-pull
outside the charts, so the chart test is what excludes the gutter). Its 3D
point is the barycentric combination of the triangle's corners,
``p = (1 - u - v) p0 + u p1 + v p2`` (Embree's barycentrics, as the
rasteriser returns them); region weights are functions of these points
(the region lookup lives beside the face model that defines it:
:func:`faceskin.experiments.population_analysis.face_regions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faceskin.errors import InputError
from faceskin.geometry.uv_raster import rasterize_uv
from faceskin.model.skin import SkinModel

__all__ = ["SkinTexels", "skin_texels"]


@dataclass(frozen=True)
class SkinTexels:
    """The skin texels of a face's maps.

    Attributes
    ----------
    chart : (H, W) bool, texel centre inside a uv triangle
    skin : (H, W) bool, ``chart`` and albedo > 0 (finite) in every channel
    points : (H, W, 3) float64, mm, the surface point of each chart texel (NaN elsewhere)
    """

    chart: np.ndarray
    skin: np.ndarray
    points: np.ndarray


def skin_texels(model: SkinModel) -> SkinTexels:
    """Rasterise ``model.mesh``'s uvs at the albedo map's size: chart, skin mask and texel points."""
    if not isinstance(model, SkinModel):
        raise InputError(f"skin_texels needs a SkinModel, got {type(model).__name__}")
    size = int(model.albedo.shape[0])
    face, bary, _ = rasterize_uv(model.mesh, size)
    chart = face >= 0
    points = np.full((size, size, 3), np.nan)
    tri = model.mesh.faces[face[chart]]
    v = model.mesh.vertices
    u, w = bary[chart, 0:1], bary[chart, 1:2]
    points[chart] = (1.0 - u - w) * v[tri[:, 0]] + u * v[tri[:, 1]] + w * v[tri[:, 2]]
    a = np.asarray(model.albedo)
    skin = chart & np.isfinite(a).all(axis=2) & (a > 0).all(axis=2)
    return SkinTexels(chart=chart, skin=skin, points=points)
