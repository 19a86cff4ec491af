"""Shared test fixtures: the reference data of ../shared/refdata (must exist: tests fail, not skip); dataset A."""

from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
REFDATA = (ROOT / ".." / "shared" / "refdata").resolve()


@pytest.fixture(scope="session")
def refdata() -> Path:
    assert REFDATA.is_dir(), f"reference data missing: {REFDATA}"
    return REFDATA


@pytest.fixture(scope="session")
def head_obj(refdata) -> Path:
    p = refdata / "heads" / "leeperrysmith" / "LeePerrySmith_converted.obj"
    assert p.is_file(), f"real head scan missing: {p}"
    return p


@pytest.fixture(scope="session")
def a_db(tmp_path_factory):
    """(root, analysis): one man under the seven conditions (dataset A), 64^2, analysed (``DB/analysis``).

    The editing tests' and the viewer's trait sliders' database (:func:`tests.databases.analysed_database`).
    """
    from faceskin.synth.traits import CONDITIONS, Traits

    from .databases import analysed_database

    faces = [(f"a-{c}", Traits(31, "male", "II", c), 7) for c in CONDITIONS]
    return analysed_database(tmp_path_factory.mktemp("edit_a") / "db", faces, 64)
