"""faceskin.fit: capture -> model (PAPER.md §2-5): lumitexels, normals, albedo, batched NNLS, the surface BRDF fit, NMF, translucency, baking, Dask scale-out.

Modules with public names (imported on first use):

* :mod:`~faceskin.fit.active_set`
* :mod:`~faceskin.fit.bake`
* :mod:`~faceskin.fit.basis`
* :mod:`~faceskin.fit.diffuse`
* :mod:`~faceskin.fit.distributed`
* :mod:`~faceskin.fit.input_report`
* :mod:`~faceskin.fit.lumitexel_sampling`
* :mod:`~faceskin.fit.lumitexels`
* :mod:`~faceskin.fit.nnls`
* :mod:`~faceskin.fit.nnls_mixed`
* :mod:`~faceskin.fit.normal_equations`
* :mod:`~faceskin.fit.normals`
* :mod:`~faceskin.fit.pipeline`
* :mod:`~faceskin.fit.tiles`
* :mod:`~faceskin.fit.specular`
* :mod:`~faceskin.fit.translucency`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'active_set': ('KKT_TOL', 'drop_dependent', 'enter', 'entering_column', 'inner_loop', 'kkt_violation', 'lh_lstsq', 'lh_normal'),
    'bake': ('BakeResult', 'COVERAGE_EMPTY', 'COVERAGE_FILLED', 'COVERAGE_MEASURED', 'FLAG_FEW_CAMERAS', 'FLAG_FEW_SAMPLES', 'FLAG_ILL_CONDITIONED', 'FLAG_NO_ESTIMATE', 'LumitexelFlags', 'bake_maps', 'flag_lumitexels', 'lumitexel_conditioning', 'pool_map', 'surface_albedo'),
    'basis': ('DataRefit', 'NMFCurve', 'NMFFactors', 'choose_k', 'nmf', 'nmf_basis', 'nmf_error_curve', 'plot_error_curve', 'refit', 'refit_basis_in_data_space'),
    'diffuse': ('AlbedoOptions', 'AlbedoResult', 'DISCARD', 'InterfaceReflection', 'MIN_COS', 'albedo_from_tile', 'diffuse_factor', 'estimate_albedo', 'interface_reflection', 'model_units', 'paper_units', 'refine_albedo'),
    'distributed': ('CONNECT_TIMEOUT_S', 'IN_FLIGHT_PER_SLOT', 'TilePool', 'WORKER_TIMEOUT_S', 'map_tiles'),
    'input_report': ('INPUT_COUNT_FIELDS', 'NAN_WARN_FRACTION', 'SATURATED_LIGHT_FRACTION', 'bad_input_report',
                     'check_rig_matches_images'),
    'lumitexel_sampling': ('CAM_OK', 'EDGE', 'EDGE_FACTOR', 'NOT_FACING', 'OCCLUDED', 'OUT_OF_FRAME', 'bad_pixels', 'bilinear_samples', 'camera_status', 'sample_image'),
    'lumitexels': ('FILTERS', 'SATURATION_RTOL', 'extract_lumitexels', 'subdivided_surfels', 'texture_surfels'),
    'nnls': ('NNLSResult', 'STATUS', 'WarmStart', 'batched_nnls', 'check_tolerance', 'dense_problems', 'gram', 'load_transposed', 'solve_rows', 'warm_started_nnls'),
    'nnls_mixed': ('lh_exact', 'solve_mixed'),
    'normal_equations': ('COND_MAX', 'DEP_TOL', 'chol_append', 'chol_rebuild', 'chol_solve', 'condition_estimate', 'csne_step', 'dot', 'gram', 'residual_gradient'),
    'normals': ('METHODS', 'NormalOptions', 'NormalResult', 'OUTLIER_DEG', 'angular_error_deg', 'estimate_normals', 'normals_from_tile', 'refine_normals'),
    'pipeline': ('FULL_BASIS', 'FitOptions', 'FitResult', 'NORMAL_FILLS', 'bake_normals', 'fit_capture', 'subset_capture'),
    'tiles': ('albedo_rows', 'albedo_slice', 'drop_unphysical', 'fit_summary', 'fit_system', 'full_basis_tile', 'nmf_set', 'nmf_tile', 'parts', 'sample_tile', 'sub_tile', 'surface_eta', 'weighted_interface'),
    'specular': ('LumitexelFit', 'LumitexelSystems', 'fit_lumitexels', 'fit_lumitexels_csr', 'gram_systems', 'iter_fit_lumitexels', 'lumitexel_systems'),
    'translucency': ('FLOOR_RELATIVE', 'SiteFit', 'TranslucencyResult', 'estimate_translucency', 'fit_site', 'interpolate_translucency'),
})
