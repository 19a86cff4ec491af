"""The demo's opening pictures: a real head with 2048^2 skin maps, lit as a portrait and by an HDR environment.

What a person of the field looks at first (issue 17, "the hero pictures"): the
head scan of ``../shared/refdata/heads/leeperrysmith`` (a real face's
geometry, with its own colour map) given the synthetic subject's 2048^2 maps
-- pores, fine wrinkles, the oil layer of the honest world (forehead and nose
oilier and smoother, :mod:`faceskin.synth.surface`), the transport
subsurface term (:mod:`faceskin.synth.transport`) -- rendered by the texture
path at pixel-sized irradiance texels with the adaptive pass:

* under the three-light portrait set-up of :func:`faceskin.render.studio.studio_lights`
  (soft key, fill, rim): ``hero_studio.png``, and the same render's
  components (full, surface term, subsurface, BRDF approximation: the paper's
  Figure 12), ``hero_components.png``;
* under an HDR environment (``courtyard``, CC0; median-cut into directional
  samples): ``hero_environment.png``.

Beside them, where Debian's ``chromium`` is installed (``make demo`` installs
it, as ``make test`` does), the same head in faceskin's web viewer
(three.js, its texture-space diffusion shader; :mod:`faceskin.viewer`) at the
same camera and lights, at the viewer's real-time budget of 512^2 maps, drawn
by headless Chromium's software WebGL (:func:`threejs_frame`):
``hero_threejs.png``. The viewer's lights are points (its shadow maps), its
environment lights the subsurface term only; it is a real-time renderer beside
the offline one, for a reader to compare.

One exposure is chosen per picture from the skin's own radiance (its 99th
percentile maps to 0.9 of white before the sRGB curve), not per component:
the components share the full render's exposure, so their brightness adds
up as the radiance does.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from faceskin.errors import MissingFileError

__all__ = ["HeroConfig", "hero_camera", "hero_html", "hero_pictures", "threejs_frame"]


@dataclass
class HeroConfig:
    """Sizes and lights of the hero pictures (``quick()``: the demo's quick mode)."""

    map_size: int = 2048
    render_size: int = 1024
    irradiance_size: int = 1024             # texels of ~0.4 mm: the soft lights cast no edge a finer grid would draw
    environment: str = "courtyard"
    environment_rotate_deg: float = 200.0   # the courtyard's sun in front of the face, to its right
    env_samples: int = 64
    disk_samples: int = 8                   # per studio light (soft shadows)
    spp: int = 1                            # deterministic samples: edges get the adaptive pass, pores the mips
    adaptive_spp: int = 16
    age: int = 38
    seed: int = 7
    viewer_map_size: int = 512             # the three.js frame's maps (the viewer's real-time budget)
    viewer_size: int = 512                 # and its canvas

    @classmethod
    def quick(cls) -> HeroConfig:
        return cls(map_size=256, render_size=256, irradiance_size=256, env_samples=16, disk_samples=2, spp=1,
                   adaptive_spp=4, viewer_map_size=128, viewer_size=256)


def hero_camera(model, size: int):
    """A three-quarter portrait view: 700 mm away, 25 deg to the subject's left, a little above, 210 mm tall."""
    from faceskin.render.cameras import default_camera, face_target

    az, el = np.radians(25.0), np.radians(6.0)
    eye = face_target(model) + 700.0 * np.array([np.cos(el) * np.sin(az), np.sin(el), np.cos(el) * np.cos(az)])
    return default_camera(model, size, eye=eye, face_mm=210.0)


def threejs_frame(model, camera, lights, *, timeout_s: float = 300.0) -> np.ndarray | None:
    """Linear radiance of ``model`` in faceskin's web viewer (three.js) at ``camera`` under point ``lights``.

    Headless Chromium (Debian's ``chromium``, software WebGL) loads the viewer's page served for the model
    (:class:`faceskin.viewer.server.ViewerServer`), takes the pinhole camera and the lights (their
    positions and intensities; a disk light's radius is not used: the page's shadows are shadow maps)
    and returns its float render target (``window.faceskin.renderLinear``), (H, W, 3). None when no
    chromium is installed or the viewer's page is not built (``make viewer``).
    """
    import os
    import shutil

    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not os.path.exists(chromium):
        return None
    from faceskin.viewer.assets import build_assets
    from faceskin.viewer.server import STATIC_DIR, ViewerServer

    if not (Path(STATIC_DIR) / "index.html").is_file():
        return None
    from playwright.sync_api import sync_playwright

    assets = build_assets(model)
    with ViewerServer(assets, port=0) as srv, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=["--use-angle=swiftshader",
                                                                     "--enable-unsafe-swiftshader",
                                                                     "--ignore-gpu-blocklist"])
        try:
            page = browser.new_page(viewport={"width": camera.width, "height": camera.height})
            page.goto(srv.url)
            page.wait_for_function("window.faceskin && window.faceskin.ready === true", timeout=timeout_s * 1000)
            page.evaluate("([K, R, t, w, h, P, I]) => { window.faceskin.setPinhole(K, R, t, w, h); "
                          "window.faceskin.setLights(P, I, false); window.faceskin.setMode('full'); }",
                          [np.asarray(camera.K).tolist(), np.asarray(camera.R).tolist(),
                           np.asarray(camera.t).tolist(), camera.width, camera.height,
                           [l.position.tolist() for l in lights], [l.intensity.tolist() for l in lights]])
            r = page.evaluate("window.faceskin.renderLinear()")
        finally:
            browser.close()
    return np.array(r["data"], np.float32).reshape(r["height"], r["width"], 3)


