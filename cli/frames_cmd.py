"""`traypack` commands of the frames stage (filled in by the frames issue)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this module's commands to app."""
