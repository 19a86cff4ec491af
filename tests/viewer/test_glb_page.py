"""``faceskin view OUT/face.glb``: the exported .glb opens in the viewer through three.js's GLTFLoader
(issue 16: "opens in the viewer of part 1 through three.js's GLTFLoader"), in real headless Chromium."""

from __future__ import annotations

import numpy as np
import pytest

from faceskin.errors import FileFormatError


@pytest.fixture(scope="module")
def glb_path(small_model, tmp_path_factory):
    from faceskin.export.gltf import write_glb
    from faceskin.export.maps import derive_maps

    root = tmp_path_factory.mktemp("glb")
    return write_glb(root, small_model, derive_maps(small_model))


@pytest.fixture(scope="module")
def glb_page(glb_path, browser):
    from faceskin.viewer.glb import GLB_PAGE, glb_assets
    from faceskin.viewer.server import ViewerServer

    from .conftest import open_page

    with ViewerServer(glb_assets(glb_path), port=0, index=GLB_PAGE) as srv:
        loaded = open_page(browser, srv.url, 256)
        yield loaded, srv
        loaded.page.close()


def test_glb_loads_through_gltfloader_without_console_errors(glb_page, small_model):
    loaded, _ = glb_page
    assert loaded.errors() == []
    m = loaded.page.evaluate("window.faceskin.material")
    # GLTFLoader makes a MeshPhysicalMaterial from KHR_materials_ior / _specular / _volume
    assert m["type"] == "MeshPhysicalMaterial"
    assert m["ior"] == pytest.approx(small_model.eta, abs=1e-6)
    assert m["hasMap"] and m["hasNormalMap"] and m["hasRoughnessMap"] and m["hasSpecularIntensityMap"]
    assert m["thickness"] > 0 and np.isfinite(m["attenuationDistance"])
    assert loaded.page.evaluate("window.faceskin.triangles") == len(small_model.mesh.faces)
    assert loaded.page.evaluate("window.faceskin.extras.eta") == pytest.approx(small_model.eta)


def test_glb_page_draws_a_shaded_face(glb_page):
    loaded, _ = glb_page
    img = loaded.canvas_png()
    background = img[-1, -1]
    face = np.abs(img - background).sum(axis=-1) > 30
    assert face.mean() > 0.15, face.mean()
    assert img[face].std() > 5  # shaded, not a flat silhouette
    # skin-coloured: the base colour is Rd, red above blue
    assert img[face][:, 0].mean() > img[face][:, 2].mean()


def test_glb_page_serves_the_file_only(glb_page, glb_path):
    import http.client

    _, srv = glb_page
    for path, status in (("/assets/model.glb", 200), ("/assets/faceskin/albedo.exr", 404), ("/assets/../face.glb", 400),
                         ("/viewer.js", 200), ("/", 200)):
        conn = http.client.HTTPConnection(srv.httpd.server_address[0], srv.port, timeout=10)
        conn.request("GET", path)
        r = conn.getresponse()
        body = r.read()
        conn.close()
        assert r.status == status, path
        if path == "/assets/model.glb":
            assert body == glb_path.read_bytes()
        if path == "/":
            assert b"gltf.js" in body


def test_a_bad_glb_is_one_clear_error(tmp_path, glb_path):
    from faceskin.viewer.glb import glb_assets

    from .conftest import view_cli_error

    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"glTF" + glb_path.read_bytes()[4:100])  # truncated: the header's length disagrees
    with pytest.raises(FileFormatError, match="bad.glb"):
        glb_assets(bad)
    lines = view_cli_error(bad)
    assert len(lines) == 1 and lines[0].startswith("faceskin: error:") and "bad.glb" in lines[0], lines
