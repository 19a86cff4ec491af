"""Per-tile work in this process, on local worker processes, or on a Dask cluster.

The fit's per-tile stages (the NNLS of every lumitexel against the full basis
and its refit against the NMF basis, :mod:`faceskin.fit.pipeline`) are
independent tile by tile: each lumitexel's NNLS problem is solved on its own
(:mod:`faceskin.fit.nnls`), so where a tile is solved does not change a
bit of its result. :func:`map_tiles` runs ``func(tile, *extra(tile), *shared)``
for every tile and yields ``(tile, result)`` in tile order, wherever the
``scheduler`` says:

``None``
    In this process, tile after tile (the single-process fit).
``"processes"`` or ``"processes:N"``
    A ``distributed.LocalCluster`` of ``N`` worker processes (default: one per
    core) with one thread each, started for the job and closed after it.
``"tcp://HOST:PORT"`` (any other string)
    An existing Dask scheduler (``dask scheduler`` on one machine,
    ``dask worker tcp://HOST:PORT`` on each worker machine). Every worker must
    run the same environment (it imports ``faceskin`` and must report the same
    ``faceskin.__version__``; checked on connecting). An address that is
    malformed, unreachable, not a Dask scheduler, or has no worker within the
    time limits is an :class:`~faceskin.errors.InputError` naming the address.
a :class:`TilePool` or a ``distributed.Client``
    Already open (shared between several calls; not closed here).

Data movement: the ``shared`` arguments (e.g. the basis, ~344 MB for the
default 59 BRDFs, and the fit options) are scattered to every worker once per
:func:`map_tiles` call (``broadcast=True``), not once per task. The tiles are
streamed: each (with its ``extra`` arguments) is scattered to one worker as
data, not put in the task graph the scheduler holds; at most
``IN_FLIGHT_PER_SLOT`` tasks per worker thread are submitted or waiting to be
collected, so neither the tiles of a memory-mapped store nor their results
are ever all in memory; earlier tiles go first (priority), and progress is
shown as tiles complete.

Threads: a task's NNLS problems run on threads over every core of its
machine (:mod:`faceskin._parallel`), whatever the worker's thread count.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator

from faceskin._parallel import positive_int
from faceskin.errors import InputError

__all__ = ["CONNECT_TIMEOUT_S", "IN_FLIGHT_PER_SLOT", "WORKER_TIMEOUT_S", "TilePool", "map_tiles"]

CONNECT_TIMEOUT_S = 10.0
"""Seconds to reach a scheduler before giving up."""
WORKER_TIMEOUT_S = 60.0
"""Seconds to wait for a scheduler's first worker."""
IN_FLIGHT_PER_SLOT = 3
"""Tasks submitted but not yet collected, per worker thread."""
LOCAL_PROCESSES = "processes"


