"""`traypack pack`: plan an object list onto a tray."""

from __future__ import annotations

import typer


def register(app: typer.Typer) -> None:
    """Add the pack command to ``app``."""
