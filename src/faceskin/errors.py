"""Every error a user can cause derives from :class:`FaceskinError`.

Errors about a file carry the file's path and the problem, and format as
``"<path>: <problem>"`` so that the CLI can print them as one line.
"""

from __future__ import annotations

import os


class FaceskinError(Exception):
    """Base class of every error a user can cause (bad input, bad options)."""


class InputError(FaceskinError, ValueError):
    """An argument has a bad value (wrong shape, out of range, NaN, ...)."""


class FileFormatError(FaceskinError):
    """A file is malformed: truncated, oversized, wrong header, bad values.

    Parameters
    ----------
    path : str or os.PathLike
        The offending file.
    problem : str
        What is wrong with it, one line.
    """

    def __init__(self, path: str | os.PathLike, problem: str):
        self.path = os.fspath(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")

    def __reduce__(self):
        # pickled by (path, problem), so that the error crosses to and from Dask worker processes intact
        return type(self), (self.path, self.problem)


class MissingFileError(FileFormatError, FileNotFoundError):
    """A file the format requires is absent."""


class SchemaVersionError(FileFormatError):
    """A bundle was written with a schema version this faceskin cannot read."""


class MapError(FileFormatError):
    """A texture map is missing, has NaN / Inf, or its size disagrees with the others."""


class CalibrationError(FileFormatError):
    """A rig description is inconsistent (non-orthonormal rotation, light inside the head, ...)."""


class OutputExistsError(FileFormatError, FileExistsError):
    """An output path holds something a command must not replace (a user's folder, another kind of bundle, its input)."""


class GeometryError(FaceskinError, ValueError):
    """A mesh or a scene cannot be used as asked (not disk-like, nothing visible, ...)."""
