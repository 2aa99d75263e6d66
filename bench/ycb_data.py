"""Benchmarks' access to the real YCB footprints in ../shared/ycb/masks (never copied into the repository)."""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from traypack.db import MaskDB, import_folder  # noqa: E402
from traypack.footprint import Footprint  # noqa: E402

SHARED = Path(__file__).resolve().parents[2] / "shared"


def load_ycb(names: list[str] | None = None) -> dict[str, Footprint]:
    """Import ../shared/ycb/masks into a temporary mask DB and return its footprints by name (all, or ``names``).

    Exits with a "skip:" line when ../shared is absent.
    """
    masks = SHARED / "ycb" / "masks"
    if not masks.is_dir():
        sys.exit(f"skip: {masks} is absent (the benchmark reads the real YCB footprints from ../shared)")
    tmp = Path(tempfile.mkdtemp()) / "ycb.sqlite"
    with MaskDB.create(tmp) as db:
        import_folder(db, masks)
        wanted = names if names is not None else db.names()
        return {n: fp for n, fp in zip(wanted, db.footprints(wanted))}
