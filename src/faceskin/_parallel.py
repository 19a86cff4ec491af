"""Chunked thread parallelism for GIL-free numba kernels, and its argument checks (shared by model/ and fit/).

The kernels are compiled with ``nogil=True``, so plain Python threads run them
in parallel without numba's threading layer (safe under Dask's threads and
after ``fork``).
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from faceskin.errors import InputError


def positive_int(value, what: str, *, expected: str = "a positive integer") -> int:
    """``value`` as an int >= 1; an InputError naming ``what`` otherwise (``expected``: what the message asks for)."""
    try:
        n = int(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be {expected}, got {value!r}") from None
    if n < 1:
        raise InputError(f"{what} must be >= 1, got {n}")
    return n


def resolve_workers(workers) -> int:
    """``workers`` as a positive int (None: every core); InputError otherwise."""
    if workers is None:
        return os.cpu_count() or 1
    return positive_int(workers, "workers", expected="a positive integer or None")


def parallel_for(kernel, n_items: int, args: tuple, workers, *, min_items: int) -> None:
    """Run ``kernel(*args, start, stop)`` over ``[0, n_items)`` in chunks on threads.

    Fewer than ``min_items`` items run on the calling thread; otherwise at
    most one worker per ``min_items // 2`` items, four chunks per worker.
    """
    workers = min(resolve_workers(workers), max(1, n_items // max(1, min_items // 2)))
    if workers == 1 or n_items < min_items:
        kernel(*args, 0, n_items)
        return
    kernel(*args, 0, 0)  # compile / load from the cache on this thread first
    bounds = np.linspace(0, n_items, 4 * workers + 1).astype(np.int64)
    with ThreadPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(kernel, *args, int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
        for fut in futures:
            fut.result()
