"""``faceskin demo``: the whole chain on the embedded default."""

from __future__ import annotations

from pathlib import Path

import typer


def demo(
    out: Path = typer.Option(Path("out"), "--out", help="Output directory."),
    quick: bool = typer.Option(False, "--quick", help="A smaller capture."),
) -> None:
    """Synthetic subject -> virtual dome capture -> fit -> renders, edits, report (what exists so far)."""
    from faceskin.experiments.demo import run_demo

    run_demo(out, quick=quick)
