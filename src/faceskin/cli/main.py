"""The ``faceskin`` command: one module per command group; thin (parse, call, report).

Every error a user can cause (:class:`faceskin.errors.FaceskinError`) is printed
as one line on stderr with a non-zero exit status (2), never a traceback; so is
an operating-system error reading or writing a file (a missing or unwritable
output folder, a full disk: status 1), naming the path.

The command modules import the packages a command calls (fit, render, synth,
experiments; about 1.4 s together) inside the command's function, so that
``faceskin --help`` and a usage error answer without loading them: start-up
time is the only reason for those function-local imports.
"""

from __future__ import annotations

import sys

import typer

from faceskin.cli import analyze as _analyze
from faceskin.cli import basis as _basis
from faceskin.cli import capture as _capture
from faceskin.cli import demo as _demo
from faceskin.cli import edit as _edit
from faceskin.cli import fit as _fit
from faceskin.cli import register as _register
from faceskin.cli import render as _render
from faceskin.cli import synth as _synth
from faceskin.cli import info as _info
from faceskin.cli import population as _population
from faceskin.errors import FaceskinError

app = typer.Typer(
    name="faceskin",
    help="Measure, render, analyse and edit the appearance of skin on faces (Weyrich et al. 2006).",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.command("info")(_info.info)
app.add_typer(_basis.app, name="basis")
app.add_typer(_synth.app, name="synth")
app.command("capture")(_capture.capture)
app.command("render")(_render.render)
app.command("fit")(_fit.fit)
app.command("demo")(_demo.demo)
app.command("analyze")(_analyze.analyze)
app.command("edit")(_edit.edit)
app.add_typer(_population.app, name="population")
app.command("register")(_register.register)

EXIT_USER_ERROR = 2
EXIT_OS_ERROR = 1


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script."""
    try:
        app(args=argv, standalone_mode=False)
    except FaceskinError as exc:
        typer.echo(f"faceskin: error: {exc}", err=True)
        return EXIT_USER_ERROR
    except OSError as exc:  # the file system refused (permissions, a full disk, a path through a file)
        where = f"{exc.filename}: " if exc.filename else ""
        typer.echo(f"faceskin: error: {where}{exc.strerror or exc}", err=True)
        return EXIT_OS_ERROR
    except typer.Abort:
        typer.echo("faceskin: aborted", err=True)
        return 1
    except (typer.Exit, SystemExit) as exc:  # --help, explicit exits
        code = getattr(exc, "exit_code", getattr(exc, "code", 0))
        return int(code or 0)
    except typer.TyperException as exc:  # usage errors (typer's vendored click)
        if hasattr(exc, "show"):
            exc.show()
        return int(getattr(exc, "exit_code", EXIT_USER_ERROR))
    return 0


def run() -> None:
    sys.exit(main())
