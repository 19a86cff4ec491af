"""Small ground-truth face databases for the analysis tests (64^2 maps, a 4 mm procedural face, 8 basis BRDFs)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from faceskin.io.database import open_database
from faceskin.synth.subject import make_subject
from faceskin.synth.traits import SKIN_TYPES, Traits

N_BASIS = 8  # the first 8 BRDFs of the default basis: the bases/ store stays 47 MB, not 344 MB


def small_subject(traits: Traits, seed: int):
    m = make_subject(traits, seed=seed, size=64, resolution_mm=4.0)
    return dataclasses.replace(m, basis=m.basis.subset(list(range(N_BASIS))),
                               coeffs=np.ascontiguousarray(m.coeffs[..., :N_BASIS]))


@pytest.fixture(scope="session")
def population_db(tmp_path_factory):
    """Two faces of each Fitzpatrick type I-VI, alternating gender, ground truth."""
    root = tmp_path_factory.mktemp("population") / "db"
    db = open_database(root, create=True)
    for i, skin_type in enumerate(SKIN_TYPES):
        for j in range(2):
            seed = 10 * i + j
            t = Traits(25 + 7 * i + 3 * j, ("male", "female")[(i + j) % 2], skin_type)
            db.add_face(f"t{skin_type}-{j}", small_subject(t, seed), traits=t.to_dict(), via="ground-truth",
                        seeds={"subject": seed})
    return root


@pytest.fixture(scope="session")
def population_analysis(population_db):
    from faceskin.experiments.population_analysis import AnalysisOptions, analyze_database

    return analyze_database(population_db, AnalysisOptions(points_per_face=500, progress=False))
