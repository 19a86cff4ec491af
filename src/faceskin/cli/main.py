"""The ``faceskin`` command: one module per command group; thin (parse, call, report).

Every error a user can cause (:class:`faceskin.errors.FaceskinError`) is printed
as one line on stderr (``faceskin: error: ...``) with exit status 2, never a
traceback; so is an operating-system error reading or writing a file (a
missing or unwritable output folder, a full disk), naming the user's path
(never a hidden temporary, :func:`faceskin.io.atomic.user_path`), and a usage
error (missing argument, unknown option, bad option value). An interrupted
command (Ctrl-C) prints one line and exits 130 (128 + SIGINT, the shell's
convention), having written nothing (writes are atomic).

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
from faceskin.cli import export as _export
from faceskin.cli import fit as _fit
from faceskin.cli import register as _register
from faceskin.cli import render as _render
from faceskin.cli import synth as _synth
from faceskin.cli import view as _view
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
app.command("export")(_export.export)
app.command("view")(_view.view)

EXIT_USER_ERROR = 2
EXIT_OS_ERROR = 2  # the README's promise: every error a user can cause exits 2
EXIT_INTERRUPTED = 130  # 128 + SIGINT


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script: run a command, turn every error a user can cause into one line and a status."""
    from faceskin.io.atomic import user_path

    try:
        rv = app(args=argv, prog_name="faceskin", standalone_mode=False)
    except KeyboardInterrupt:  # raised outside typer's own handler (while parsing, say)
        rv = EXIT_INTERRUPTED
    except FaceskinError as exc:
        typer.echo(f"faceskin: error: {_one_line(exc)}", err=True)
        return EXIT_USER_ERROR
    except OSError as exc:  # the file system refused (permissions, a full disk, a path through a file)
        where = "".join(f"{user_path(f)}: " for f in (exc.filename, exc.filename2) if f is not None)
        typer.echo(f"faceskin: error: {where}{_one_line(exc.strerror or exc)}", err=True)
        return EXIT_OS_ERROR
    except typer.Abort:
        typer.echo("faceskin: aborted", err=True)
        return 1
    except (typer.Exit, SystemExit) as exc:  # --help, explicit exits
        code = getattr(exc, "exit_code", getattr(exc, "code", 0))
        return int(code or 0)
    except typer.TyperException as exc:  # usage errors (typer's vendored click)
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and hasattr(exc, "show"):  # bare `faceskin` / `faceskin synth`
            exc.show()
            return int(getattr(exc, "exit_code", EXIT_USER_ERROR))
        where = f"{ctx.command_path}: " if ctx is not None else ""
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        typer.echo(f"faceskin: error: {where}{_one_line(exc.format_message())}{hint}", err=True)
        return EXIT_USER_ERROR
    if rv == EXIT_INTERRUPTED:  # typer turns KeyboardInterrupt into Exit(130) and returns its code
        typer.echo("faceskin: interrupted; the output being written was discarded", err=True)
        return EXIT_INTERRUPTED
    return int(rv) if isinstance(rv, int) else 0


def run() -> None:
    sys.exit(main())
