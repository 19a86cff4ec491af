"""Small ground-truth face databases for the tests that need one (editing, the viewer's trait sliders).

8 basis BRDFs (the first of the default basis), 4 mm procedural faces, as
the analysis tests; :func:`analysed_database` writes the database and its
analysis into ``DB/analysis`` (where ``faceskin edit`` and ``faceskin view
--db`` look for ``traits.npz``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from faceskin.io.database import open_database
from faceskin.synth.subject import make_subject

N_BASIS = 8


def small_subject(traits, seed: int, size: int):
    """A procedural subject at ``size``^2 over the first :data:`N_BASIS` basis BRDFs."""
    m = make_subject(traits, seed=seed, size=size, resolution_mm=4.0)
    return dataclasses.replace(m, basis=m.basis.subset(list(range(N_BASIS))),
                               coeffs=np.ascontiguousarray(m.coeffs[..., :N_BASIS]))


def analysed_database(root, faces, size: int, **options):
    """(root, analysis): the faces ``[(id, Traits, seed), ...]`` at ``size``^2, analysed (``AnalysisOptions``)."""
    from faceskin.analysis.report import write_analysis
    from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database

    db = open_database(root, create=True)
    for face_id, t, seed in faces:
        db.add_face(face_id, small_subject(t, seed, size), traits=t.to_dict(), via="ground-truth",
                    seeds={"subject": seed})
    result = analyze_database(root, AnalysisOptions(**{"points_per_face": 500, "progress": False, **options}))
    write_analysis(root / "analysis", result)
    return root, result
