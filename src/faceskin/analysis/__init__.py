"""faceskin.analysis: database statistics and plots (Weyrich et al. 2006 §10).

Modules with public names (imported on first use):

* :mod:`~faceskin.analysis.albedo_stats`
* :mod:`~faceskin.analysis.basis_plot`
* :mod:`~faceskin.analysis.brdf_space`
* :mod:`~faceskin.analysis.histograms`
* :mod:`~faceskin.analysis.report`
* :mod:`~faceskin.analysis.skin_texels`
* :mod:`~faceskin.analysis.trait_vectors`
* :mod:`~faceskin.analysis.translucency_stats`

The chain over a database (region lookup, passes, progress) is
:func:`faceskin.experiments.population_analysis.analyze_database`: the regions need
the face model of :mod:`faceskin.synth`, which this package may not import.
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'albedo_stats': ('FITZPATRICK_GROUPS', 'cumulative_histograms', 'fitzpatrick_group', 'histogram_pca', 'nearest_centroid_loo'),
    'basis_plot': ('DEFAULT_LIGHT_DIRS', 'plot_basis_sheet', 'render_spheres'),
    'brdf_space': ('KS', 'LEVEL_OFF_TOL', 'LIGHT_DIRS', 'error_envelope', 'full_basis_coefficients', 'level_off_k',
                   'nmf_relative_errors', 'plot_brdf_spheres', 'plot_nmf_curves', 'render_brdf_spheres',
                   'sample_texels'),
    'histograms': ('MAX_REGIONS', 'N_BINS', 'ORDER', 'PAPER_HEIGHT', 'ColorSpace', 'band_mask', 'band_names', 'band_ranges',
                   'channel_bands', 'edges_from_ranges', 'face_histograms', 'fill_outside_skin', 'fit_color_space',
                   'normalize_histograms', 'pyramid_height', 'rgb_histograms'),
    'report': ('ANALYSIS_FORMAT', 'ANALYSIS_SCHEMA_VERSION', 'DB_TRAITS', 'TRAITS_FILE', 'compare_analyses', 'write_analysis'),
    'skin_texels': ('SkinTexels', 'skin_texels'),
    'trait_vectors': ('HIST_REGIONS', 'MAX_PCA_COMPONENTS', 'TRAITS_FORMAT', 'TraitVectors', 'check_trait_weights',
                      'PCA_KEYS', 'compute_trait_vectors', 'delta_coefficients', 'delta_histogram', 'delta_moments',
                      'delta_quantiles', 'histogram_quantiles', 'quantile_moments', 'histogram_scores', 'nmf_coefficients',
                      'read_trait_vectors', 'sigma_tr_ratio', 'trait_membership', 'write_trait_vectors'),
    'translucency_stats': ('REGION_THRESHOLD', 'TABLE2_REGIONS', 'face_sigma_tr', 'region_sigma_tr', 'table2'),
})
