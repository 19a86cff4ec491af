"""Typed errors survive pickling (they cross to and from Dask worker processes)."""

import pickle

import pytest

from faceskin.errors import (CalibrationError, FileFormatError, GeometryError, InputError, MapError, MissingFileError,
                             SchemaVersionError)


@pytest.mark.parametrize("cls", [FileFormatError, MissingFileError, SchemaVersionError, MapError, CalibrationError])
def test_file_errors_round_trip_through_pickle(cls, tmp_path):
    err = cls(tmp_path / "rig.json", "camera 3 has no K")
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is cls and back.path == str(tmp_path / "rig.json") and back.problem == "camera 3 has no K"
    assert str(back) == str(err)


@pytest.mark.parametrize("cls", [InputError, GeometryError])
def test_plain_errors_round_trip_through_pickle(cls):
    back = pickle.loads(pickle.dumps(cls("no camera sees the scan")))
    assert type(back) is cls and str(back) == "no camera sees the scan"
