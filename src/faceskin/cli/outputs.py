"""Output paths of the CLI commands, checked before any work starts (issue 18: never destroy a user's data).

A command writes only a bundle of its own kind, never over its own input and
never over a folder holding anything else. The library's writers refuse the
same things at commit time (:func:`faceskin.io.atomic.check_replaceable`);
checking here first means a wrong path fails in a second, not after an hour's
fit, and the message can say that the output is the command's input.
"""

from __future__ import annotations

import os
from pathlib import Path

from faceskin.errors import FileFormatError, OutputExistsError
from faceskin.io.atomic import check_replaceable


def _real(path: str | os.PathLike) -> Path:
    return Path(os.path.realpath(os.path.abspath(os.fspath(path))))


def check_creatable(out: str | os.PathLike) -> None:
    """Refuse, before the work, an output whose folder cannot be made or written (a path through a file, say).

    Raises
    ------
    FileFormatError
        Naming ``out`` and the ancestor that is in the way.
    """
    parent = Path(os.path.abspath(os.fspath(out))).parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise FileFormatError(out, f"cannot be created: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FileFormatError(out, f"cannot be created: the folder {parent} is not writable")


def check_output(out: str | os.PathLike, *, manifest: str | None, overwrite: bool,
                 inputs: tuple[str | os.PathLike | None, ...] = (), inside_ok: bool = False) -> None:
    """Refuse ``out`` if it is, contains or lies inside one of ``inputs``, holds what the command may not replace,
    or cannot be created (:func:`check_creatable`).

    Paths are compared after resolving symbolic links and ``..``, so that
    ``cap``, ``./cap/`` and a link to ``cap`` are the same input. With
    ``inside_ok`` an output inside an input folder is allowed (``faceskin
    analyze DB DB/analysis``: a database keeps its analysis there).

    Raises
    ------
    OutputExistsError
        Naming ``out`` and saying how to proceed.
    """
    real_out = _real(out)
    for inp in inputs:
        if inp is None:
            continue
        real_in = _real(inp)
        if real_in == real_out:
            raise OutputExistsError(out, f"is this command's input {os.fspath(inp)}; refusing to write over it "
                                         "(choose another output path)")
        if real_out in real_in.parents:
            raise OutputExistsError(out, f"holds this command's input {os.fspath(inp)}; refusing to replace it "
                                         "(choose another output path)")
        if real_in in real_out.parents and not inside_ok:
            raise OutputExistsError(out, f"is inside this command's input {os.fspath(inp)}; refusing to write "
                                         "there (choose a path outside it)")
    check_replaceable(out, manifest=manifest, overwrite=overwrite)
    check_creatable(out)
