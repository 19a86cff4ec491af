"""Ground-truth database of the editing tests: 12 faces (two of each Fitzpatrick type) at 128^2 (dataset A at 64^2,
``a_db``, is in ``tests/conftest.py``: the viewer's trait sliders use it too).

Built by :func:`tests.databases.analysed_database` (8 basis BRDFs, 4 mm
procedural faces), analysed once and its analysis written into
``DB/analysis`` (where ``faceskin edit`` looks for it).
"""

from __future__ import annotations

import pytest

from faceskin.synth.traits import SKIN_TYPES, Traits

from ..databases import analysed_database


@pytest.fixture(scope="session")
def types_db(tmp_path_factory):
    """(root, analysis): two faces of each Fitzpatrick type I-VI, alternating gender, 128^2."""
    faces = [(f"t{skin_type}-{j}", Traits(25 + 7 * i + 3 * j, ("male", "female")[(i + j) % 2], skin_type), 10 * i + j)
             for i, skin_type in enumerate(SKIN_TYPES) for j in range(2)]
    return analysed_database(tmp_path_factory.mktemp("edit_types") / "db", faces, 128)

