"""faceskin.model: the math of the skin model (no I/O): Fresnel, the dipole, half/difference angles, tabulated BRDF bases, the default 59-BRDF library, colour, SkinModel.

Modules with public names (imported on first use):

* :mod:`~faceskin.model.angular`
* :mod:`~faceskin.model.brdf`
* :mod:`~faceskin.model.bssrdf`
* :mod:`~faceskin.model.checks`
* :mod:`~faceskin.model.color`
* :mod:`~faceskin.model.dipole`
* :mod:`~faceskin.model.dipole_kernels`
* :mod:`~faceskin.model.energy`
* :mod:`~faceskin.model.fresnel`
* :mod:`~faceskin.model.halfdiff`
* :mod:`~faceskin.model.library`
* :mod:`~faceskin.model.lumitexel`
* :mod:`~faceskin.model.skin`
* :mod:`~faceskin.model.surfels`
* :mod:`~faceskin.model.tables`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'angular': ('ANGULAR_TABLE', 'AngularTable', 'exit_shape', 'incidence_gain', 'load_table', 'mean_incidence_gain', 'sample_factors'),
    'brdf': ('BRDFBasis', 'INTERPOLATIONS', 'SPACES', 'as_directions', 'directional_albedo', 'disk_filter', 'halfvector_quadrature', 'hemisphere_quadrature'),
    'bssrdf': ('ClassicalDipole', 'PhotonBeamDiffusion', 'ProfileTable', 'SubsurfaceModel', 'TRANSPORT_TABLE', 'TabulatedTransport', 'WEIGHTINGS', 'angular_albedo', 'check_weighting', 'directional_weight', 'transport_decay_rate', 'weighting_scale'),
    'checks': ('as_real', 'broadcast', 'finite', 'nonnegative', 'nonnegative_scalar', 'open_unit', 'options_with', 'positive'),
    'color': ('REC709_LUMINANCE', 'luminance', 'srgb_decode', 'srgb_encode'),
    'dipole': ('ProfileFit', 'check_alpha_prime', 'check_coefficients', 'check_distances', 'check_translucency', 'coefficients_from_alpha_translucency', 'coefficients_from_rd_translucency', 'fit_profile', 'radial_profile', 'rd_profile_scalar', 'rd_translucency_from_coefficients', 'reduced_albedo', 'reduced_albedo_from_rd', 'sigma_tr', 'total_diffuse_reflectance'),
    'dipole_kernels': ('I_ALPHA', 'I_SIGMA_TR', 'I_ZR', 'I_ZV', 'N_CONSTANTS', 'constants_from_coefficients', 'disk_integral', 'disk_integral_array', 'profile_array', 'profile_r2_derivatives'),
    'energy': ('ENERGY_THETAS', 'energy_project', 'energy_rows', 'energy_target', 'peak_surface_albedo'),
    'fresnel': ('A', 'ETA_SKIN', 'check_eta', 'diffuse_fresnel_reflectance', 'diffuse_fresnel_reflectance_exact', 'fr_dielectric_scalar', 'fresnel_moment', 'fresnel_reflectance', 'fresnel_reflectance_inside', 'fresnel_transmittance'),
    'halfdiff': ('N_PHI_D', 'N_SAMPLES', 'N_THETA_D', 'N_THETA_H', 'bins_from_merl_index', 'continuous_bins_one', 'directions_from_halfdiff', 'half_vector_one', 'halfdiff_from_directions', 'halfdiff_from_merl_bins', 'halfdiff_one', 'index_one', 'merl_bin_centers', 'merl_bin_directions', 'merl_bin_pair_one', 'merl_bins_from_halfdiff', 'merl_index', 'merl_index_from_bins'),
    'library': ('ALBEDO_TARGET', 'COS_MIN', 'FAMILY_KINDS', 'LIBRARY_VERSION', 'LobeSpec', 'default_basis', 'default_basis_key', 'evaluate_lobe', 'library_specs', 'lobe_specs_of', 'tabulate_lobes'),
    'lumitexel': ('COUNT_FIELDS', 'LumitexelCounts', 'LumitexelTile'),
    'skin': ('MapSamples', 'Parameter', 'SCHEMA_VERSION', 'SkinModel', 'local_frame', 'surface_brdf', 'surface_brdf_scalar', 'to_local'),
    'surfels': ('SurfelSet', 'Surfels'),
    'tables': ('read_table',),
})