class TilePool:
    """Where :func:`map_tiles` runs the tiles: this process, local processes, or a Dask cluster.

    Parameters
    ----------
    scheduler : None, str, or distributed.Client
        See the module docstring: None (this process), ``"processes"`` /
        ``"processes:N"`` (a LocalCluster), a scheduler address such as
        ``"tcp://10.0.0.1:8786"``, or an open Client (left open on
        :meth:`close`).
    n_workers : int, optional, keyword-only
        Worker processes of a LocalCluster (default: ``N`` of
        ``"processes:N"``, else one per core).
    threads_per_worker : int, keyword-only
        Threads per LocalCluster worker.
    connect_timeout, worker_timeout : float, keyword-only
        Seconds to reach the scheduler, and to wait for its first worker.

    Raises
    ------
    InputError
        A bad ``scheduler`` value or address; the scheduler cannot be reached,
        is not a Dask scheduler, has no worker, or a worker cannot import this
        faceskin version. The message names the address and the problem.

    Notes
    -----
    Use as a context manager (``with TilePool("processes") as pool: ...``),
    or call :meth:`close`. A LocalCluster starts worker processes by
    ``spawn``: a script that makes one needs the ``if __name__ == "__main__":``
    guard (the ``faceskin`` command has it).
    """

    def __init__(self, scheduler=None, *, n_workers: int | None = None, threads_per_worker: int = 1,
                 connect_timeout: float = CONNECT_TIMEOUT_S, worker_timeout: float = WORKER_TIMEOUT_S):
        self.scheduler = scheduler
        self.client = None
        self._cluster = None
        self._owns_client = False
        if scheduler is None:
            return
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - dask is a dependency
            raise InputError(f"a Dask scheduler was given ({scheduler!r}) but dask.distributed "
                             f"cannot be imported ({exc})") from None
        if isinstance(scheduler, Client):
            self.client = scheduler
            return
        if not isinstance(scheduler, str) or not scheduler.strip():
            raise InputError(f"scheduler must be None, 'processes[:N]', a Dask scheduler address "
                             f"('tcp://host:8786') or a distributed.Client, got {scheduler!r}")
        scheduler = scheduler.strip()
        if scheduler == LOCAL_PROCESSES or scheduler.startswith(LOCAL_PROCESSES + ":"):
            self._start_local(scheduler, n_workers, threads_per_worker)
        else:
            self._connect(scheduler, float(connect_timeout), float(worker_timeout))

    # ------------------------------------------------------------ opening ---
    def _start_local(self, spec: str, n_workers, threads_per_worker) -> None:
        from distributed import Client, LocalCluster

        if spec != LOCAL_PROCESSES and n_workers is None:
            n_workers = spec.split(":", 1)[1]
        n = positive_int((os.cpu_count() or 1) if n_workers is None else n_workers, f"{spec!r}: worker processes")
        t = positive_int(threads_per_worker, f"{spec!r}: threads per worker")
        self._cluster = LocalCluster(n_workers=n, threads_per_worker=t, processes=True,
                                     dashboard_address=":0")  # any free port: 8787 may be taken
        try:
            self.client = Client(self._cluster, set_as_default=False)
        except BaseException:
            self._cluster.close()
            raise
        self._owns_client = True

    def _connect(self, address: str, connect_timeout: float, worker_timeout: float) -> None:
        from distributed import Client

        kind = _identify(address, connect_timeout)
        if kind != "Scheduler":
            raise InputError(f"Dask scheduler {address!r}: that is a Dask {kind}, not a scheduler; give the "
                             f"address `dask scheduler` printed")
        try:
            client = Client(address, timeout=connect_timeout, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"Dask scheduler {address!r}: cannot connect ({exc})") from None
        self.client, self._owns_client = client, True
        try:
            try:
                client.wait_for_workers(1, timeout=worker_timeout)
            except (TimeoutError, OSError):
                raise InputError(f"Dask scheduler {address!r}: no worker connected within {worker_timeout:g} s; "
                                 f"start some with `dask worker {address}`") from None
            self._check_workers(address)
        except BaseException:
            self.close()
            raise

    def _check_workers(self, address: str) -> None:
        """Every worker imports the same faceskin (the tasks are this package's functions)."""
        import faceskin

        def probe():  # by value: runs even where faceskin is missing
            try:
                import faceskin as fs

                return str(fs.__version__)
            except Exception as exc:  # noqa: BLE001 - reported below
                return f"cannot import faceskin ({type(exc).__name__}: {exc})"

        versions = self.client.run(probe)
        bad = {w: v for w, v in versions.items() if v != faceskin.__version__}
        if bad:
            w, v = next(iter(bad.items()))
            raise InputError(f"Dask scheduler {address!r}: {len(bad)} of {len(versions)} workers do not run "
                             f"faceskin {faceskin.__version__} (e.g. {w}: {v}); every worker needs the same "
                             f"environment")

    # ------------------------------------------------------------ running ---
    @property
    def n_slots(self) -> int:
        """Worker threads (1 in this process)."""
        if self.client is None:
            return 1
        return max(1, sum(self.client.nthreads().values()))

    def map(self, func: Callable, tiles: Iterable, *shared, extra: Callable | None = None,
            progress: bool = False, label: str = "tiles", total: int | None = None) -> Iterator[tuple]:
        """``(tile, func(tile, *extra(tile), *shared))`` for every tile, in tile order (see :func:`map_tiles`)."""
        from faceskin._progress import progress as progress_bar

        if total is None and hasattr(tiles, "__len__"):
            total = len(tiles)
        with progress_bar(label, total, progress) as bar:
            if self.client is None:
                for tile in tiles:
                    out = func(tile, *(extra(tile) if extra is not None else ()), *shared)
                    bar.advance()
                    yield tile, out
                return
            yield from self._map_dask(func, tiles, shared, extra, bar.advance)

    def _map_dask(self, func, tiles, shared, extra, advance) -> Iterator[tuple]:
        client = self.client
        scattered = client.scatter(list(shared), broadcast=True, hash=False) if shared else []
        limit = max(2, IN_FLIGHT_PER_SLOT * self.n_slots)
        pending: deque = deque()
        source = iter(tiles)
        k = 0
        try:
            while True:
                while len(pending) < limit:
                    tile = next(source, None)
                    if tile is None:
                        break
                    # the tile's data goes to a worker as data, not inside the task graph (which the
                    # scheduler would hold, and which distributed warns about above a few MB)
                    data = client.scatter([tile, *(extra(tile) if extra is not None else ())], hash=False)
                    fut = client.submit(func, *data, *scattered, pure=False, priority=-k)
                    pending.append((tile, fut, data))
                    k += 1
                if not pending:
                    return
                tile, fut, data = pending.popleft()
                out = fut.result()
                for f in (fut, *data):
                    f.release()
                advance()
                yield tile, out
        finally:
            if pending:
                client.cancel([f for _, f, _ in pending])
                for _, _, data in pending:
                    client.cancel(data)
            for f in scattered:
                f.release()

    # ------------------------------------------------------------ closing ---
    def close(self) -> None:
        """Close the client and the LocalCluster this pool opened (an open Client given to it stays open)."""
        if self.client is not None and self._owns_client:
            self.client.close()
        self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __enter__(self) -> TilePool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        where = "this process" if self.client is None else f"{self.client.scheduler.address}, {self.n_slots} threads"
        return f"TilePool({where})"


