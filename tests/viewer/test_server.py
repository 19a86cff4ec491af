"""The viewer's server: loopback only, the page and the model's assets, nothing else; and ``faceskin view``."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time

import pytest

from faceskin.viewer.server import HOST, STATIC_DIR

from .conftest import http_get as _get


def test_binds_the_loopback_interface_only(server):
    assert server.httpd.server_address[0] == "127.0.0.1"


def test_serves_the_page_and_the_assets(server, assets):
    status, body = _get(server.port, "/")
    assert status == 200 and b"viewer.js" in body
    assert _get(server.port, "/viewer.js")[0] == 200
    status, body = _get(server.port, "/assets/basis.bin")
    assert status == 200 and body == assets.files["basis.bin"]


@pytest.mark.parametrize("path", ["/../pyproject.toml", "/assets/../server.py", "/%2e%2e/server.py",
                                  "/assets/%2e%2e%2fserver.py", "/..%5cserver.py",
                                  "/assets/..", "/./viewer.js"])
def test_refuses_paths_that_could_leave_the_served_set(server, path):
    assert _get(server.port, path)[0] == 400


@pytest.mark.parametrize("path", ["/server.py", "/assets/model.json", "/static/viewer.js", "/.build-stamp",
                                  "/assets/", "//etc/passwd"])  # http.server itself collapses a leading "//"
def test_serves_nothing_else(server, path):
    assert _get(server.port, path)[0] == 404


def test_the_page_is_built():
    assert (STATIC_DIR / "viewer.js").is_file() and (STATIC_DIR / "index.html").is_file()


def test_view_of_a_bad_model_is_one_line(tmp_path, small_bundle):
    import shutil

    from .conftest import view_cli_error

    bad = tmp_path / "bad"
    shutil.copytree(small_bundle, bad)
    (bad / "albedo.exr").unlink()
    lines = view_cli_error(bad)
    assert len(lines) == 1 and lines[0].startswith("faceskin: error:") and "albedo" in lines[0], lines


def test_view_serves_a_bundle_until_interrupted(small_bundle):
    with socket.socket() as s:
        s.bind((HOST, 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from faceskin.cli.main import main; "
                             f"sys.exit(main(['view', {str(small_bundle)!r}, '--no-browser', '--port', '{port}']))"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            # a job started in the background inherits SIGINT ignored, and Python then keeps it
                            # ignored: give the child the default, as a terminal's Ctrl-C would find it
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.time() + 240
        status = None
        while time.time() < deadline:
            try:
                status, body = _get(port, "/assets/scene.json")
                break
            except OSError:
                time.sleep(0.5)
        assert status == 200 and b'"eta"' in body
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert f"http://127.0.0.1:{port}/" in out
    assert proc.returncode == 0, err
