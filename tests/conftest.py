"""Shared test fixtures: the reference data of ../shared/refdata (must exist: tests fail, not skip)."""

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