def _identify(address: str, timeout: float) -> str:
    """The ``type`` a Dask server at ``address`` reports ("Scheduler", "Worker", ...); InputError if none answers.

    A plain RPC on a private event loop (in its own thread, so that it also
    works under a running loop) before any Client exists: a Client whose
    connection fails would block for its close timeout when collected.
    """
    import asyncio
    from concurrent.futures import ThreadPoolExecutor

    from distributed.core import rpc

    async def ask():
        async with rpc(address, timeout=timeout) as r:
            return await asyncio.wait_for(r.identity(), 2 * timeout)  # connecting has its own `timeout`

    try:
        with ThreadPoolExecutor(max_workers=1) as ex:
            info = ex.submit(asyncio.run, ask()).result()
    except (OSError, TimeoutError, asyncio.TimeoutError) as exc:
        why = f" ({exc})" if str(exc) else ""
        raise InputError(f"Dask scheduler {address!r}: no answer within {timeout:g} s{why}; "
                         f"start one with `dask scheduler` or use 'processes'") from None
    except ValueError as exc:
        raise InputError(f"Dask scheduler {address!r}: not a scheduler address ({exc}); "
                         f"expected e.g. tcp://10.0.0.1:8786") from None
    except Exception as exc:  # noqa: BLE001 - a peer that answers but does not speak the Dask protocol
        raise InputError(f"Dask scheduler {address!r}: the peer is not a Dask scheduler (its reply gave "
                         f"{type(exc).__name__})") from None
    return str(info.get("type", "server")) if isinstance(info, dict) else "server"


def map_tiles(func: Callable, tiles: Iterable, *shared, scheduler=None, extra: Callable | None = None,
              progress: bool = False, label: str = "tiles", total: int | None = None) -> Iterator[tuple]:
    """Run ``func(tile, *extra(tile), *shared)`` on every tile; yield ``(tile, result)`` in tile order.

    Parameters
    ----------
    func : callable
        A module-level function (workers import it by name).
    tiles : iterable
        The tiles (e.g. :meth:`LumitexelStore.tiles`); consumed lazily, at
        most ``IN_FLIGHT_PER_SLOT`` per worker thread ahead of the results.
    *shared
        Arguments common to every tile (the basis, the options), sent to each
        worker once.
    scheduler : None, str, TilePool or distributed.Client, keyword-only
        Where to run (module docstring). A string opens a :class:`TilePool`
        for this call only and closes it after the last tile.
    extra : callable, optional, keyword-only
        ``extra(tile) -> tuple`` of per-tile arguments (e.g. the tile's slice
        of the albedo), computed just before the tile is submitted.
    progress : bool, keyword-only
        Show a progress bar (rich) of the completed tiles.
    label : str, keyword-only
        The progress bar's name.
    total : int, optional, keyword-only
        Number of tiles (for the bar; default ``len(tiles)`` where defined).

    Yields
    ------
    (tile, result)
        In the order of ``tiles``. An exception raised by ``func`` on a
        worker is raised here (the remaining tasks are cancelled).

    Raises
    ------
    InputError
        A bad ``scheduler`` (:class:`TilePool`).
    """
    if isinstance(scheduler, TilePool):
        yield from scheduler.map(func, tiles, *shared, extra=extra, progress=progress, label=label, total=total)
        return
    with TilePool(scheduler) as pool:
        yield from pool.map(func, tiles, *shared, extra=extra, progress=progress, label=label, total=total)