def _exposure(img: np.ndarray, coverage: np.ndarray) -> float:
    lum = img[coverage > 0.5].mean(axis=1)
    p = float(np.percentile(lum, 99)) if lum.size else 0.0
    return 0.9 / p if p > 0 else 1.0


def hero_pictures(out: Path, head_dir: Path, *, head_scale_mm: float, basis=None, config: HeroConfig | None = None,
                  world: str = "transport", world_surface: str = "oil", key_light=None) -> dict:
    """Make the subject, render it, write the PNGs into ``out``; returns their paths and timings.

    ``key_light``: also the head from the front under this one light (``head_render.png``, the demo's
    earlier picture of the scan, now with the 2048^2 maps).

    Raises :class:`~faceskin.errors.MissingFileError` when the head scan is absent.
    """
    import time

    from faceskin.io.mesh import read_mesh
    from faceskin.io.png import write_png
    from faceskin.render.cameras import default_camera
    from faceskin.render.renderer import Renderer, RenderOptions
    from faceskin.render.studio import read_environment, studio_lights
    from faceskin.synth.subject import make_subject, read_color_map
    from faceskin.synth.traits import Traits

    cfg = config or HeroConfig()
    obj = head_dir / "LeePerrySmith_converted.obj"
    if not obj.is_file():
        raise MissingFileError(obj, "the real head scan of ../shared/refdata is missing")
    out = Path(out)
    times = {}
    t = time.perf_counter()
    traits = Traits(age=cfg.age, gender="male", skin_type="caucasian", condition="normal")
    color_map = read_color_map(head_dir / "Map-COL.jpg")

    def subject(size, mesh):  # the same person at two map sizes (features do not depend on the size)
        return make_subject(traits, seed=cfg.seed, size=size, mesh=mesh, basis=basis, color_map=color_map,
                            subsurface=world, surface=world_surface)

    head = subject(cfg.map_size, read_mesh(obj, scale=head_scale_mm))
    times["subject"] = time.perf_counter() - t
    cam = hero_camera(head, cfg.render_size)
    opts = RenderOptions(subsurface="texture", irradiance_size=cfg.irradiance_size, spp=cfg.spp,
                         adaptive_spp=cfg.adaptive_spp, irradiance_supersampling=None, disk_samples=cfg.disk_samples,
                         env_samples=cfg.env_samples)
    ren = Renderer(head, opts)
    t = time.perf_counter()
    res = ren.render(cam, studio_lights())
    times["studio"] = time.perf_counter() - t
    ex = _exposure(res.radiance, res.coverage)
    paths = {"studio": out / "hero_studio.png", "components": out / "hero_components.png",
             "environment": out / "hero_environment.png"}
    write_png(paths["studio"], res.radiance, exposure=ex)
    write_png(paths["components"], np.concatenate([res.radiance, res.surface, res.subsurface, res.brdf], axis=1),
              exposure=ex)
    t = time.perf_counter()
    env = read_environment(cfg.environment, rotate_deg=cfg.environment_rotate_deg)
    eres = ren.render(cam, [env])
    times["environment"] = time.perf_counter() - t
    write_png(paths["environment"], eres.radiance, exposure=_exposure(eres.radiance, eres.coverage))
    if key_light is not None:  # the head under the demo's single key light (the render the issue looked at)
        t = time.perf_counter()
        kres = ren.render(default_camera(head, cfg.render_size), [key_light])
        times["key light"] = time.perf_counter() - t
        paths["key"] = out / "head_render.png"
        write_png(paths["key"], kres.radiance, exposure=2.0)
    t = time.perf_counter()
    small = subject(cfg.viewer_map_size, head.mesh)
    vcam = hero_camera(small, cfg.viewer_size)
    viewer_note = None
    try:
        frame = threejs_frame(small, vcam, studio_lights())
    except Exception as exc:  # the browser is an optional witness: its failure must not end the demo
        from playwright.sync_api import Error as PlaywrightError

        if not isinstance(exc, PlaywrightError):
            raise
        frame, viewer_note = None, f"the three.js frame failed in Chromium: {str(exc).splitlines()[0]}"
    if frame is not None:
        paths["threejs"] = out / "hero_threejs.png"
        write_png(paths["threejs"], frame, exposure=ex)
        times["three.js frame"] = time.perf_counter() - t
    return {"paths": paths, "seconds": times, "triangles": head.mesh.n_faces, "viewer_note": viewer_note}


