"""Where on a face an edit applies: the skin texels and the region weights of a model's maps.

The skin texels are the analysis' (:func:`faceskin.analysis.skin_texels.skin_texels`:
texel centre inside a uv triangle, Rd > 0); region weights are those of the
ground-truth maps (:func:`faceskin.synth.regions.region_masks`, smooth in
[0, 1]) at each texel's surface point, from the model's landmarks
(``provenance["landmarks"]``, which synthetic subjects record) or, failing
those, the landmarks located on its mesh (:func:`faceskin.synth.face.find_landmarks`).
The editor's hard regions are the analysis' (``beard``: skin with beard
weight > :data:`BEARD_THRESHOLD`; ``no-beard``: the rest of the skin; ``all``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from faceskin.analysis.skin_texels import SkinTexels, skin_texels
from faceskin.errors import InputError
from faceskin.model.skin import SkinModel
from faceskin.synth.face import FaceLandmarks, find_landmarks
from faceskin.synth.regions import is_whole_head, region_masks

__all__ = ["BEARD_THRESHOLD", "EDIT_REGIONS", "FaceRegions", "face_landmarks", "face_region_weights",
           "face_regions_of"]

BEARD_THRESHOLD = 0.5
"""A skin texel is in the beard region where the beard weight exceeds this (the analysis' rule)."""
EDIT_REGIONS = ("all", "beard", "no-beard")
"""Names of the regions an edit can be limited to."""


def face_landmarks(model: SkinModel) -> FaceLandmarks:
    """The model's recorded landmarks, else those found on its mesh."""
    rec = model.provenance.get("landmarks") if isinstance(model.provenance, dict) else None
    return FaceLandmarks.from_json(rec) if rec is not None else find_landmarks(model.mesh)


def face_region_weights(model: SkinModel, texels: SkinTexels) -> dict[str, np.ndarray]:
    """Region weights ``(H, W)`` of a face's texels (0 outside the charts), :data:`faceskin.synth.regions.REGIONS`."""
    lm = face_landmarks(model)
    weights = region_masks(texels.points[texels.chart], lm, whole_head=is_whole_head(model.mesh, lm))
    out = {}
    for name, w in weights.items():
        full = np.zeros(texels.chart.shape)
        full[texels.chart] = w
        out[name] = full
    return out


@dataclass(frozen=True)
class FaceRegions:
    """Skin texels and region weights of one model's maps."""

    texels: SkinTexels
    weights: dict

    @property
    def skin(self) -> np.ndarray:
        return self.texels.skin

    def mask(self, region: str) -> np.ndarray:
        """The hard mask of an :data:`EDIT_REGIONS` region (within the skin)."""
        if region == "all":
            return self.skin.copy()
        beard = self.skin & (self.weights["beard"] > BEARD_THRESHOLD)
        if region == "beard":
            return beard
        if region == "no-beard":
            return self.skin & ~beard
        raise InputError(f"unknown region {region!r}; regions: {', '.join(EDIT_REGIONS)}")


def face_regions_of(model: SkinModel) -> FaceRegions:
    """:class:`FaceRegions` of a model (module docstring)."""
    tex = skin_texels(model)
    if not tex.skin.any():
        raise InputError("the model has no skin texels (albedo > 0 inside the uv charts)")
    return FaceRegions(texels=tex, weights=face_region_weights(model, tex))
