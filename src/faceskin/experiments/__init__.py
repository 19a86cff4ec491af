"""faceskin.experiments: chains over the whole system: the demo, recovery against ground truth, faces built through the real path, the population analysis.

Modules with public names (imported on first use):

* :mod:`~faceskin.experiments.convergence`
* :mod:`~faceskin.experiments.edit_figure`
* :mod:`~faceskin.experiments.faces`
* :mod:`~faceskin.experiments.population`
* :mod:`~faceskin.experiments.population_analysis`
* :mod:`~faceskin.experiments.recovery`
"""

from faceskin._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    'convergence': ('ImageErrors', 'convergence_case', 'image_errors', 'reference_options'),
    'edit_figure': ('DEFAULT_LIGHT', 'edit_progression_figure'),
    'faces': ('SAMPLES_DIR', 'FaceBuildOptions', 'FaceRecord', 'FaceSpec', 'build_face', 'build_faces',
              'read_nmf_sample', 'write_nmf_sample'),
    'population': ('DATASETS', 'DATASET_A_SUBJECT', 'TABLE1_B', 'build_population', 'dataset_specs', 'face_seed'),
    'population_analysis': ('AnalysisOptions', 'PopulationAnalysis', 'analyze_database', 'face_labels',
                            'face_regions'),
    'recovery': ('HoldOut', 'holdout_split', 'recovery', 'relighting_error'),
})
