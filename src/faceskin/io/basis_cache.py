"""The on-disk cache of the generated default basis (:func:`faceskin.model.library.default_basis`).

The 59 tables are computed, not shipped; generating them takes a few seconds on
two cores, so the linear tables are kept in one file and read back::

    <cache dir>/basis-<key>.npy    (1458000, 59) float32, linear space, numpy .npy (no pickle)

``<key>`` is :func:`faceskin.model.library.default_basis_key` (it changes with
the generator's version and any lobe parameter, so a stale file is never read);
the cache directory is :func:`default_cache_dir`. A file that cannot be read,
has the wrong shape or dtype, or holds NaN / Inf / negative values is ignored
and regenerated; writes are atomic (:func:`faceskin.io.atomic.atomic_file`),
and a cache directory that cannot be written only costs a regeneration next time.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from faceskin.errors import InputError
from faceskin.io.atomic import atomic_file
from faceskin.model.brdf import N_SAMPLES, SPACES, BRDFBasis
from faceskin.model.library import default_basis, default_basis_key, library_specs

__all__ = ["cached_default_basis", "default_cache_dir", "read_cached_tables", "write_cached_tables"]


def default_cache_dir() -> Path:
    """Where the generated basis is cached: ``$FACESKIN_CACHE_DIR``, ``$XDG_CACHE_HOME/faceskin`` or ``~/.cache/faceskin``."""
    env = os.environ.get("FACESKIN_CACHE_DIR")
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "faceskin"


def read_cached_tables(path, n_lobes: int) -> np.ndarray | None:
    """The ``(1458000, n_lobes)`` float32 tables stored at ``path``; None if missing, unreadable, of another shape /
    dtype, or holding NaN, Inf or negative values (a damaged copy: issue 18 found a NaN basis passed through to
    the fit's output, whose ``basis.npz`` was then blamed)."""
    try:
        arr = np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError):
        return None
    if not isinstance(arr, np.ndarray) or arr.shape != (N_SAMPLES, n_lobes) or arr.dtype != np.float32:
        return None
    lo, hi = arr.min(), arr.max()  # NaN propagates into both; two passes, no temporaries (about 0.06 s for the 59 tables)
    if not (lo >= 0 and np.isfinite(hi)):  # a damaged copy: regenerated, never passed on to a fit or a bundle
        return None
    return arr


def write_cached_tables(path, tables: np.ndarray) -> None:
    """Store ``tables`` at ``path`` (.npy, atomic); an unwritable cache is silently skipped."""
    try:
        with atomic_file(path) as tmp, open(tmp, "wb") as f:
            np.save(f, tables, allow_pickle=False)
    except OSError:
        pass  # a read-only cache only costs a regeneration next time


def cached_default_basis(space: str = "linear", *, use_cache: bool = True, cache_dir=None,
                         workers=None) -> BRDFBasis:
    """:func:`faceskin.model.library.default_basis`, its linear tables read from / stored in the cache.

    Parameters
    ----------
    space : "linear" or "cube-root"
        Storage space of the returned tables.
    use_cache : bool, keyword-only
        Load / store the generated linear tables in the cache directory
        (False: generate, touch no file).
    cache_dir : path, optional, keyword-only
        Overrides :func:`default_cache_dir`.
    workers : int or None, keyword-only
        Threads for the generation (None: all cores).

    Returns
    -------
    BRDFBasis
        As :func:`~faceskin.model.library.default_basis`; ``metadata["cache_key"]``
        names the file: ``basis-<cache_key>.npy``.
    """
    if space not in SPACES:
        raise InputError(f"space must be one of {SPACES}, got {space!r}")
    if not use_cache:
        return default_basis(space, workers=workers)
    path = Path(cache_dir if cache_dir is not None else default_cache_dir()) / f"basis-{default_basis_key()}.npy"
    tables = read_cached_tables(path, len(library_specs()))
    if tables is None:
        tables = default_basis("linear", workers=workers).tables
        write_cached_tables(path, tables)
    return default_basis(space, tables=tables)
