"""Shared CLI plumbing: the --db option, bad-input handling (one line, exit 2)."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, TypeVar

import typer

from traypack.errors import BadInput

F = TypeVar("F", bound=Callable[..., Any])

DbOption = Annotated[
    Path | None,
    typer.Option("--db", help="Mask DB file. Default: $TRAYPACK_DB, else ./traypack.sqlite.", show_default=False),
]


def fail(message: str, code: int = 2) -> None:
    """Print one line to stderr and exit with ``code``."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def handles_bad_input(fn: F) -> F:
    """Turn BadInput raised by the library into one line on stderr and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except BadInput as exc:
            fail(exc.line())
        except KeyboardInterrupt:  # pragma: no cover
            typer.echo("interrupted", err=True)
            sys.exit(130)

    return wrapper  # type: ignore[return-value]
