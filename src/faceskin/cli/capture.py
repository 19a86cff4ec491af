"""``faceskin capture SUBJECT OUT``: photograph a subject in the virtual dome."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console


def capture(
    subject: Path = typer.Argument(..., help="Model bundle of the subject (ground truth)."),
    out: Path = typer.Argument(..., help="Capture bundle directory to write."),
    image_size: int = typer.Option(512, "--image-size", help="Camera resolution (square)."),
    lights: int = typer.Option(150, "--lights", help="Number of dome LEDs."),
    cameras: int = typer.Option(16, "--cameras", help="Number of cameras."),
    integrator: str = typer.Option("texture", "--integrator", help="texture (fast) | hierarchical | brdf"),
    seed: int = typer.Option(0, "--seed", help="Seeds the sensor noise."),
    half: bool = typer.Option(False, "--half", help="Store images as half floats."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it is an existing capture bundle (never "
                                                                "anything else)."),
) -> None:
    """Render every camera x light image through the dome, simulate the imager and the contact sensor."""
    from faceskin.cli.outputs import check_output
    from faceskin.io.capture_bundle import CAPTURE_MANIFEST

    check_output(out, manifest=CAPTURE_MANIFEST, overwrite=overwrite, inputs=(subject,))
    from faceskin.io.model_bundle import read_model
    from faceskin.render.renderer import RenderOptions
    from faceskin.rig.dome import make_dome
    from faceskin.synth.dome import virtual_capture
    from faceskin.synth.subject import sensor_sites

    model = read_model(subject)
    rig = make_dome(lights, cameras, image_size)
    rep = virtual_capture(model, rig, out, sites=sensor_sites(model), seed=seed, half=half,
                          options=RenderOptions(subsurface=integrator), overwrite=overwrite)
    Console().print(f"wrote {rep.n_images} images to {out} in {rep.seconds:.0f} s "
                    f"({rep.n_saturated_pixels} saturated pixels)")
