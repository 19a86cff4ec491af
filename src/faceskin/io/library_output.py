"""What a library prints to the process's stdout and stderr, captured at the file-descriptor level and in Python's.

Some libraries faceskin reads files with (OpenEXR's C core and its C++
binding) report a damaged file by *printing* to file descriptors 1 and 2
(``(EXR_ERR_BAD_CHUNK_LEADER) ...`` from the C core on descriptor 2) or
to Python's ``sys.stdout`` (``Warning: Exception raised reading pixel data
...`` from the binding) and returning nothing, besides or instead of raising. Those lines
would reach the user's terminal before faceskin's own one-line error
(issue 18: "one clean line naming the file and the real problem"), and they
hold the only account of what went wrong. :func:`captured_output` redirects
both descriptors into a temporary file, and ``sys.stdout`` / ``sys.stderr``
into a buffer, for the duration of a call, so the reader can turn the text
into its error message.

Python's own ``sys.stdout`` / ``sys.stderr`` are flushed before the
redirection and C's stdio buffers (``fflush(NULL)``) before it is undone, so
nothing printed before or after lands on the wrong side. The redirection is
process-wide, so it is serialised by a lock, and whatever the captured text
holds that the caller does not consume (another thread's output in that
window) is written back to the original descriptor when the block ends: it
is delayed, never lost. Where the descriptors cannot be duplicated (closed,
an embedded interpreter), the block runs without capturing.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
import tempfile
import threading
from collections.abc import Iterator

__all__ = ["CapturedOutput", "captured_output"]

_LOCK = threading.RLock()  # re-entrant: a nested block in the same thread redirects the redirected descriptors
_FDS = (1, 2)
_LIBC: list = []  # the C library's handle, loaded on first use (fflush)


class CapturedOutput:
    """The text captured by :func:`captured_output`: :meth:`consume` it inside the block, or read ``text`` after it."""

    def __init__(self) -> None:
        self.text = ""
        self.consumed = False
        self._read = None

    def consume(self) -> str:
        """The text printed so far in the block; it is then not written back to the terminal when the block ends."""
        if self._read is not None:
            self.text = self._read()
        self.consumed = True
        return self.text


def _flush_all() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(Exception):
            stream.flush()
    with contextlib.suppress(Exception):
        if not _LIBC:
            _LIBC.append(ctypes.CDLL(None))
        _LIBC[0].fflush(None)


@contextlib.contextmanager
def captured_output() -> Iterator[CapturedOutput]:
    """Redirect file descriptors 1 and 2 into a temporary file for the block; yield a :class:`CapturedOutput`.

    The caller reads the text with :meth:`CapturedOutput.consume` (inside the
    block, e.g. in an ``except`` clause, or after it from ``text``); text not
    consumed inside the block is written to the original ``sys.stderr`` when
    the block ends.
    """
    out = CapturedOutput()
    with _LOCK, tempfile.TemporaryFile() as sink:
        _flush_all()
        saved = []
        try:
            for fd in _FDS:
                saved.append(os.dup(fd))
        except OSError:  # no descriptors to redirect (closed): run as is
            for orig in saved:
                os.close(orig)
            yield out
            return
        streams = sys.stdout, sys.stderr
        buffer = io.StringIO()

        def read() -> str:
            _flush_all()
            sink.seek(0)
            return sink.read().decode("utf-8", errors="replace") + buffer.getvalue()

        try:
            for fd in _FDS:
                os.dup2(sink.fileno(), fd)
            sys.stdout = sys.stderr = buffer
            out._read = read
            try:
                yield out
            finally:
                text = read()
                out._read = None
                sys.stdout, sys.stderr = streams
                for fd, orig in zip(_FDS, saved):
                    os.dup2(orig, fd)
                out.text = text
                if text and not out.consumed:
                    with contextlib.suppress(Exception):
                        streams[1].write(text)
                        streams[1].flush()
        finally:
            for orig in saved:
                os.close(orig)
