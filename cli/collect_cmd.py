"""`traypack` commands of the collect stage (filled in by the collect issue)."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add this module's commands to app."""
