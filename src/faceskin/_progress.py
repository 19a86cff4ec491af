"""Progress of long jobs: a rich bar on a terminal, one line per step elsewhere (logs, CI, pipes).

A bar redraws in place and says nothing to a file, so when stdout is not a
terminal every long job (capture, lumitexels, the fit's tile passes) prints
instead a line when it starts, about every tenth of its work (at most every
``LINE_EVERY_S`` seconds apart, at least ``MIN_LINE_S`` apart) and when it ends,
each with the elapsed time and the process's memory: its resident set now and
its peak (``ru_maxrss``), the figure the kernel's OOM killer and
``/usr/bin/time -v`` see.
"""

from __future__ import annotations

import os
import resource
import sys
import time

__all__ = ["LINE_EVERY_S", "MIN_LINE_S", "StageLog", "memory_text", "peak_rss_bytes", "progress", "rss_bytes"]

LINE_EVERY_S = 60.0
"""A non-terminal progress line at least this often (seconds) while work advances."""
MIN_LINE_S = 2.0
"""... and no more often than this."""


def rss_bytes() -> int:
    """Resident set size of this process now (bytes; 0 where /proc is not available)."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far (bytes; ``ru_maxrss`` is in kB on Linux)."""
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


def memory_text() -> str:
    """``"RSS 1.23 GB (peak 2.34 GB)"``."""
    return f"RSS {rss_bytes() / 1e9:.2f} GB (peak {peak_rss_bytes() / 1e9:.2f} GB)"


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _Lines:
    """The non-terminal progress: ``label: done/total (pct %), elapsed, memory`` lines."""

    def __init__(self, label: str, total: int | None, stream):
        self.label, self.total, self.stream = label, total, stream
        self.done = 0
        self.t0 = self.t_last = time.perf_counter()
        self.next_frac = 0.1

    def __enter__(self):
        self._line("started")
        return self

    def _line(self, what: str) -> None:
        dt = time.perf_counter() - self.t0
        print(f"[{self.label}] {what}, {dt:.1f} s, {memory_text()}", file=self.stream, flush=True)

    def advance(self, n: int = 1) -> None:
        self.done += int(n)
        now = time.perf_counter()
        frac = self.done / self.total if self.total else 0.0
        due = (self.total and frac >= self.next_frac) or now - self.t_last >= LINE_EVERY_S
        if due and now - self.t_last >= MIN_LINE_S and (not self.total or self.done < self.total):
            pct = f" ({100 * frac:.0f} %)" if self.total else ""
            self._line(f"{self.done}/{self.total if self.total else '?'}{pct}")
            self.t_last = now
            while self.total and self.next_frac <= frac:
                self.next_frac += 0.1

    def __exit__(self, *exc):
        self._line(f"done {self.done}/{self.total}" if self.total else "done")
        return False


class _Bar:
    """A rich progress bar with the same interface as :class:`_Lines`."""

    def __init__(self, label: str, total: int | None):
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.bar = Progress(TextColumn(f"[bold]{label}[/]"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                            transient=False)
        self.total = total

    def __enter__(self):
        self.bar.__enter__()
        self.task = self.bar.add_task("", total=self.total)
        return self

    def advance(self, n: int = 1) -> None:
        self.bar.advance(self.task, n)

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)


class _Silent:
    def __enter__(self):
        return self

    def advance(self, n: int = 1) -> None:
        pass

    def __exit__(self, *exc):
        return False


def progress(label: str, total: int | None, enabled: bool = True, *, stream=None):
    """A context manager with ``advance(n)``: a bar on a terminal, lines elsewhere, nothing when not ``enabled``."""
    if not enabled:
        return _Silent()
    stream = sys.stdout if stream is None else stream
    return _Bar(label, total) if _is_terminal(stream) else _Lines(label, total, stream)


class StageLog:
    """Timed stages of a job: ``with log.stage("NNLS"):`` records the time and prints one line with the memory.

    ``timings`` maps each stage's name to its seconds. Lines go to stdout
    (``enabled``), on a terminal and off it alike.
    """

    def __init__(self, enabled: bool = True, *, stream=None, prefix: str = "  "):
        self.enabled, self.stream, self.prefix = enabled, stream, prefix
        self.timings: dict[str, float] = {}

    def record(self, name: str, seconds: float) -> None:
        self.timings[name] = float(seconds)
        if self.enabled:
            print(f"{self.prefix}{name}: {seconds:.1f} s, {memory_text()}", file=self.stream or sys.stdout,
                  flush=True)

    def stage(self, name: str):
        log = self

        class _Stage:
            def __enter__(self):
                self.t0 = time.perf_counter()
                return self

            def __exit__(self, exc_type, *exc):
                if exc_type is None:
                    log.record(name, time.perf_counter() - self.t0)
                return False

        return _Stage()
