"""The viewer page in real headless Chromium: loads cleanly, checks its shader chunks against the Python model,
draws, reacts to every control, and agrees with
``Renderer(model, RenderOptions(subsurface="texture", sharp_sigma_texels=0, irradiance_supersampling=1))`` (the plain
texture-space diffusion the page implements: every Gaussian blurred on the texture)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage


def _changed(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).mean())


def test_page_loads_without_console_errors(viewer_page):
    assert viewer_page.page.evaluate("window.faceskin.ready") is True
    assert viewer_page.errors() == []
    assert "triangles" in viewer_page.page.inner_text("#status")


def test_shader_chunks_match_the_python_model(viewer_page):
    """Each chunk's function on the GPU at the inputs scene.json lists, against the Python values there.

    Measured (SwiftShader): fresnel_reflectance 4e-7, surface_brdf 3.6e-4 (float16 textures), sog_weights 8e-5
    (of Rd); tolerances about 2x those (fresnel: float32 rounding).
    """
    checks = {c["name"]: c for c in viewer_page.page.evaluate("window.faceskin.checks")}
    assert set(checks) == {"fresnel_reflectance", "surface_brdf", "sog_weights"}
    assert checks["fresnel_reflectance"]["max_rel_error"] < 2e-6
    assert checks["surface_brdf"]["max_rel_error"] < 1e-3
    assert checks["sog_weights"]["max_rel_error"] < 2e-4


def test_canvas_is_not_blank(viewer_page):
    img = viewer_page.canvas_png()
    background = img[-1, -1]
    face = np.abs(img - background).sum(axis=-1) > 30
    assert face.mean() > 0.15, face.mean()
    assert img[face].std() > 5  # shaded, not a flat silhouette


@pytest.mark.parametrize("mode", ["surface", "subsurface"])
def test_each_toggle_changes_the_image(viewer_page, mode):
    page = viewer_page.page

    def choose(value):
        page.check(f"input[name=mode][value={value}]")
        page.evaluate("document.activeElement.blur()")  # no focus ring over the canvas

    choose("full")
    full = viewer_page.canvas_png()
    choose(mode)
    other = viewer_page.canvas_png()
    choose("full")
    again = viewer_page.canvas_png()
    # the surface term is weak on this subject (0.6 % of the radiance): dropping it changes the mean by 0.3 levels
    assert _changed(full, other) > 0.1
    assert _changed(full, again) == 0.0  # back to full: the same image


def test_translucency_slider_changes_the_image(viewer_page):
    page = viewer_page.page
    page.check("input[name=mode][value=subsurface]")
    page.evaluate("document.activeElement.blur()")
    before = viewer_page.canvas_png()
    page.eval_on_selector("#translucency", "el => { el.value = '3'; el.dispatchEvent(new Event('input')); }")
    after = viewer_page.canvas_png()
    assert page.inner_text("#translucency-value") == "x3.00"
    page.eval_on_selector("#translucency", "el => { el.value = '1'; el.dispatchEvent(new Event('input')); }")
    page.check("input[name=mode][value=full]")
    # mean |change| of the 8-bit codes over the whole canvas (the frame is deterministic: 0 without a change);
    # measured 0.18 since the ground truth's normal map lost its triangle facets (it was above 0.2 with them)
    assert _changed(before, after) > 0.09


def test_screenshot_button_downloads_the_canvas(viewer_page, tmp_path):
    import imageio.v3 as iio

    page = viewer_page.page
    with page.expect_download() as info:
        page.click("#screenshot")
    path = tmp_path / info.value.suggested_filename
    info.value.save_as(path)
    assert path.suffix == ".png"
    img = iio.imread(path)
    w, h = page.evaluate("[document.getElementById('view').width, document.getElementById('view').height]")
    assert img.shape[:2] == (h, w)
    assert img[..., :3].std() > 5


# the fixed view of the comparison: the default camera, one light 15 degrees up and to the right of it
SIZE = 160


def _render_fixed(page, cam, light, modes=("full", "surface", "subsurface"), loaded=None) -> dict:
    """The page's linear radiance at ``cam`` under ``light`` (one or a list; no environment), per mode; then the orbit.

    With ``loaded`` (a LoadedPage) also the canvas's PNG of the full mode at exposure 1 (``"png"``).
    """
    lights = light if isinstance(light, list) else [light]
    page.evaluate("([K, R, t, w, h, P, I]) => { window.faceskin.setPinhole(K, R, t, w, h); "
                  "window.faceskin.setLights(P, I, false); }",
                  [cam.K.tolist(), cam.R.tolist(), cam.t.tolist(), cam.width, cam.height,
                   [l.position.tolist() for l in lights], [l.intensity.tolist() for l in lights]])
    got = {}
    for mode in modes:
        page.evaluate(f"window.faceskin.setMode('{mode}')")
        r = page.evaluate("window.faceskin.renderLinear()")
        got[mode] = np.array(r["data"], np.float32).reshape(r["height"], r["width"], 3)
    if loaded is not None:
        page.evaluate("window.faceskin.setMode('full')")
        got["png"] = loaded.canvas_png()
    page.evaluate("window.faceskin.setMode('full'); window.faceskin.resetOrbit(); "
                  "window.faceskin.setLights(window.faceskin.scene.lights.map(l => l.position), "
                  "window.faceskin.scene.lights.map(l => l.intensity), true)")
    return got


@pytest.fixture(scope="module")
def comparison(small_model, viewer_page):
    from faceskin.model.calibration import Light
    from faceskin.render.cameras import default_camera
    from faceskin.render.renderer import Renderer, RenderOptions

    cam = default_camera(small_model, SIZE)
    light = Light(position=np.array([150.0, 200.0, 900.0]), intensity=np.full(3, 1.0e6))
    ref = Renderer(small_model, RenderOptions(subsurface="texture", spp=1, sharp_sigma_texels=0.0,
                                             irradiance_supersampling=1)).render(cam, [light])
    got = _render_fixed(viewer_page.page, cam, light, loaded=viewer_page)
    # skin pixels: fully covered in the Python image, lit by the page, 2 pixels in from the silhouette (where
    # a pixel's centre may fall on either side of the edge in the two rasterisers)
    skin = ndimage.binary_erosion((ref.coverage >= 1.0) & (got["full"].sum(-1) > 0), iterations=2)
    return ref, got, skin, cam, light


def _rel_rmse(got, ref, skin):
    d = got[skin] - ref[skin]
    return float(np.sqrt(np.mean(d ** 2)) / np.sqrt(np.mean(ref[skin] ** 2)))


def test_fixed_view_agrees_with_the_texture_integrator(comparison):
    """Linear radiance at exposure 1, both renderers; relative RMSE on skin pixels.

    Measured: 0.69 % (full), the subsurface alone 0.69 %, the surface term alone 6.1 % of itself (its
    tables resampled 3x in theta_d and 6x in phi_d; here it is 0.6 % of the radiance). Issue 16 asks for 5 %;
    the assertions are ~2x the measured figures.
    """
    ref, got, skin, _, _ = comparison
    assert skin.sum() > 5000
    assert _rel_rmse(got["full"], ref.radiance, skin) < 0.015
    assert _rel_rmse(got["subsurface"], ref.subsurface, skin) < 0.015
    assert _rel_rmse(got["surface"], ref.surface, skin) < 0.12
    # the silhouettes agree: no pixel the page draws that Python leaves empty
    assert int(((got["full"].sum(-1) > 0) & (ref.coverage == 0)).sum()) <= 5


def test_fixed_view_agrees_with_faceskin_render_default_options(comparison, small_model):
    """Against ``faceskin render --subsurface texture`` as it is (the renderer's default options: the
    narrowest Gaussians at the camera samples, 2x2 sub-texel irradiance), which the page does not implement.

    Measured: 2.72 % (the plain scheme itself differs from the default by 2.66 % on this scene); the
    issue's bound is 5 %, asserted as it is (twice the figure would be above it).
    """
    from faceskin.render.renderer import Renderer, RenderOptions

    ref, got, skin, cam, light = comparison
    default = Renderer(small_model, RenderOptions(subsurface="texture", spp=1)).render(cam, [light])
    assert _rel_rmse(got["full"], default.radiance, skin) < 0.05


def test_fixed_view_screenshot_agrees_in_the_same_encoding(comparison):
    """The canvas itself (sRGB, 8 bit, exposure 1: what the screenshot button saves) against the Python radiance
    through ``faceskin.io.png``'s encoding (``rint(255 srgb_encode(L))``): relative RMSE of the codes on skin
    pixels. Measured 1.37 %, twice the linear figure: the encoding stretches the shadows' differences, and the
    canvas is antialiased (MSAA) where the Python image samples pixel centres."""
    from faceskin.model.color import srgb_encode

    ref, got, skin, _, _ = comparison
    code = np.rint(srgb_encode(np.clip(ref.radiance, 0.0, 1.0)) * 255.0)
    assert got["png"].shape == code.shape
    assert _rel_rmse(got["png"], code, skin) < 0.03


def test_two_lights_each_with_its_shadow_map(small_model, viewer_page, comparison):
    """A second light from the lower left, listed first (the frontal light's shadow map is layer 1).

    Measured: 0.85 % relative RMSE (full) on skin pixels.
    """
    from faceskin.model.calibration import Light
    from faceskin.render.renderer import Renderer, RenderOptions

    _, _, _, cam, light = comparison
    side = Light(position=np.array([-600.0, -100.0, 500.0]), intensity=np.full(3, 6.0e5))
    ref = Renderer(small_model, RenderOptions(subsurface="texture", spp=1, sharp_sigma_texels=0.0,
                                             irradiance_supersampling=1)).render(cam, [light, side])
    got = _render_fixed(viewer_page.page, cam, [side, light], modes=("full",))["full"]
    skin = ndimage.binary_erosion((ref.coverage >= 1.0) & (got.sum(-1) > 0), iterations=2)
    assert _rel_rmse(got, ref.radiance, skin) < 0.017


def test_the_comparison_could_fail(comparison, viewer_page):
    """Without the page's shadow maps the cast shadows (chin, nose, lips) differ: the same measure sees it (6.4 %)."""
    ref, _, skin, cam, light = comparison
    page = viewer_page.page
    page.evaluate("window.faceskin.skin.setShadows(false)")
    try:
        got = _render_fixed(page, cam, light, modes=("full",))
    finally:
        page.evaluate("window.faceskin.skin.setShadows(true)")
    assert _rel_rmse(got["full"], ref.radiance, skin) > 0.03


@pytest.fixture(scope="module")
def cube_root_page(small_model, browser):
    """The same subject with its basis in the paper's cube-root fit space (``fs = (sum c_k b_k^(1/3))^3``)."""
    import dataclasses

    from faceskin.viewer.assets import build_assets
    from faceskin.viewer.server import ViewerServer

    from .conftest import open_page

    model = dataclasses.replace(small_model, basis=small_model.basis.to_space("cube-root"))
    with ViewerServer(build_assets(model), port=0) as srv:
        loaded = open_page(browser, srv.url, 200)
        yield model, loaded
        loaded.page.close()


def test_cube_root_space_is_respected(cube_root_page):
    """The surface term in the cube-root space: the chunk checks and the fixed view's surface image.

    Measured: surface_brdf check 4e-4; the surface image 3.1 % relative RMSE of itself (cubing after the
    sum of interpolated cube roots, as the Python does; tolerance ~2x).
    """
    from faceskin.model.calibration import Light
    from faceskin.render.cameras import default_camera
    from faceskin.render.renderer import Renderer, RenderOptions

    model, loaded = cube_root_page
    assert loaded.page.evaluate("window.faceskin.scene.fit_space") == "cube-root"
    checks = {c["name"]: c for c in loaded.page.evaluate("window.faceskin.checks")}
    assert checks["surface_brdf"]["max_rel_error"] < 1e-3
    cam = default_camera(model, SIZE)
    light = Light(position=np.array([150.0, 200.0, 900.0]), intensity=np.full(3, 1.0e6))
    ref = Renderer(model, RenderOptions(subsurface="none", spp=1)).render(cam, [light])
    got = _render_fixed(loaded.page, cam, light, modes=("surface",))["surface"]
    skin = ndimage.binary_erosion((ref.coverage >= 1.0) & (got.sum(-1) > 0), iterations=2)
    err = _rel_rmse(got, ref.surface, skin)
    assert err < 0.07
    assert loaded.errors() == []
