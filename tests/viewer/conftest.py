"""Fixtures of the viewer tests: a small model, its assets, the server and real headless Chromium; a face of
dataset A (``a_db``) and its traits for the trait sliders.

Chromium is Debian's (``make chromium`` installs it; no browser is downloaded at
run time), driven by Playwright's Python package through ``executable_path``,
WebGL in software (SwiftShader).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"]


@pytest.fixture(scope="session")
def small_model():
    from faceskin.synth.subject import make_subject
    from faceskin.synth.traits import Traits

    return make_subject(Traits(), seed=0, size=128, shape="procedural", resolution_mm=4.0, subsurface="dipole")


@pytest.fixture(scope="session")
def small_bundle(small_model, tmp_path_factory):
    from faceskin.io.model_bundle import write_model

    path = tmp_path_factory.mktemp("viewer") / "model"
    write_model(path, small_model)
    return path


@pytest.fixture(scope="session")
def assets(small_model):
    from faceskin.viewer.assets import build_assets

    return build_assets(small_model)


@pytest.fixture(scope="session")
def server(assets):
    from faceskin.viewer.server import ViewerServer

    with ViewerServer(assets, port=0) as srv:
        yield srv


@pytest.fixture(scope="session")
def browser():
    from playwright.sync_api import sync_playwright

    assert shutil.which("chromium") or __import__("os").path.exists(CHROMIUM), "chromium missing: run `make chromium`"
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


class LoadedPage:
    """A page of the viewer with its console messages and page errors recorded."""

    def __init__(self, page):
        self.page = page
        self.console: list[tuple[str, str]] = []
        page.on("console", lambda m: self.console.append((m.type, m.text)))
        page.on("pageerror", lambda e: self.console.append(("pageerror", str(e))))

    def errors(self):
        return [m for m in self.console if m[0] in ("error", "pageerror")]

    def canvas_png(self) -> np.ndarray:
        """The canvas's own pixels after a frame (its PNG, as the screenshot button saves it; not the panel over it)."""
        import base64

        import imageio.v3 as iio

        url = self.page.evaluate("window.faceskin.frame(), document.getElementById('view').toDataURL('image/png')")
        data = base64.b64decode(url.split(",", 1)[1])
        return iio.imread(data, extension=".png")[..., :3].astype(np.float64)


def open_page(browser, url: str, size: int, **options) -> LoadedPage:
    """A new ``size`` x ``size`` page at ``url``, once its ``window.faceskin.ready`` is set."""
    loaded = LoadedPage(browser.new_page(viewport={"width": size, "height": size}, **options))
    loaded.page.goto(url)
    loaded.page.wait_for_function("window.faceskin && window.faceskin.ready === true", timeout=120_000)
    return loaded


def http_get(port: int, path: str):
    """(status, body) of ``GET path`` on 127.0.0.1:port, the raw path sent as it is (no client-side normalisation)."""
    import http.client

    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
    conn.request("GET", path)
    r = conn.getresponse()
    body = r.read()
    conn.close()
    return r.status, body


def view_cli_error(path) -> list[str]:
    """stderr's lines of ``faceskin view PATH --no-browser`` run in a child process, which must exit 2."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", "import sys; from faceskin.cli.main import main; "
                        f"sys.exit(main(['view', {str(path)!r}, '--no-browser']))"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    return r.stderr.strip().splitlines()


@pytest.fixture(scope="session")
def trait_model(a_db):
    """Dataset A's "normal" face (``a_db``, tests/conftest.py) and its traits (:class:`faceskin.viewer.traits.ViewerTraits`)."""
    from faceskin.io.database import open_database
    from faceskin.viewer.traits import open_traits

    model = open_database(a_db[0]).read_face("a-normal")
    return model, open_traits(a_db[0], model)


@pytest.fixture(scope="session")
def trait_server(trait_model):
    from faceskin.viewer.assets import build_assets
    from faceskin.viewer.server import ViewerServer

    model, traits = trait_model
    with ViewerServer(build_assets(model, traits=traits), port=0, traits=traits) as srv:
        yield srv


@pytest.fixture(scope="session")
def viewer_page(server, browser):
    loaded = open_page(browser, server.url, 320, accept_downloads=True)
    yield loaded
    loaded.page.close()