def hero_html(hero: dict, out: Path, cfg: HeroConfig) -> str:
    """The report's opening section for :func:`hero_pictures`' result (paths relative to ``out``)."""
    import html

    def fig(key, caption, width):
        p = hero["paths"].get(key)
        if p is None:
            return ""
        rel = html.escape(str(Path(p).relative_to(out)))
        return (f'<figure><img src="{rel}" width="{width}"><figcaption>{html.escape(caption)}</figcaption>'
                "</figure>")

    secs = ", ".join(f"{k} {v:.0f} s" for k, v in hero["seconds"].items())
    viewer = (fig("threejs", f"the same head in faceskin's web viewer (three.js, real time; {cfg.viewer_map_size}"
                             f"^2 maps, software WebGL), the same camera and lights", 340)
              if "threejs" in hero["paths"] else
              f"<p>(No three.js frame: {html.escape(hero.get('viewer_note') or '')}"
              f"{'' if hero.get('viewer_note') else 'Debian&#39;s <code>chromium</code> or the viewer&#39;s page (<code>make viewer</code>) is missing'}.)</p>")
    return (f"<p>The Lee Perry-Smith head scan ({hero['triangles']} triangles) with a synthetic subject's "
            f"{cfg.map_size}<sup>2</sup> maps (pores, fine wrinkles, the oil layer, transport subsurface), "
            f"rendered by texture-space diffusion at {cfg.render_size}<sup>2</sup>, {cfg.spp} "
            f"sample{'s' if cfg.spp != 1 else ''} a pixel and "
            f"{cfg.adaptive_spp} at edges: a portrait key, fill and rim light (soft disk lights), and the "
            f"'{html.escape(cfg.environment)}' HDR environment (CC0, Poly Haven; {cfg.env_samples} median-cut "
            f"directions). {html.escape(secs)}.</p>"
            + fig("studio", "studio: key, fill, rim", 480) + fig("environment", "HDR environment", 480)
            + "<br>" + fig("components", "the studio render's components (Figure 12): full, surface term, "
                           "subsurface, BRDF approximation; one exposure", 960)
            + "<br>" + viewer + fig("key", "the head from the front under the demo's single key light", 340))
