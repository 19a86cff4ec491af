"""faceskin.analysis: database statistics and plots.

Modules with public names (imported on first use):

* :mod:`~faceskin.analysis.basis_plot`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'basis_plot': ('DEFAULT_LIGHT_DIRS', 'plot_basis_sheet', 'render_spheres'),
})
