"""The planner's settings: strategy, execution order, clearance, yaws, hand model and the optimiser's search grid."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from traypack.errors import BadInput
from traypack.pack.hand import HSR, Hand
from traypack.pack.order import ORDERS
from traypack.pack.strategies import STRATEGIES

DEFAULT_GAP_MM = 2.0  #: the clearance between footprints by default (mm)


@dataclass
class PackSettings:
    """Planner settings. Sizes in mm, angles in degrees."""

    strategy: str = "compact"
    order: str = "height"
    gap_mm: float = DEFAULT_GAP_MM
    rotations: int = 24
    hand: Hand | None = HSR
    #: the optimiser's search grid (mm per cell), a whole multiple of the tray's resolution; None: the tray's own
    #: (see :mod:`traypack.pack.fine`). The constructive strategies ignore it.
    search_res_mm: float | None = None

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise BadInput(f"unknown strategy {self.strategy!r}", f"pass --strategy one of {', '.join(STRATEGIES)}")
        if self.order not in ORDERS:
            raise BadInput(f"unknown order {self.order!r}", f"pass --order one of {', '.join(ORDERS)}")
        if not (np.isfinite(self.gap_mm) and self.gap_mm >= 0):
            raise BadInput(f"--gap-mm must be >= 0, got {self.gap_mm}", "pass a clearance like --gap-mm 2")
        if self.rotations < 1 or self.rotations > 3600:
            raise BadInput(f"--rotations must be 1..3600, got {self.rotations}", "pass e.g. --rotations 24")
        if self.search_res_mm is not None and not (np.isfinite(self.search_res_mm) and self.search_res_mm > 0):
            raise BadInput(f"--search-resolution must be > 0 mm, got {self.search_res_mm}",
                           "pass a whole multiple of --resolution, e.g. --search-resolution 2")

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"gap_mm": self.gap_mm, "rotations": self.rotations,
                               "hand": self.hand.to_json() if self.hand else None}
        if self.search_res_mm is not None:
            out["search_res_mm"] = self.search_res_mm
        return out
