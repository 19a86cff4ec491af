"""The shipped numeric tables of ``model/data`` (Monte Carlo transport): read with errors that name the file."""

from __future__ import annotations

import numpy as np

from faceskin.errors import FileFormatError

__all__ = ["read_table"]


def read_table(path, what: str, keys) -> dict[str, np.ndarray]:
    """The arrays ``keys`` of the ``.npz`` table at ``path`` (``what`` it is, for the messages).

    FileFormatError naming the file when it cannot be read or lacks a key;
    other arrays in it are returned too.
    """
    path = str(path)
    try:
        with np.load(path) as z:
            d = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise FileFormatError(path, f"not a readable {what}: {exc}") from None
    missing = [k for k in keys if k not in d]
    if missing:
        raise FileFormatError(path, f"{what} lacks {', '.join(map(repr, missing))}")
    return d
