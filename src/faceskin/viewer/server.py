"""The viewer's loopback web server: the built page and one model's assets, on 127.0.0.1 only.

``http.server`` in a thread. It serves two things and nothing else:

* the page's own files, built from ``viewer/`` into ``faceskin/viewer/static/``
  (``make viewer``), by name from a fixed list read at start-up; ``/`` is the
  ``index`` page (``index.html``: the model's own shaders; ``gltf.html``: an
  exported .glb through three.js's GLTFLoader, :mod:`faceskin.viewer.glb`);
* ``/assets/<name>``: the model's assets (:func:`faceskin.viewer.assets.build_assets`),
  made in memory from the bundle, so nothing outside the model's folder is read
  and nothing is written beside it;
* with a database's traits (``faceskin view --db``, :mod:`faceskin.viewer.traits`),
  ``/edit/albedo?TRAIT=W&...``: the albedo edited by those weights, in the
  page's ``albedo.bin`` format; bad weights or an unknown trait are 400 with
  one line of JSON, ``{"error": "..."}``. Nothing is read from disk for it.

A path with ``..``, a backslash, a NUL or an encoded separator is refused (400)
before any look-up; an unknown name is 404. The server binds the loopback
address only (``127.0.0.1``), never all interfaces.
"""

from __future__ import annotations

import json
import mimetypes
import threading
import urllib.parse
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from faceskin.errors import FaceskinError, InputError
from faceskin.viewer.assets import ViewerAssets, rgba16

__all__ = ["HOST", "STATIC_DIR", "ViewerServer", "check_port", "static_files"]

HOST = "127.0.0.1"
STATIC_DIR = Path(__file__).resolve().parent / "static"
_TYPES = {".js": "text/javascript", ".html": "text/html; charset=utf-8", ".json": "application/json",
          ".bin": "application/octet-stream", ".map": "application/json"}


def static_files(static_dir: Path = STATIC_DIR, index: str = "index.html") -> dict[str, Path]:
    """The built page's files by name; InputError when the page ``index`` and its script have not been built (``make viewer``)."""
    script = {"index.html": "viewer.js"}.get(index, Path(index).stem + ".js")
    if not (static_dir / index).is_file() or not (static_dir / script).is_file():
        raise InputError(f"the viewer page is not built ({static_dir} has no {index} / {script}): run `make viewer`")
    return {p.name: p for p in sorted(static_dir.iterdir()) if p.is_file() and not p.name.startswith(".")}


def _safe_name(raw_path: str) -> str | None:
    """The request path without query, or None when it could leave the served set (``..``, ``\\``, NUL, ``%2f``)."""
    path = raw_path.split("?", 1)[0].split("#", 1)[0]
    decoded = urllib.parse.unquote(path)
    if not decoded.startswith("/") or "\\" in decoded or "\x00" in decoded:
        return None
    parts = decoded.split("/")[1:]
    if any(p in ("..", ".") for p in parts) or "//" in decoded:
        return None
    if "/" in urllib.parse.unquote(path.replace("/", "")):  # an encoded separator inside a name
        return None
    return decoded


class _Handler(BaseHTTPRequestHandler):
    server_version = "faceskin-viewer"
    protocol_version = "HTTP/1.1"

    def log_message(self, format, *args):  # noqa: A002 - the base class's name; quiet by default
        if self.server.verbose:  # type: ignore[attr-defined]
            super().log_message(format, *args)

    def do_GET(self):  # noqa: N802 - http.server's name
        self._respond(send_body=True)

    def do_HEAD(self):  # noqa: N802
        self._respond(send_body=False)

    def _respond(self, send_body: bool):
        srv = self.server
        name = _safe_name(self.path)
        if name is None:
            return self._error(HTTPStatus.BAD_REQUEST, "refused path")
        if name == "/":
            name = "/" + srv.index  # type: ignore[attr-defined]
        body, ctype = None, None
        if name == "/edit/albedo" and srv.traits is not None:  # type: ignore[attr-defined]
            return self._edit_albedo(send_body)
        if name.startswith("/assets/"):
            body = srv.assets.files.get(name[len("/assets/"):])  # type: ignore[attr-defined]
        elif name.count("/") == 1 and name[1:] in srv.static:  # type: ignore[attr-defined]
            body = srv.static[name[1:]].read_bytes()  # type: ignore[attr-defined]
        if body is None:
            return self._error(HTTPStatus.NOT_FOUND, "not found")
        ctype = _TYPES.get(Path(name).suffix) or mimetypes.guess_type(name)[0] or "application/octet-stream"
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if send_body:
            self.wfile.write(body)

    def _edit_albedo(self, send_body: bool):
        from faceskin.viewer.traits import query_weights  # analysis and editing: only with --db

        traits = self.server.traits  # type: ignore[attr-defined]
        try:
            weights = query_weights(urllib.parse.urlsplit(self.path).query, traits.names)
            body = rgba16(traits.albedo(weights))
        except FaceskinError as exc:
            return self._error(HTTPStatus.BAD_REQUEST, json.dumps({"error": str(exc)}), "application/json")
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "application/octet-stream")
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if send_body:
            self.wfile.write(body)

    def _error(self, status, text, ctype="text/plain"):
        data = text.encode()
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(data)))
        self.end_headers()
        self.wfile.write(data)


def check_port(port) -> int:
    """``port`` if it is a TCP port number (0: any free one); an :class:`InputError` otherwise."""
    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        raise InputError(f"port must be an integer in [0, 65535], got {port!r}")
    return port


class ViewerServer:
    """The page and ``assets`` served on ``http://127.0.0.1:port/`` from a daemon thread.

    ``port=0`` picks a free port (:attr:`url` says which); ``index`` is the
    page served at ``/``; ``traits`` (a :class:`faceskin.viewer.traits.ViewerTraits`
    of the same model, whose assets were built with it) serves ``/edit/albedo``.
    Use as a context manager, or :meth:`start` / :meth:`stop`.
    """

    def __init__(self, assets: ViewerAssets, *, port: int = 8765, static_dir: Path = STATIC_DIR,
                 verbose: bool = False, index: str = "index.html", traits=None):
        check_port(port)
        self.static = static_files(static_dir, index)
        try:
            self.httpd = ThreadingHTTPServer((HOST, port), _Handler)
        except OSError as exc:
            raise InputError(f"cannot listen on {HOST}:{port}: {exc.strerror or exc}") from None
        self.httpd.daemon_threads = True
        self.httpd.assets = assets  # type: ignore[attr-defined]
        self.httpd.static = self.static  # type: ignore[attr-defined]
        self.httpd.index = index  # type: ignore[attr-defined]
        self.httpd.traits = traits  # type: ignore[attr-defined]
        self.httpd.verbose = verbose  # type: ignore[attr-defined]
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return int(self.httpd.server_address[1])

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    def start(self) -> "ViewerServer":
        self._thread = threading.Thread(target=self.httpd.serve_forever, name="faceskin-viewer", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)

    def __enter__(self) -> "ViewerServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
