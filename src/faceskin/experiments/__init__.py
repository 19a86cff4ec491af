"""faceskin.experiments: chains over the whole system: the demo, recovery against ground truth, faces built through the real path.

Modules with public names (imported on first use):

* :mod:`~faceskin.experiments.convergence`
* :mod:`~faceskin.experiments.faces`
* :mod:`~faceskin.experiments.recovery`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'convergence': ('ImageErrors', 'convergence_case', 'image_errors', 'reference_options'),
    'faces': ('FaceBuildOptions', 'FaceRecord', 'FaceSpec', 'build_face', 'build_faces'),
    'recovery': ('HoldOut', 'holdout_split', 'recovery', 'relighting_error'),
})
