"""Atomic writes of files and bundle directories (ARCHITECTURE.md "On-disk bundles").

A killed job must never leave a half-written file or bundle that reads as
whole. Everything is first written into a *temporary sibling* (same parent, so
the final rename stays on one filesystem) with a hidden name that records the
writer::

    .<name>.tmp-<host>-<pid>-<token>[<suffix>]   the new content being written
    .<name>.old-<host>-<pid>-<token>             the previous bundle, while it is replaced

and only a complete result is renamed to ``<name>``.

Files (:func:`atomic_file`): write the temporary file, then ``os.replace``; a
reader sees either the old or the new file, never a prefix.

Directories (:func:`atomic_dir`): a directory cannot be ``os.replace``-d onto a
non-empty one, so the commit is

1. on Linux, ``renameat2(RENAME_EXCHANGE)`` swaps the temporary and the target
   in one atomic step (no window at all); the swapped-out old bundle is renamed
   to an ``.old-`` sibling and deleted;
2. elsewhere (or on a filesystem that refuses the exchange), rename the target
   to the ``.old-`` sibling, rename the temporary into place, delete the old one.
   Between the two renames (two system calls, microseconds) nothing is at
   ``<name>``: a process killed exactly there leaves the old bundle complete
   under ``.old-`` and the new one complete under ``.tmp-``.

A bundle is *complete* only if its manifest (``model.json``, ``rig.json``)
exists; writers write it LAST inside the temporary directory, and
:func:`atomic_dir` refuses to commit a directory without it.

A commit replaces only what it may (:func:`check_replaceable`, run when the
writer starts and again just before the swap): nothing, an empty folder, or a
bundle *of its own kind* (the target holds the same manifest file), and that
one only with ``overwrite=True``. A folder holding anything else (a user's
files, a bundle of another kind) is never removed: the writer raises
:class:`~faceskin.errors.OutputExistsError` before it writes anything. The
reason: the swap deletes the displaced folder, and a dome capture or a
user's thesis cannot be taken again.

An operating-system error while a bundle or file is written names the
user's path (:func:`user_path`), never the hidden temporary.

Leftovers of a killed writer are handled by :func:`recover` (called by every
bundle writer before it starts and by every bundle reader before it reads):
entries of *this host* whose writer pid is dead are stale. If the target
exists they are deleted; if it is absent (killed inside the window of 2.) the
``.old-`` bundle is restored (or, failing that, a complete ``.tmp-`` one is
promoted), so a reader never sees a missing bundle it had before. Entries of
live writers and of other hosts (shared filesystems) are never touched, and no
reader ever opens a temporary sibling: readers only open ``<name>``, and refuse
a path whose name is a temporary one (:func:`is_temp_name`).

The protection is against killed processes. With ``durable=True`` the files
and directories are also ``fsync``-ed before the rename, so that the rename is
not reordered before the data on a power loss (slower).

Concurrent writers of the *same* target are not supported (the last commit
wins; the fallback path may raise ``OSError``).

The JSON manifests of the bundles are in :mod:`faceskin.io.manifest`.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import re
import secrets
import shutil
import socket
import sys
from collections.abc import Iterator
from pathlib import Path

from faceskin.errors import FaceskinError, FileFormatError, OutputExistsError

__all__ = [
    "MANIFEST_KINDS", "atomic_dir", "atomic_file", "check_replaceable", "exchange_paths", "is_temp_name", "recover",
    "temp_sibling", "user_path",
]

_TEMP_RE = re.compile(r"^\.(?P<name>.+)\.(?P<kind>tmp|old)-(?P<host>[A-Za-z0-9_.]+)-(?P<pid>\d+)-(?P<token>[0-9a-f]{8})")


def _host() -> str:
    host = re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname()) or "host"
    return host[:64]


def temp_sibling(path: Path, kind: str = "tmp", suffix: str = "") -> Path:
    """A fresh name beside ``path`` for this process's temporary (``kind="tmp"``) or displaced (``"old"``) copy.

    ``.NAME.KIND-HOST-PID-TOKEN``: :func:`recover` removes it once the process
    ``PID`` on ``HOST`` is gone, and never while it lives.
    """
    if kind not in ("tmp", "old"):
        raise ValueError(f"kind must be 'tmp' or 'old', got {kind!r}")
    return path.parent / f".{path.name}.{kind}-{_host()}-{os.getpid()}-{secrets.token_hex(4)}{suffix}"


def is_temp_name(name: str) -> bool:
    """True if ``name`` is the name of a temporary sibling made by this module."""
    return _TEMP_RE.match(name) is not None


def user_path(path: str | os.PathLike | None) -> str | None:
    """``path`` with every temporary component (``.NAME.tmp-HOST-PID-TOKEN...``) replaced by ``NAME``.

    Used in error messages, so that a user reads the bundle or file they asked
    for, not the hidden sibling it was being written as.
    """
    if path is None:
        return None
    text = os.fsdecode(path) if isinstance(path, bytes) else os.fspath(path)
    parts = text.split(os.sep)
    for i, part in enumerate(parts):
        m = _TEMP_RE.match(part)
        if m is not None:
            parts[i] = m["name"]
    return os.sep.join(parts)


# The manifest file that marks each kind of bundle faceskin writes: what a folder is, in error messages.
MANIFEST_KINDS = {
    "model.json": "model bundle",
    "rig.json": "capture bundle",
    "basis.json": "basis folder",
    "database.json": "face database",
    "lumitexels.json": "lumitexel store",
    "analysis.json": "analysis folder",
}


def _kind_of(path: Path) -> str | None:
    """The kind of faceskin bundle ``path`` is (by its manifest file), or None."""
    for name, kind in MANIFEST_KINDS.items():
        if (path / name).is_file():
            return kind
    return None


def check_replaceable(path: str | os.PathLike, *, manifest: str | None, overwrite: bool = True) -> None:
    """Refuse, before anything is written, to replace what ``path`` holds unless it is ours to replace.

    Parameters
    ----------
    path : str or os.PathLike
        The bundle directory about to be written.
    manifest : str or None
        The manifest file of the bundle kind being written (``"model.json"``).
    overwrite : bool
        Whether an existing bundle of the same kind may be replaced.

    Raises
    ------
    OutputExistsError
        ``path`` is a file or a link, a bundle of another kind, a folder
        holding anything that is not a bundle of this kind, or (with
        ``overwrite=False``) a bundle of this kind. The message says how to
        proceed. An absent path or an empty folder is always fine.
    """
    path = Path(path)
    if not os.path.lexists(path):
        return
    if path.is_symlink():
        raise OutputExistsError(path, "is a symbolic link; refusing to replace it or what it points to "
                                      "(give the real path, or choose another output path)")
    if not path.is_dir():
        raise OutputExistsError(path, "exists and is not a folder; refusing to replace it (choose another output path)")
    try:
        entries = sorted(e for e in os.listdir(path))
    except OSError as exc:
        raise OutputExistsError(path, f"exists and cannot be listed ({exc.strerror}); refusing to replace it") from None
    if not entries:
        return
    want = MANIFEST_KINDS.get(manifest, f"bundle with {manifest}") if manifest else None
    if manifest is not None and (path / manifest).is_file():
        if overwrite:
            return
        raise OutputExistsError(path, f"is an existing {want}; pass --overwrite to replace it, or choose another path")
    kind = _kind_of(path)
    if kind is not None:
        raise OutputExistsError(
            path, f"is a {kind}, not a {want or 'folder to replace'}; refusing to replace it (choose another path)")
    shown = ", ".join(repr(e) for e in entries[:3]) + (", ..." if len(entries) > 3 else "")
    want = want or "faceskin bundle"
    raise OutputExistsError(
        path, f"is a folder that is not {'an' if want[0] in 'aeiou' else 'a'} {want} (it holds {len(entries)} "
              f"entr{'y' if len(entries) == 1 else 'ies'}: {shown}); refusing to replace it: choose a new path, "
              f"or empty or remove the folder yourself")


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` with the user's path instead of a temporary one (or instead of none: a full disk names no file)."""
    if isinstance(exc, FaceskinError):
        return exc
    filename = user_path(exc.filename) if exc.filename is not None else os.fspath(path)
    filename2 = user_path(exc.filename2)
    if filename == exc.filename and filename2 == exc.filename2:
        return exc
    new = type(exc)(exc.errno, exc.strerror or str(exc), filename, None, filename2) if exc.errno is not None \
        else OSError(exc.errno, str(exc), filename)
    return new


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    except OverflowError:
        return False
    return True


