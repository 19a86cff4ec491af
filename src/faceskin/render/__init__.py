"""faceskin.render: the renderer: cameras and lights, shadows, the surface term, subsurface integrators (hierarchical dipole, texture-space diffusion), Mitsuba 3 scenes.

Modules with public names (imported on first use):

* :mod:`~faceskin.render.cameras`
* :mod:`~faceskin.render.diffusion`
* :mod:`~faceskin.render.subsurface`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'cameras': ('default_camera', 'light_from_text', 'vector_from_text'),
    'diffusion': ('COARSE_SIGMA_TEXELS', 'DEFAULT_VARIANCES_MM2', 'GaussianFit', 'SoGTable', 'TextureDiffusion', 'build_sog_table', 'default_sog_table', 'diffuse_texture', 'diffuse_texture_from_maps', 'fit_sum_of_gaussians', 'gaussian_profile', 'sog_weights', 'stretch_map'),
    'subsurface': ('DEFAULT_EPS', 'NEAR_INNER_FRACTION', 'NEAR_RADIUS_FACTOR', 'SurfelTree', 'brute_force', 'build_tree', 'default_near_radius', 'dipole_constants', 'integrate'),
})
