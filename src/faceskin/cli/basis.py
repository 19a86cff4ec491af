"""``faceskin basis ...``: the default BRDF basis as MERL files and as a contact sheet."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console

app = typer.Typer(help="The BRDF basis: write it as MERL files, plot it.", no_args_is_help=True)


def _basis(basis_dir: Path | None):
    if basis_dir is None:
        from faceskin.io.basis_cache import cached_default_basis

        return cached_default_basis()
    from faceskin.io.merl import load_basis

    return load_basis(basis_dir)


@app.command("write")
def write(
    out_dir: Path = typer.Argument(..., help="Directory for one MERL .binary per basis BRDF."),
    overwrite: bool = typer.Option(False, "--overwrite", help="Replace OUT if it is an existing basis folder (never "
                                                                "anything else)."),
) -> None:
    """Write the default 59-BRDF basis as MERL .binary files (atomically, with basis.json listing them)."""
    from faceskin.cli.outputs import check_output
    from faceskin.io.merl import BASIS_MANIFEST, write_basis_merl

    check_output(out_dir, manifest=BASIS_MANIFEST, overwrite=overwrite)
    paths = write_basis_merl(_basis(None), out_dir, overwrite=overwrite)
    Console().print(f"wrote {len(paths)} MERL files to {out_dir}")


@app.command("plot")
def plot(
    out_png: Path = typer.Argument(..., help="Contact sheet PNG."),
    basis: Path | None = typer.Option(None, "--basis", help="Directory of MERL .binary files instead of the default basis."),
) -> None:
    """Render every basis BRDF on a lit sphere under two light directions (paper Figure 14) as one sheet."""
    from faceskin.analysis.basis_plot import plot_basis_sheet

    plot_basis_sheet(_basis(basis), out_png)
    Console().print(f"wrote {out_png}")