def _stale_siblings(path: Path) -> list[tuple[str, Path]]:
    """``[(kind, sibling)]`` of this host's dead writers of ``path``, newest first."""
    try:
        entries = os.listdir(path.parent)
    except FileNotFoundError:
        return []
    host = _host()
    out = []
    for entry in entries:
        m = _TEMP_RE.match(entry)
        if m is None or m["name"] != path.name or m["host"] != host:
            continue
        if _pid_alive(int(m["pid"])):
            continue
        sibling = path.parent / entry
        try:
            mtime = sibling.lstat().st_mtime
        except FileNotFoundError:
            continue
        out.append((mtime, m["kind"], sibling))
    out.sort(key=lambda item: item[0], reverse=True)
    return [(kind, sibling) for _, kind, sibling in out]


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def recover(path: str | os.PathLike, *, manifest: str | None = None) -> None:
    """Clean up (or finish) what a killed writer of ``path`` left behind.

    Parameters
    ----------
    path : str or os.PathLike
        The file or bundle directory.
    manifest : str, optional
        For a bundle directory: the file whose presence makes it complete
        (``"model.json"``). Without it (single files) a temporary is never
        promoted; a temporary directory without its manifest neither.

    Notes
    -----
    Only siblings of this host whose writer process is dead are touched. If
    ``path`` exists they are deleted. If it does not, the newest ``.old-``
    sibling (the previous complete bundle) is renamed back to ``path``; failing
    that, the newest complete ``.tmp-`` sibling is promoted (a writer killed
    between its last write and its rename). Everything else is deleted.
    """
    path = Path(path)
    stale = _stale_siblings(path)
    if not stale:
        return
    if not os.path.lexists(path):
        olds = [s for kind, s in stale if kind == "old"]
        temps = [s for kind, s in stale if kind == "tmp" and manifest is not None and (s / manifest).is_file()]
        for candidate in olds + temps:
            try:
                os.rename(candidate, path)
            except OSError:
                continue
            break
    for _, sibling in stale:
        if os.path.lexists(sibling):
            _remove(sibling)


