"""What a search did and what it found."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.kernels import ObjectKernels
from traypack.pack.layout import Layout


@dataclass
class SearchStats:
    """What the search did (recorded in the plan's ``settings.optimiser``)."""

    moves: int = 0  #: moves tried, over every phase
    improvements: int = 0  #: of them, those that gave a better layout
    start_used_length_mm: float = 0.0  #: the constructive start's used length
    rejected_by_check: int = 0  #: better layouts the exact re-check refused (never expected)

    def to_json(self, time_budget_s: float, seed: int, stopped_by: str) -> dict[str, Any]:
        """The plan's ``settings.optimiser`` record."""
        return {"time_budget_s": time_budget_s, "seed": seed, "moves": self.moves, "improvements": self.improvements,
                "stopped_by": stopped_by, "start_used_length_mm": self.start_used_length_mm}


@dataclass
class SearchResult:
    """One search's outcome on one grid: the kernels, execution order and full-tray engine it used, its best and
    start layouts (padded cells of ``full``), what it did, what stopped it, and its timing (ms)."""

    objs: list[ObjectKernels]
    order: list[int]
    full: FeasibilityEngine
    best: Layout
    start: Layout
    stats: SearchStats
    stopped_by: str
    timing: dict[str, float]
