"""Ground-truth databases for the editing tests: 12 faces (two of each Fitzpatrick type) at 128^2, and dataset A at 64^2.

8 basis BRDFs (the first of the default basis), 4 mm procedural faces, as the
analysis tests; each database is analysed once and its analysis written into
``DB/analysis`` (where ``faceskin edit`` looks for it).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from faceskin.io.database import open_database
from faceskin.synth.subject import make_subject
from faceskin.synth.traits import CONDITIONS, SKIN_TYPES, Traits

N_BASIS = 8


def small_subject(traits: Traits, seed: int, size: int):
    m = make_subject(traits, seed=seed, size=size, resolution_mm=4.0)
    return dataclasses.replace(m, basis=m.basis.subset(list(range(N_BASIS))),
                               coeffs=np.ascontiguousarray(m.coeffs[..., :N_BASIS]))


def _analyse(root):
    from faceskin.analysis.report import write_analysis
    from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database

    result = analyze_database(root, AnalysisOptions(points_per_face=500, progress=False))
    write_analysis(root / "analysis", result)
    return result


@pytest.fixture(scope="session")
def types_db(tmp_path_factory):
    """(root, analysis): two faces of each Fitzpatrick type I-VI, alternating gender, 128^2."""
    root = tmp_path_factory.mktemp("edit_types") / "db"
    db = open_database(root, create=True)
    for i, skin_type in enumerate(SKIN_TYPES):
        for j in range(2):
            seed = 10 * i + j
            t = Traits(25 + 7 * i + 3 * j, ("male", "female")[(i + j) % 2], skin_type)
            db.add_face(f"t{skin_type}-{j}", small_subject(t, seed, 128), traits=t.to_dict(), via="ground-truth",
                        seeds={"subject": seed})
    return root, _analyse(root)


@pytest.fixture(scope="session")
def a_db(tmp_path_factory):
    """(root, analysis): one man under the seven conditions (dataset A), 64^2."""
    root = tmp_path_factory.mktemp("edit_a") / "db"
    db = open_database(root, create=True)
    for c in CONDITIONS:
        t = Traits(31, "male", "II", c)
        db.add_face(f"a-{c}", small_subject(t, 7, 64), traits=t.to_dict(), via="ground-truth", seeds={"subject": 7})
    return root, _analyse(root)
