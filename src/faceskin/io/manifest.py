"""JSON manifests of the bundles (``model.json``, ``rig.json``, a store's manifest): written atomically, read strictly.

:func:`write_json` writes standard JSON (float64 exact, arrays laid out one
row a line) through :func:`faceskin.io.atomic.atomic_file`; :func:`read_json`
refuses NaN / Infinity and names the file in every error;
:class:`ManifestFields` gives typed access to fields whose errors name the
file and the field; :func:`check_schema` checks a manifest's format and
schema version.
"""

from __future__ import annotations

import os
from pathlib import Path

from faceskin.errors import FileFormatError, SchemaVersionError
from faceskin.io.atomic import atomic_file

__all__ = ["ManifestFields", "check_schema", "dumps_json", "read_json", "write_json"]

def _jsonable(obj):
    """``json.dumps`` default: numpy scalars / arrays and paths to plain JSON types."""
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    if isinstance(obj, (set, frozenset, tuple)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def dumps_json(obj, *, path: str | os.PathLike) -> str:
    """Serialise ``obj`` to standard JSON (no NaN / Infinity); numpy values become plain numbers.

    Floats are written with ``repr`` precision, so a float64 round trip is exact.

    Raises
    ------
    InputError
        Not serialisable, or a non-finite float; the message names ``path``.
    """
    import json

    from faceskin.errors import InputError

    try:
        # Round-trip through plain types first (numpy -> lists), then lay out.
        plain = json.loads(json.dumps(obj, allow_nan=False, default=_jsonable))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{os.fspath(path)}: cannot be written as JSON: {exc}") from None
    return _layout(plain, 0) + "\n"


def _is_flat(x) -> bool:
    """A list of scalars, or a small matrix (<= 4 x 4): written on one line (longer tables: one row a line)."""
    if not isinstance(x, list):
        return False
    scalar = (int, float, str, bool, type(None))
    return all(isinstance(y, scalar) for y in x) or (
        len(x) <= 4 and all(isinstance(y, list) and len(y) <= 4 and all(isinstance(z, scalar) for z in y) for y in x)
    )


def _layout(x, level: int) -> str:
    """JSON text: objects indented by two spaces, numeric lists and small matrices on one line."""
    import json

    pad, inner = "  " * level, "  " * (level + 1)
    if isinstance(x, dict):
        if not x:
            return "{}"
        items = [f"{inner}{json.dumps(k)}: {_layout(v, level + 1)}" for k, v in x.items()]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(x, list):
        if _is_flat(x):
            return json.dumps(x, separators=(", ", ": "))
        items = [f"{inner}{_layout(v, level + 1)}" for v in x]
        return "[\n" + ",\n".join(items) + "\n" + pad + "]"
    return json.dumps(x)


def write_json(path: str | os.PathLike, obj) -> None:
    """Write ``obj`` as JSON (see :func:`dumps_json`) into ``path``, atomically."""
    text = dumps_json(obj, path=path)
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def read_json(path: str | os.PathLike, *, error: type[FileFormatError] = FileFormatError) -> dict:
    """Read a JSON object; NaN / Infinity constants are refused.

    Parameters
    ----------
    path : str or os.PathLike
    error : FileFormatError subclass
        Raised (with ``path``) for malformed content.

    Returns
    -------
    dict

    Raises
    ------
    MissingFileError
        No such file.
    error
        Not UTF-8 JSON, a non-finite constant, nested too deeply, or not an object at the top.
    """
    import json

    from faceskin.errors import MissingFileError

    path = Path(path)
    if not path.is_file():
        raise MissingFileError(path, "no such file" if not path.exists() else "not a regular file")

    def no_constants(name):
        raise ValueError(f"non-finite number {name} (standard JSON has none)")

    try:
        obj = json.loads(path.read_text(encoding="utf-8"), parse_constant=no_constants)
    except UnicodeDecodeError:
        raise error(path, "not UTF-8 text") from None
    except json.JSONDecodeError as exc:
        raise error(path, f"not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})") from None
    except ValueError as exc:
        raise error(path, str(exc)) from None
    except RecursionError:  # deeply nested arrays / objects: no manifest nests more than a few levels
        raise error(path, "nested too deeply to be a faceskin manifest") from None
    if not isinstance(obj, dict):
        raise error(path, f"top level must be a JSON object, got {type(obj).__name__}")
    return obj


def _numeric_leaves(x) -> bool:
    if isinstance(x, list):
        return all(_numeric_leaves(y) for y in x)
    return isinstance(x, (int, float)) and not isinstance(x, bool)


class ManifestFields:
    """Typed access to the fields of a parsed JSON manifest, with errors naming the file.

    Parameters
    ----------
    path : str or os.PathLike
        The manifest (for messages).
    error : FileFormatError subclass
        Raised as ``error(path, problem)``.
    """

    def __init__(self, path: str | os.PathLike, error: type[FileFormatError] = FileFormatError):
        self.path = Path(path)
        self.error = error

    def fail(self, problem: str):
        raise self.error(self.path, problem)

    def get(self, obj: dict, key: str, where: str = ""):
        if not isinstance(obj, dict):
            self.fail(f"{where or 'top level'} must be a JSON object")
        if key not in obj:
            self.fail(f"missing key '{where}{key}'")
        return obj[key]

    def string(self, obj: dict, key: str, where: str = "") -> str:
        v = self.get(obj, key, where)
        if not isinstance(v, str):
            self.fail(f"'{where}{key}' must be a string, got {v!r}")
        return v

    def number(self, obj: dict, key: str, where: str = "", *, allow_null: bool = False) -> float | None:
        import math

        v = self.get(obj, key, where)
        if v is None and allow_null:
            return None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"'{where}{key}' must be a number, got {v!r}")
        if not math.isfinite(v):
            self.fail(f"'{where}{key}' is not finite ({v})")
        return float(v)

    def integer(self, obj: dict, key: str, where: str = "") -> int:
        v = self.get(obj, key, where)
        if isinstance(v, bool) or not isinstance(v, int):
            self.fail(f"'{where}{key}' must be an integer, got {v!r}")
        return int(v)

    def array(self, obj: dict, key: str, where: str = "", *, shape: tuple | None = None):
        """A finite float64 array; ``shape`` may use -1 for a free axis."""
        import numpy as np

        v = self.get(obj, key, where)
        if not _numeric_leaves(v):
            self.fail(f"'{where}{key}' must be a (nested) list of numbers")
        try:
            a = np.array(v, dtype=np.float64)
        except (TypeError, ValueError):  # ragged
            self.fail(f"'{where}{key}' must be a rectangular (nested) list of numbers")
        if shape is not None:
            ok = a.ndim == len(shape) and all(s == -1 or s == n for s, n in zip(shape, a.shape))
            if not ok:
                want = "(" + ", ".join("n" if s == -1 else str(s) for s in shape) + ")"
                self.fail(f"'{where}{key}' must have shape {want}, got {a.shape}")
        if not np.isfinite(a).all():
            self.fail(f"'{where}{key}' has non-finite values")
        return a

    def mapping(self, obj: dict, key: str, where: str = "", *, default=None) -> dict:
        if default is not None and isinstance(obj, dict) and key not in obj:
            return dict(default)
        v = self.get(obj, key, where)
        if not isinstance(v, dict):
            self.fail(f"'{where}{key}' must be a JSON object")
        return v

    def items(self, obj: dict, key: str, where: str = "") -> list:
        v = self.get(obj, key, where)
        if not isinstance(v, list):
            self.fail(f"'{where}{key}' must be a list")
        return v


def check_schema(fields: ManifestFields, d: dict, *, fmt: str, version: int) -> None:
    """Check ``format`` (if present), ``schema_version`` and ``units == "mm"`` of a manifest."""
    if "format" in d and d["format"] != fmt:
        fields.fail(f"format is {d['format']!r}, expected {fmt!r}")
    v = fields.get(d, "schema_version")
    if isinstance(v, bool) or v != version:  # true == 1 in Python, not in a schema
        raise SchemaVersionError(fields.path, f"schema_version {v!r} is not supported (this faceskin reads version {version})")
    units = fields.get(d, "units")
    if units != "mm":
        fields.fail(f"units must be 'mm', got {units!r}")
