"""Input checks shared by every package: real arrays, finite, signed and bounded values.

Each raises :class:`faceskin.errors.InputError` naming the argument, so that a
bad value from a user (or a file) becomes one clear line rather than a numpy
traceback; callers add the file or the context to the message where they have it.

>>> as_real([1, 2], "x").dtype
dtype('float64')
>>> positive([0.5, 0.0], "sigma")
Traceback (most recent call last):
    ...
faceskin.errors.InputError: sigma must be > 0
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from faceskin.errors import InputError

__all__ = [
    "as_real", "broadcast", "finite", "positive", "nonnegative", "nonnegative_scalar", "open_unit", "options_with",
]


def as_real(x, name: str, *, keep_float32: bool = False) -> np.ndarray:
    """``x`` as a float64 array (float32 kept as it is with ``keep_float32``); InputError if not real numbers."""
    try:
        a = np.asarray(x)
        if np.iscomplexobj(a):
            raise TypeError("complex values")
        if not (keep_float32 and a.dtype == np.float32):
            a = a.astype(np.float64, copy=False)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a real number or array: {exc}") from None
    return a


def finite(x, name: str) -> np.ndarray:
    """:func:`as_real`, and no NaN or Inf."""
    a = as_real(x, name)
    if not np.isfinite(a).all():
        raise InputError(f"{name} has NaN or infinite values")
    return a


def positive(x, name: str) -> np.ndarray:
    """:func:`finite`, and every value > 0."""
    a = finite(x, name)
    if (a <= 0).any():
        raise InputError(f"{name} must be > 0")
    return a


def nonnegative(x, name: str) -> np.ndarray:
    """:func:`finite`, and every value >= 0."""
    a = finite(x, name)
    if (a < 0).any():
        raise InputError(f"{name} must be >= 0")
    return a


def open_unit(x, name: str) -> np.ndarray:
    """:func:`finite`, and every value in the open interval (0, 1) (an albedo, a probability)."""
    a = finite(x, name)
    if ((a <= 0) | (a >= 1)).any():
        raise InputError(f"{name} must lie in (0, 1)")
    return a


def nonnegative_scalar(x, name: str, units: str = "") -> float:
    """One real number, finite and >= 0, as a float (``units`` named in the message, e.g. ``"mm"``)."""
    u = f" ({units})" if units else ""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a real number{u}, got {x!r}") from None
    if not math.isfinite(v) or v < 0.0:
        raise InputError(f"{name} must be finite and >= 0{u}, got {x!r}")
    return v


def broadcast(**arrays: np.ndarray) -> list[np.ndarray]:
    """``np.broadcast_arrays`` of the named arrays, in order; InputError naming them and their shapes if they do not.

    >>> [a.shape for a in broadcast(x=np.zeros(3), y=np.zeros((2, 1)))]
    [(2, 3), (2, 3)]
    """
    try:
        return list(np.broadcast_arrays(*arrays.values()))
    except ValueError:
        parts = [f"{name} {np.shape(a)}" for name, a in arrays.items()]
        raise InputError(f"{', '.join(parts[:-1])} and {parts[-1]} do not broadcast") from None


def options_with(cls: type, options, overrides: dict):
    """``options`` (an instance of the dataclass ``cls``; None: ``cls()``) with the fields in ``overrides`` changed.

    The one way a function that takes an options object also takes its fields
    as keywords; an unknown field or a wrong type is an InputError naming it.
    """
    if options is None:
        options = cls()
    elif not isinstance(options, cls):
        raise InputError(f"options must be a {cls.__name__}, got {type(options).__name__}")
    if not overrides:
        return options
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(cls)})
    if unknown:
        raise InputError(f"{cls.__name__} has no option {', '.join(map(repr, unknown))}")
    return dataclasses.replace(options, **overrides)
