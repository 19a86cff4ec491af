"""``faceskin export MODEL OUT --format gltf|blender|mitsuba|pbrt``: a model bundle as a scene for another renderer.

:func:`faceskin.export.formats.export_model` does the work; the camera and
lights are ``faceskin render``'s (``--camera``, ``--light``, ``--size``), so an
export and a ``faceskin render`` of the same options show the same view.
"""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console


def export(
    model_path: Path = typer.Argument(..., help="Model bundle."),
    out: Path = typer.Argument(..., help="Output directory (replaced atomically)."),
    fmt: str = typer.Option(..., "--format", "-f", help="gltf | blender | mitsuba | pbrt"),
    size: int = typer.Option(512, "--size", help="Image size (square) of the scene's camera."),
    camera: str | None = typer.Option(None, "--camera", help="x,y,z of the eye (looks at the face), as for render."),
    light: list[str] = typer.Option([], "--light", help="x,y,z[:I] point light in mm (repeatable), as for render."),
    spp: int = typer.Option(64, "--spp", help="Samples per pixel written into the Mitsuba / pbrt scenes."),
    thickness: float = typer.Option(3.0, "--thickness", help="mm; glTF KHR_materials_volume thickness."),
) -> None:
    """Export a model to glTF 2.0 (.glb), a Blender script, a Mitsuba 3 scene or a pbrt-v4 scene."""
    from faceskin.cli.outputs import check_output
    from faceskin.errors import InputError
    from faceskin.export.formats import EXPORT_MANIFEST, FORMATS, export_model
    from faceskin.io.model_bundle import read_model
    from faceskin.render.cameras import default_camera, light_from_text, require_outside, vector_from_text

    if fmt not in FORMATS:
        raise InputError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if size < 1 or spp < 1 or not thickness > 0:
        raise InputError(f"--size and --spp must be >= 1 and --thickness > 0, got {size}, {spp}, {thickness}")
    eye = vector_from_text(camera, "--camera") if camera else None
    lights = [light_from_text(s) for s in light] or [light_from_text("300,250,700")]
    # an earlier export is replaced (the help says so); the model, a user's folder or another bundle never
    check_output(out, manifest=EXPORT_MANIFEST, overwrite=True, inputs=(model_path,))
    model = read_model(model_path)
    cam = default_camera(model, size, eye=eye)
    require_outside(model.mesh, cam.center, "--camera")
    for text, lt in zip(light, lights):
        require_outside(model.mesh, lt.position, f"--light {text}")
    main = export_model(model, out, fmt, camera=cam, lights=lights, source=model_path, spp=spp,
                        thickness_mm=thickness)
    Console().print(f"wrote {main}")
