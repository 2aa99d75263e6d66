"""A plan's metrics: counts, fill ratio, used length along x, largest free rectangle (README "Metrics")."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from traypack.footprint import Footprint
from traypack.pack.freespace import largest_free_rect
from traypack.pack.tray import Tray


def compute_metrics(tray: Tray, placed_grid: np.ndarray, placed: Sequence[Footprint], requested: int,
                    free_override: np.ndarray | None = None) -> dict[str, Any]:
    """Plan metrics (see README "Metrics"): counts, fill ratio, used length, largest free rectangle.

    ``placed_grid``: bool (rows, cols) cells of the placed footprints. ``free_override``: bool grid of the
    space still usable when it is not simply "usable floor minus occupied" (fixed slots).
    """
    res = tray.mm_per_px
    cols_used = np.nonzero(placed_grid.any(axis=0))[0]
    used_len = float((cols_used.max() + 1) * res) if cols_used.size else 0.0
    free = free_override if free_override is not None else tray.usable() & ~placed_grid & ~tray.occupied_grid()
    r0, c0, nr, nc = largest_free_rect(free)
    area_rect = nr * nc * res * res
    return {
        "placed": len(placed), "requested": requested,
        "fill_ratio": round(sum(fp.area_mm2 for fp in placed) / tray.area_mm2, 6),
        "used_length_mm": round(used_len, 3),
        "largest_free_rect_mm": [round(nc * res, 3), round(nr * res, 3)],
        "largest_free_rect_origin_mm": [round(c0 * res, 3), round(tray.width_mm - (r0 + nr) * res, 3)],
        "remaining_usable_ratio": round(area_rect / tray.area_mm2, 6),
    }
