"""faceskin.edit: editing a face by traits of a database, and local features (Weyrich et al. 2006 §11).

Modules with public names (imported on first use):

* :mod:`~faceskin.edit.albedo` -- target histograms, Heeger-Bergen matching
* :mod:`~faceskin.edit.apply` -- one edit of a face (:func:`edit_face`)
* :mod:`~faceskin.edit.brdf` -- trait edits of the surface coefficients
* :mod:`~faceskin.edit.features` -- moles, freckles, follicles
* :mod:`~faceskin.edit.pyramid` -- pyrtools' steerable pyramid as cached responses
* :mod:`~faceskin.edit.regions` -- skin texels and regions of a model
* :mod:`~faceskin.edit.translucency` -- trait or scale edits of 1/sigma_tr

The trait vectors are the analysis' (:mod:`faceskin.analysis.trait_vectors`).
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'albedo': ('ALBEDO_NOISE', 'HB_ITERATIONS', 'RD_MAX', 'RD_MIN', 'AlbedoMatch', 'finest_band_structure',
               'histogram_distance', 'match_albedo', 'match_quantiles', 'quantile_function', 'region_histograms',
               'target_histograms', 'AlbedoTarget', 'albedo_target', 'N_QUANTILES'),
    'apply': ('EditRequest', 'EditResult', 'HIST_REGION_OF', 'edit_face'),
    'brdf': ('coefficient_change', 'edit_coefficients'),
    'features': ('FEATURES', 'FeatureSpec', 'add_features', 'bump_normal_map', 'parse_features'),
    'pyramid': ('CachedSteerablePyramid', 'cached_pyramid', 'supports'),
    'regions': ('BEARD_THRESHOLD', 'EDIT_REGIONS', 'FaceRegions', 'face_landmarks', 'face_region_weights',
                'face_regions_of'),
    'translucency': ('TABLE2_WEIGHTS', 'edit_translucency'),
})
