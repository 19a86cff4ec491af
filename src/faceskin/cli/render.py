"""``faceskin render MODEL OUT.png``: render a model bundle."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from faceskin.errors import InputError
from faceskin.render.cameras import default_camera, light_from_text, require_outside, vector_from_text


def render(
    model_path: Path = typer.Argument(..., help="Model bundle."),
    out: Path = typer.Argument(..., help="Output PNG (an EXR of the same name is written beside it)."),
    size: int = typer.Option(1024, "--size", help="Image size (square) of the default camera."),
    camera: str | None = typer.Option(None, "--camera", help="RIG.json:INDEX, or x,y,z of the eye (looks at the face)."),
    light: list[str] = typer.Option([], "--light", help="x,y,z[:I] point light in mm (repeatable)."),
    env: str | None = typer.Option(None, "--env", help="Lat-long environment map: an EXR (linear RGB) or a shipped "
                                                       "one, 'studio' or 'courtyard' (CC0, Poly Haven)."),
    env_rotate: float = typer.Option(0.0, "--env-rotate", help="Turn the environment about +y, degrees."),
    env_samples: int = typer.Option(64, "--env-samples", help="Directional samples of the environment (median cut)."),
    studio: bool = typer.Option(False, "--studio", help="Add the three-light portrait set-up (key, fill, rim; "
                                                        "faceskin.render.studio)."),
    integrator: str | None = typer.Option(None, "--integrator",
                                          help="hierarchical | texture | brdf | none (default: hierarchical for "
                                               "the dipole, texture for the other subsurface models)"),
    subsurface: str | None = typer.Option(None, "--subsurface",
                                          help="Subsurface model instead of the model's: dipole | pbd | transport"),
    weighting: str | None = typer.Option(None, "--weighting", help="paper | normalized | angular (default: the model's)"),
    spp: int = typer.Option(4, "--spp", help="Samples per pixel (a square number)."),
    adaptive_spp: int = typer.Option(0, "--adaptive-spp",
                                     help="Samples per pixel of a second pass over edge pixels (silhouettes, hard "
                                          "shadow edges; a square number > --spp, e.g. 16: converged pictures, "
                                          "benchmarks/convergence.py); 0: one pass."),
    irradiance_size: int | None = typer.Option(None, "--irradiance-size",
                                               help="Irradiance texture / surfels of the subsurface term (default: "
                                                    "the maps' size, at most 1024; about twice the image size "
                                                    "draws shadow edges at pixel resolution)."),
    gather: float = typer.Option(0.0, "--gather",
                                 help="Texture integrator: gather the profile's Gaussians narrower than this many "
                                      "irradiance texels at the camera samples (1.5: converged shadow edges, "
                                      "benchmarks/convergence.py; slower); 0: blur them on the texture."),
    fine_near_field: bool = typer.Option(False, "--fine-near-field",
                                         help="Hierarchical integrator: its near field over the sub-texel samples "
                                              "with the sample's own core (converged, benchmarks/convergence.py; "
                                              "1.5x slower)."),
    components: bool = typer.Option(False, "--components", help="Also write surface / subsurface / brdf images."),
    exposure: float = typer.Option(1.0, "--exposure", help="PNG exposure multiplier."),
) -> None:
    """Render a model with a camera and point lights and/or an environment map."""
    from faceskin.io.exr import write_rgb
    from faceskin.io.model_bundle import read_model
    from faceskin.io.png import write_png
    from faceskin.render.renderer import Renderer, RenderOptions

    if out.suffix.lower() != ".png":  # the EXR goes beside it as OUT.exr: an OUT.exr would be written twice
        raise InputError(f"{out}: the output must be a .png (its EXR is written beside it with the same stem)")
    from faceskin.cli.outputs import check_creatable

    check_creatable(out)
    model = read_model(model_path)
    if camera and ":" in camera and camera.rsplit(":", 1)[0].endswith(".json"):
        from faceskin.io.rig_json import read_rig

        rig_path, idx = camera.rsplit(":", 1)
        rig = read_rig(rig_path)
        n = len(rig.cameras)
        if not idx.isdigit() or int(idx) >= n:
            raise InputError(f"--camera {camera}: the index must be a camera number 0..{n - 1} of {rig_path}, "
                             f"got {idx!r}")
        cam = rig.cameras[int(idx)]
    elif camera:
        cam = default_camera(model, size, eye=vector_from_text(camera, "--camera"))
    else:
        cam = default_camera(model, size)
    require_outside(model.mesh, cam.center, "--camera")
    lights = [light_from_text(s) for s in light]
    for text, lt in zip(light, lights):
        require_outside(model.mesh, lt.position, f"--light {text}")
    if studio:
        from faceskin.render.studio import studio_lights

        lights += studio_lights()
    if env is not None:
        from faceskin.render.studio import read_environment

        lights.append(read_environment(env, rotate_deg=env_rotate))
    if not lights:
        lights = [light_from_text("300,250,700")]
    profile = subsurface or model.subsurface
    integrator = integrator or ("hierarchical" if profile == "dipole" else "texture")
    res = Renderer(model, RenderOptions(subsurface=integrator, spp=spp, profile=subsurface, weighting=weighting,
                                        adaptive_spp=adaptive_spp or None, env_samples=env_samples,
                                        disk_samples=16 if studio else 1,
                                        irradiance_size=irradiance_size,
                                        gather_sigma_texels=gather, near_sub_texels=fine_near_field,
                                        near_core=fine_near_field)).render(cam, lights)
    write_png(out, res.radiance, exposure=exposure)
    write_rgb(out.with_suffix(".exr"), res.radiance)
    if components:
        for name in ("surface", "subsurface", "brdf"):
            write_png(out.with_name(f"{out.stem}_{name}.png"), getattr(res, name), exposure=exposure)
    Console().print(f"wrote {out}")
