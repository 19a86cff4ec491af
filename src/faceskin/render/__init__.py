"""faceskin.render: the renderer: cameras and lights, shadows, the surface term, subsurface integrators (hierarchical dipole, texture-space diffusion), Mitsuba 3 scenes.

Modules with public names (imported on first use):

* :mod:`~faceskin.render.cameras`
* :mod:`~faceskin.render.diffusion`
* :mod:`~faceskin.render.subsurface`
* :mod:`~faceskin.render.sum_of_gaussians`
* :mod:`~faceskin.render.surfel_tree`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'cameras': ('default_camera', 'light_from_text', 'vector_from_text'),
    'diffusion': ('COARSE_SIGMA_TEXELS', 'TextureDiffusion', 'diffuse_texture', 'diffuse_texture_from_maps', 'stretch_map'),
    'subsurface': ('DEFAULT_EPS', 'NEAR_INNER_FRACTION', 'NEAR_RADIUS_FACTOR', 'brute_force', 'default_near_radius', 'dipole_constants', 'integrate'),
    'sum_of_gaussians': ('DEFAULT_VARIANCES_MM2', 'GaussianFit', 'SoGTable', 'build_sog_table', 'default_sog_table', 'fit_sum_of_gaussians', 'gaussian_profile', 'sog_weights'),
    'surfel_tree': ('SurfelTree', 'build_tree'),
})
