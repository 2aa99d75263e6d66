"""Shared CLI plumbing: the --db option, bad-input handling (one line, exit 2), one-line usage errors and the
finiteness check of every float option."""

from __future__ import annotations

import functools
import math
import os
import sqlite3
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer
from typer.core import TyperCommand, TyperGroup

try:  # typer >= 0.2x carries its own copy of click
    from typer import _click as click
    from typer._click import exceptions as click_exceptions
except ImportError:  # pragma: no cover - older typer on the real click
    import click  # type: ignore[no-redef]
    from click import exceptions as click_exceptions  # type: ignore[no-redef]

from traypack.errors import BadInput

F = TypeVar("F", bound=Callable[..., Any])
DEBUG_ENV = "TRAYPACK_DEBUG"  # set to 1 to get the Python traceback of an internal error

DbOption = Annotated[
    Path | None,
    typer.Option("--db", help="Mask DB file. Default: $TRAYPACK_DB, else ./traypack.sqlite.", show_default=False),
]

#: float options that accept ``inf`` (every other float option must be finite)
INF_OPTIONS = {"wall_cap"}


def one_line(text: str) -> str:
    """``text`` on one line (newlines and runs of spaces become single spaces)."""
    return " ".join(str(text).split())


def fail(message: str, code: int = 2) -> None:
    """Print one line to stderr and exit with ``code``."""
    typer.echo(f"error: {one_line(message)}", err=True)
    raise typer.Exit(code)


def handles_bad_input(fn: F) -> F:
    """Turn what bad input raises into one line on stderr and exit code 2: BadInput from the library, a damaged
    SQLite file, a file that cannot be read or written, memory exhausted; anything else is an internal error,
    also one line and exit 2 (``TRAYPACK_DEBUG=1`` shows its traceback)."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except (typer.Exit, typer.Abort, click_exceptions.ClickException, SystemExit):
            raise
        except BadInput as exc:
            fail(exc.line())
        except KeyboardInterrupt:  # pragma: no cover
            typer.echo("interrupted", err=True)
            sys.exit(130)
        except sqlite3.DatabaseError as exc:
            fail(f"the mask DB cannot be read ({exc}); pass another --db, or restore it from a backup or an export")
        except MemoryError:
            fail("out of memory; ask for less (a coarser --resolution, fewer objects or rotations)")
        except RecursionError:
            fail("the input is nested too deeply; pass a flatter file")
        except BrokenPipeError:  # the reader of our output went away (`| head`): not an error of the input
            raise
        except OSError as exc:
            where = f" {exc.filename}" if exc.filename else ""
            fail(f"cannot access{where} ({exc.strerror or exc}); check the path, its permissions and the free disk space")
        except Exception as exc:
            if os.environ.get(DEBUG_ENV):
                raise
            fail(f"internal error ({type(exc).__name__}: {one_line(str(exc))[:200]}); this is a bug in traypack, "
                 f"please report it with the command line (set {DEBUG_ENV}=1 for the traceback)")

    return wrapper  # type: ignore[return-value]


class CheckedCommand(TyperCommand):
    """A command whose float options must be finite numbers (``nan`` and ``inf`` are refused as usage errors,
    except for the options in :data:`INF_OPTIONS`, which accept ``inf``)."""

    def invoke(self, ctx: click.Context) -> Any:
        for param in self.params:
            value = ctx.params.get(param.name or "")
            values = value if isinstance(value, list | tuple) else [value]
            for v in values:
                if isinstance(v, float) and not math.isfinite(v) and not (param.name in INF_OPTIONS and v == math.inf):
                    opt = max(getattr(param, "opts", None) or [param.name or "?"], key=len)
                    raise click_exceptions.BadParameter(f"{v!r} is not a finite number", ctx=ctx, param_hint=f"'{opt}'")
        return super().invoke(ctx)


class OneLineGroup(TyperGroup):
    """The root command: usage errors (an unknown option, a value that is not a number, a missing argument) are
    one ``error: ...`` line with exit code 2, like bad input, instead of a usage box."""

    def main(self, args: Sequence[str] | None = None, prog_name: str | None = None, complete_var: str | None = None,
             standalone_mode: bool = True, **extra: Any) -> Any:
        from traypack.inputs.images import quiet_opencv

        quiet_opencv()
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var, standalone_mode=False, **extra)
            code = rv if isinstance(rv, int) else 0
        except click_exceptions.NoArgsIsHelpError:  # the help was printed already
            code = 2
        except click_exceptions.UsageError as exc:
            where = exc.ctx.command_path if exc.ctx else "traypack"
            typer.echo(f"error: {one_line(exc.format_message()).rstrip('.')}; see `{where} --help`", err=True)
            code = 2
        except typer.Abort:
            typer.echo("aborted", err=True)
            code = 1
        except click_exceptions.ClickException as exc:
            typer.echo(f"error: {one_line(exc.format_message())}", err=True)
            code = exc.exit_code
        if standalone_mode:
            sys.exit(code)
        return code


def check_floats(app: typer.Typer) -> None:
    """Give every command of ``app`` (and of its sub-apps) :class:`CheckedCommand` as its class."""
    for info in app.registered_commands:
        if info.cls is None or info.cls is TyperCommand:
            info.cls = CheckedCommand
    for group in app.registered_groups:
        if group.typer_instance is not None:
            check_floats(group.typer_instance)
