"""faceskin.synth: the virtual world: procedural faces, chromophore albedo, ground-truth maps from traits, subjects, the virtual dome and contact sensor.

Modules with public names (imported on first use):

* :mod:`~faceskin.synth.chromophores`
* :mod:`~faceskin.synth.face`
* :mod:`~faceskin.synth.ict`
* :mod:`~faceskin.synth.ict_register`
* :mod:`~faceskin.synth.lobes`
* :mod:`~faceskin.synth.maps`
* :mod:`~faceskin.synth.noise`
* :mod:`~faceskin.synth.regions`
* :mod:`~faceskin.synth.subject`
* :mod:`~faceskin.synth.traits`
* :mod:`~faceskin.synth.transport`
* :mod:`~faceskin.synth.translucency`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'chromophores': ('AlbedoLUT', 'ChromophoreParams', 'HAEMOGLOBIN_MAX', 'MELANIN_MAX', 'WAVELENGTHS_NM', 'absorption_dermis', 'absorption_epidermis', 'albedo_lut', 'albedo_rgb', 'albedo_rgb_exact', 'cie_xyz_cmf', 'fit_chromophores', 'illuminant_spd', 'reduced_scattering_skin', 'spectral_reflectance', 'spectrum_to_rgb'),
    'face': ('FaceLandmarks', 'LANDMARK_NAMES', 'SHAPE_PARAMS', 'find_landmarks', 'procedural_face', 'snap_landmarks'),
    'ict': ('ATLAS', 'ICTModel', 'ICT_DIR', 'N_IDENTITY_MODES', 'ict_face', 'ict_landmarks', 'identity_weights', 'load_ict'),
    'ict_register': ('FEATURE_POINTS', 'IdentityFit', 'RegistrationReport', 'face_island_mask', 'fit_identity', 'fit_identity_to_surface', 'read_feature_points', 'register_model'),
    'lobes': ('lobe_weights',),
    'maps': ('GroundTruthMaps', 'SurfaceParams', 'ground_truth_maps'),
    'noise': ('sample_surface', 'splat_spots', 'value_noise'),
    'regions': ('REGIONS', 'is_whole_head', 'region_masks'),
    'subject': ('ENERGY_CAP', 'SENSOR_SITES', 'SHAPES', 'ict_subdivisions', 'make_subject', 'parse_shape', 'physical_maps', 'read_color_map', 'sensor_sites'),
    'traits': ('AGE_RANGE', 'AppearanceParams', 'CONDITIONS', 'GENDERS', 'GROUPS', 'SKIN_TYPES', 'Traits', 'appearance_parameters'),
    'transport': ('ROULETTE_WEIGHT', 'TransportTally', 'simulate_beam'),
    'translucency': ('SIGMA_TR_TABLE2', 'sample_sigma_tr', 'translucency_at'),
})
