"""``faceskin synth ...``: synthetic subjects with ground-truth maps."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

from faceskin.errors import InputError
from faceskin.synth.traits import Traits

app = typer.Typer(help="Synthetic subjects (ground-truth SkinModels).", no_args_is_help=True)


def parse_traits(text: str):
    """``"age=31,gender=male,skin=caucasian,condition=normal"`` -> Traits (keys may be omitted)."""
    fields = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        if "=" not in part:
            raise InputError(f"--traits: expected key=value, got {part!r}")
        key, value = (s.strip() for s in part.split("=", 1))
        key = {"skin": "skin_type", "type": "skin_type", "sex": "gender"}.get(key, key)
        if key not in ("age", "gender", "skin_type", "condition"):
            raise InputError(f"--traits: unknown trait {key!r} (age, gender, skin, condition)")
        if key == "age":
            try:
                value = int(value)
            except ValueError:
                raise InputError(f"--traits: age must be a whole number of years (13..74), got {value!r}") from None
        fields[key] = value
    return Traits(**fields)


@app.command("subject")
def subject(
    out: Path = typer.Argument(..., help="Model bundle directory to write."),
    traits: str = typer.Option("age=31,gender=male,skin=caucasian,condition=normal", "--traits",
                               help="age=13..80, gender=male|female, skin=I..VI|caucasian|asian|asian-subcontinental, "
                                    "condition=normal|cold|hot|sweat|lotion|makeup|powder"),
    seed: int = typer.Option(0, "--seed", help="Same seed, same bytes."),
    size: int = typer.Option(1024, "--size", help="Texture resolution."),
    shape: str = typer.Option("ict", "--shape",
                              help="The face: ict (an ICT Face Model identity drawn from the seed), ict:SEED "
                                   "(that identity), or procedural (the procedural face mask)."),
    mesh: Path | None = typer.Option(None, "--mesh", help="A face mesh (PLY/OBJ) instead of --shape."),
    mesh_scale: float = typer.Option(1.0, "--mesh-scale", help="Multiply the mesh's coordinates to get mm."),
    color_map: Path | None = typer.Option(None, "--color-map", help="An sRGB colour texture seeding the albedo's large scale."),
    subsurface: str = typer.Option("dipole", "--subsurface",
                                   help="The subject's subsurface physics: dipole (the paper's model) or transport "
                                        "(Monte Carlo, what the fit's model does not contain)."),
    surface: str = typer.Option("basis", "--surface",
                                help="The subject's surface: basis (the fit's own lobes) or oil (an analytic "
                                     "oil layer outside the fit's basis)."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it is an existing model bundle (never "
                                                                "anything else)."),
) -> None:
    """Make a synthetic subject and write it as a model bundle."""
    from faceskin.cli.outputs import check_output
    from faceskin.io.model_bundle import MODEL_MANIFEST

    check_output(out, manifest=MODEL_MANIFEST, overwrite=overwrite, inputs=(mesh, color_map))
    if not 4 <= size <= 16384:
        raise InputError(f"--size must be in 4..16384 (map texels a side), got {size}")
    parsed = parse_traits(traits)
    from faceskin.io.mesh import read_mesh
    from faceskin.io.model_bundle import write_model
    from faceskin.synth.subject import make_subject

    user_mesh = read_mesh(mesh, scale=mesh_scale) if mesh is not None else None
    model = make_subject(parsed, seed=seed, size=size, mesh=user_mesh, color_map=color_map,
                         subsurface=subsurface, surface=surface, shape=shape)
    write_model(out, model, overwrite=overwrite)
    Console().print(f"wrote subject {out} ({model.mesh.n_faces} triangles, {size}^2 maps)")
