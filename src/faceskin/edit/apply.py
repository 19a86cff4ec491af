"""One edit of a face: traits (albedo, BRDF, translucency), a region, local features -> a new SkinModel.

:func:`edit_face` chains the pieces in this order, each on the maps the
previous one left:

1. albedo (:mod:`faceskin.edit.albedo`): the target, the source's bands
   over the region (the database's colour space) moved by the trait
   combination of location and log-scale changes; Heeger-Bergen matching;
2. surface BRDF (:mod:`faceskin.edit.brdf`): the coefficients plus the
   combination in NMF space, projected to non-negative, energy-conserving;
3. translucency (:mod:`faceskin.edit.translucency`): the traits' ratio of
   ``sigma_tr`` and / or a per-channel scale;
4. local features (:mod:`faceskin.edit.features`).

Each step applies only inside the region (``all``, ``beard``, ``no-beard``:
:class:`faceskin.edit.regions.FaceRegions`); a request without traits,
scale or features returns the maps unchanged. The model's provenance records
the request (``provenance["edit"]``); the report has the per-band histogram
distances before and after matching, the number of texels the energy bound
scaled, and the features drawn.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from faceskin.analysis.trait_vectors import TraitVectors, check_trait_weights, delta_moments
from faceskin.edit.albedo import ALBEDO_NOISE, HB_ITERATIONS, TARGET_KINDS, albedo_target, match_albedo
from faceskin.edit.brdf import edit_coefficients
from faceskin.edit.features import FeatureSpec, add_features
from faceskin.edit.regions import EDIT_REGIONS, face_landmarks, face_regions_of
from faceskin.edit.translucency import edit_translucency
from faceskin.errors import InputError
from faceskin.model.skin import SkinModel

__all__ = ["EditRequest", "EditResult", "HIST_REGION_OF", "edit_face"]

HIST_REGION_OF = {"all": "skin", "beard": "beard", "no-beard": "no_beard"}
"""Edit region -> the analysis' histogram region."""


@dataclass(frozen=True)
class EditRequest:
    """What to change (module docstring). ``traits``: trait -> weight in [-1, 1], ``sum |w| <= 1``."""

    traits: dict = field(default_factory=dict)
    region: str = "all"
    features: FeatureSpec = FeatureSpec()
    translucency_scale: tuple | None = None
    albedo: bool = True
    brdf: bool = True
    translucency: bool = True
    iterations: int = HB_ITERATIONS
    noise: float = ALBEDO_NOISE
    target: str = "realised"
    seed: int = 0

    def __post_init__(self):
        if self.region not in EDIT_REGIONS:
            raise InputError(f"unknown region {self.region!r}; regions: {', '.join(EDIT_REGIONS)}")
        if self.target not in TARGET_KINDS:
            raise InputError(f"unknown albedo target {self.target!r}; targets: {', '.join(TARGET_KINDS)}")


@dataclass
class EditResult:
    """The edited model and what was done."""

    model: SkinModel
    report: dict


def edit_face(model: SkinModel, tv: TraitVectors | None, request: EditRequest) -> EditResult:
    """Apply ``request`` to ``model`` with the database's trait vectors ``tv`` (module docstring)."""
    if not isinstance(model, SkinModel):
        raise InputError(f"edit_face needs a SkinModel, got {type(model).__name__}")
    weights = {}
    if request.traits:
        if tv is None:
            raise InputError("trait edits need the database's trait vectors (faceskin analyze)")
        weights = check_trait_weights(request.traits, tv.names)
        weights = {t: w for t, w in weights.items() if w != 0}
    regions = face_regions_of(model)
    mask = regions.mask(request.region)
    if not mask.any():
        raise InputError(f"the face has no skin texels in region {request.region!r}")
    rng = np.random.default_rng(request.seed)
    albedo, coeffs, transl = model.albedo, model.coeffs, model.translucency
    report = {"region": request.region, "traits": weights, "region_texels": int(mask.sum())}
    if weights and request.albedo:
        if model.size != int(tv.meta.get("map_size", model.size)):
            raise InputError(f"the model's maps are {model.size}^2, the database's {tv.meta['map_size']}^2")
        skin = regions.skin
        target = albedo_target(model.albedo, skin, mask, tv.color_space, tv.edges,
                               *delta_moments(tv, weights, HIST_REGION_OF[request.region]), kind=request.target)
        m = match_albedo(model.albedo, skin, target, tv.color_space, region=mask,
                         iterations=request.iterations, noise=request.noise, seed=rng)
        albedo = m.albedo
        report["histogram_distance"] = {
            "definition": "earth mover's distance in bins to the target, per band, max over the 3 channels",
            "bands": list(tv.band_names), "before": m.distance_before.max(axis=1).tolist(),
            "after": m.distance_after.max(axis=1).tolist()}
    if weights and request.brdf:
        coeffs, n_capped = edit_coefficients(model, tv, weights, region_weight=mask.astype(np.float64))
        report["energy_capped_texels"] = n_capped
    if (weights and request.translucency) or request.translucency_scale is not None:
        transl = edit_translucency(model.translucency, tv=tv, weights=weights if request.translucency else None,
                                   scale=request.translucency_scale, region_weight=mask.astype(np.float64),
                                   face_weights=regions.weights)
    normal = model.normal
    if not request.features.empty:
        maps, counts = add_features(dataclasses.replace(model, albedo=albedo), request.features,
                                    landmarks=face_landmarks(model), albedo=albedo, coeffs=coeffs,
                                    region_weight=None if request.region == "all" else mask.astype(np.float64),
                                    seed=rng)
        albedo, normal, coeffs = maps["albedo"], maps["normal"], maps["coeffs"]
        report["features"] = counts
    prov = dict(model.provenance) if isinstance(model.provenance, dict) else {}
    prov["edit"] = {"traits": weights, "region": request.region,
                    "features": dataclasses.asdict(request.features) if not request.features.empty else None,
                    "translucency_scale": list(request.translucency_scale) if request.translucency_scale else None,
                    "seed": request.seed, "iterations": request.iterations, "noise": request.noise,
                    "albedo_target": request.target,
                    "database": tv.meta.get("database") if tv is not None else None}
    out = dataclasses.replace(model, albedo=np.asarray(albedo, dtype=np.float32),
                              coeffs=np.asarray(coeffs, dtype=np.float32),
                              translucency=np.asarray(transl, dtype=np.float32),
                              normal=np.asarray(normal, dtype=np.float32), provenance=prov)
    return EditResult(model=out, report=report)