def _fsync_path(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(root: Path) -> None:
    for dirpath, _, filenames in os.walk(root):
        for name in filenames:
            _fsync_path(Path(dirpath) / name)
        _fsync_path(Path(dirpath))


_AT_FDCWD = -100
_RENAME_EXCHANGE = 2
_renameat2 = None


def exchange_paths(a: Path, b: Path) -> bool:
    """Atomically swap two existing paths (Linux ``renameat2``); False if unsupported."""
    global _renameat2
    if not sys.platform.startswith("linux"):
        return False
    if _renameat2 is None:
        try:
            fn = ctypes.CDLL(None, use_errno=True).renameat2
        except (AttributeError, OSError):
            _renameat2 = False
            return False
        fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
        fn.restype = ctypes.c_int
        _renameat2 = fn
    if _renameat2 is False:
        return False
    rc = _renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
        return False
    raise OSError(err, os.strerror(err), os.fspath(b))


def _commit_dir(tmp: Path, path: Path) -> None:
    """Move the complete directory ``tmp`` to ``path``, replacing what is there (checked by the caller)."""
    if not os.path.lexists(path):
        os.rename(tmp, path)
        return
    if not path.is_dir() or path.is_symlink():
        raise FileFormatError(path, "exists and is not a directory; refusing to replace it with a bundle")
    old = temp_sibling(path, "old")
    if exchange_paths(tmp, path):
        # tmp now holds the previous bundle; give it its proper name, then drop it.
        os.rename(tmp, old)
    else:
        os.rename(path, old)
        try:
            os.rename(tmp, path)  # the window: between these two renames nothing is at `path`
        except BaseException:
            os.rename(old, path)
            raise
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, *, manifest: str | None = None, durable: bool = False,
               overwrite: bool = True) -> Iterator[Path]:
    """Write a bundle directory atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The bundle directory to create or replace.
    manifest : str, optional
        Name of the file that makes the bundle complete; it must exist in the
        temporary directory when the block ends (write it last), else nothing
        is committed and :class:`~faceskin.errors.FileFormatError` is raised.
    durable : bool
        ``fsync`` every file and directory before the rename.
    overwrite : bool
        Whether an existing bundle of the same kind (holding ``manifest``) may
        be replaced. Anything else at ``path`` but an empty folder is never
        replaced (:func:`check_replaceable`).

    Yields
    ------
    pathlib.Path
        An empty temporary sibling directory to write the bundle into. On a
        normal exit it replaces ``path``; on an exception it is deleted and the
        previous bundle (if any) is left untouched.

    Examples
    --------
    >>> with atomic_dir(out, manifest="model.json") as tmp:  # doctest: +SKIP
    ...     (tmp / "data.bin").write_bytes(b"...")
    ...     (tmp / "model.json").write_text("{}")
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _named(exc, path.parent) from None
    recover(path, manifest=manifest)
    check_replaceable(path, manifest=manifest, overwrite=overwrite)
    tmp = temp_sibling(path, "tmp")
    try:
        tmp.mkdir()
    except OSError as exc:
        raise _named(exc, path) from None
    try:
        yield tmp
        if manifest is not None and not (tmp / manifest).is_file():
            raise FileFormatError(path, f"internal error: bundle written without its manifest {manifest}; not committed")
        if durable:
            _fsync_tree(tmp)
        check_replaceable(path, manifest=manifest, overwrite=overwrite)  # again: the work may have taken hours
        _commit_dir(tmp, path)
        if durable:
            _fsync_path(path.parent)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        named = _named(exc, path)
        if named is exc:
            raise
        raise named from exc
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def atomic_file(path: str | os.PathLike, *, durable: bool = False) -> Iterator[Path]:
    """Write one file atomically: yield a temporary sibling path, then ``os.replace``.

    The temporary name keeps ``path``'s suffix (``.exr``, ``.png``) so that
    writers that dispatch on the extension work.

    Parameters
    ----------
    path : str or os.PathLike
        The file to create or replace.
    durable : bool
        ``fsync`` the file before and the directory after the rename.

    Yields
    ------
    pathlib.Path
        Where to write. On an exception it is deleted and ``path`` is untouched.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _named(exc, path.parent) from None
    recover(path)
    tmp = temp_sibling(path, "tmp", path.suffix)
    try:
        yield tmp
        if not tmp.is_file():
            raise FileFormatError(path, "internal error: nothing was written")
        if durable:
            _fsync_path(tmp)
        os.replace(tmp, path)
        if durable:
            _fsync_path(path.parent)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        named = _named(exc, path)
        if named is exc:
            raise
        raise named from exc
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
