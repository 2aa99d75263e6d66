"""Entry point of the `traypack` command: one Typer app, each command group in its own module."""

from __future__ import annotations

import typer

from cli import collect_cmd, db_cmd, demo_cmd, frames_cmd, pack_cmd
from cli import report_cmd
from cli.common import OneLineGroup, check_floats

app = typer.Typer(
    name="traypack",
    help="Plan where a home-service robot puts objects on a tray: mask DB, packing, localisation, reports.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=OneLineGroup,
)

db_cmd.register(app)
pack_cmd.register(app)
collect_cmd.register(app)
frames_cmd.register(app)
demo_cmd.register(app)
report_cmd.register(app)
check_floats(app)


def main() -> None:
    """Console-script entry point."""
    app()


if __name__ == "__main__":
    main()
