"""faceskin.export: scenes for other renderers (glTF 2.0, Blender, Mitsuba 3, pbrt-v4) from a model bundle.

Modules with public names (imported on first use):

* :mod:`~faceskin.export.specular_fit`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'specular_fit': ('ALPHA_GRID', 'SpecularFit', 'fit_specular', 'ggx_lobe', 'model_surface_samples', 'sample_directions'),
})
