"""``faceskin render MODEL OUT.png``: render a model bundle."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer
from rich.console import Console

from faceskin.errors import InputError


def _vector(text: str, what: str, n: int = 3) -> np.ndarray:
    try:
        v = np.array([float(x) for x in text.split(",")])
    except ValueError:
        raise InputError(f"{what}: expected {n} comma-separated numbers, got {text!r}") from None
    if v.shape != (n,):
        raise InputError(f"{what}: expected {n} comma-separated numbers, got {text!r}")
    return v


def parse_light(text: str):
    """``x,y,z`` (mm) or ``x,y,z:I`` or ``x,y,z:r,g,b`` -> a point Light aimed at the head."""
    from faceskin.model.calibration import Light

    pos_text, _, inten_text = text.partition(":")
    pos = _vector(pos_text, "--light position")
    dist2 = float(pos @ pos)
    if inten_text:
        parts = inten_text.split(",")
        inten = np.full(3, float(parts[0])) if len(parts) == 1 else _vector(inten_text, "--light intensity")
    else:
        inten = np.full(3, dist2)  # irradiance ~1 at the head centre
    return Light(position=pos, intensity=inten)


def default_camera(model, size: int, *, eye=None, face_mm: float = 260.0):
    """A camera 700 mm in front of the face (or at ``eye``) framing a ``face_mm`` tall region.

    It looks at a point 60 mm behind the frontmost vertex (the nose tip on a
    face looking towards +z), so busts and whole heads are framed on the face.
    """
    from faceskin.model.calibration import Camera
    from faceskin.rig.dome import look_at

    v = model.mesh.vertices
    tip = v[np.argmax(v[:, 2])]
    target = tip - np.array([0.0, 0.0, 60.0])
    eye = target + np.array([0.0, 0.0, 700.0]) if eye is None else np.asarray(eye, float)
    r, t = look_at(eye, target)
    f = size * np.linalg.norm(eye - target) / face_mm
    return Camera(K=[[f, 0, size / 2], [0, f, size / 2], [0, 0, 1]], R=r, t=t, width=size, height=size, name="render")


def render(
    model_path: Path = typer.Argument(..., help="Model bundle."),
    out: Path = typer.Argument(..., help="Output PNG (an EXR of the same name is written beside it)."),
    size: int = typer.Option(1024, "--size", help="Image size (square) of the default camera."),
    camera: str | None = typer.Option(None, "--camera", help="RIG.json:INDEX, or x,y,z of the eye (looks at the face)."),
    light: list[str] = typer.Option([], "--light", help="x,y,z[:I] point light in mm (repeatable)."),
    env: Path | None = typer.Option(None, "--env", help="Lat-long environment map (EXR, linear RGB)."),
    subsurface: str = typer.Option("hierarchical", "--subsurface", help="hierarchical | texture | brdf | none"),
    spp: int = typer.Option(4, "--spp", help="Samples per pixel (a square number)."),
    components: bool = typer.Option(False, "--components", help="Also write surface / subsurface / brdf images."),
    exposure: float = typer.Option(1.0, "--exposure", help="PNG exposure multiplier."),
) -> None:
    """Render a model with a camera and point lights and/or an environment map."""
    from faceskin.io.exr import read_rgb, write_rgb
    from faceskin.io.model_bundle import read_model
    from faceskin.io.png import write_png
    from faceskin.render.renderer import Renderer, RenderOptions

    model = read_model(model_path)
    if camera and ":" in camera and camera.rsplit(":", 1)[0].endswith(".json"):
        from faceskin.io.rig_json import read_rig

        rig_path, idx = camera.rsplit(":", 1)
        rig = read_rig(rig_path)
        cam = rig.cameras[int(idx)]
    elif camera:
        cam = default_camera(model, size, eye=_vector(camera, "--camera"))
    else:
        cam = default_camera(model, size)
    lights = [parse_light(s) for s in light]
    if env is not None:
        lights.append(read_rgb(env).astype(np.float64))
    if not lights:
        lights = [parse_light("300,250,700")]
    res = Renderer(model, RenderOptions(subsurface=subsurface, spp=spp)).render(cam, lights)
    write_png(out, res.radiance, exposure=exposure)
    write_rgb(out.with_suffix(".exr"), res.radiance)
    if components:
        for name in ("surface", "subsurface", "brdf"):
            write_png(out.with_name(f"{out.stem}_{name}.png"), getattr(res, name), exposure=exposure)
    Console().print(f"wrote {out}")
