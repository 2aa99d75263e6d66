"""When the search stops: one object that every phase asks.

The budget is *work*, not time: every all-positions query, contact map, state spectrum and separator move
costs the cells of its DFT grid times its phase's factor (:class:`~traypack.pack.search.config.SearchConfig`:
``query_work``, ``insert_work``, ``sep_work``, ``shorten_work``), and a second of budget is
``work_per_second`` units. So a plan is a function of (footprints, tray, settings, budget, seed) alone, on any
machine. A wall-clock safety cap stops a run on a much slower machine early; the plan then records
``"stopped_by": "clock"`` and is only as deterministic as the clock.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from traypack.pack.search.config import SearchConfig


def default_wall_cap_s(time_budget_s: float, config: SearchConfig | None = None) -> float:
    """The wall-clock safety cap of a search of ``time_budget_s`` seconds when none is given (s)."""
    cfg = config or SearchConfig()
    return cfg.wall_cap_per_budget * time_budget_s + cfg.wall_cap_extra_s


class Terminator:
    """The stopping rule of one search (or of one part of it, :meth:`part`).

    Work: phases charge what they do with :meth:`spent` and stop at :meth:`out_of_work` (the whole budget, or a
    phase's limit). Clock: :meth:`clock_out` is True once the wall clock passes the deadline (``cap_s`` from
    creation, or from :meth:`restart_clock`), and records ``stopped_by = "clock"``.

    Args:
        budget_s: the time budget (s); the work budget is ``budget_s * work_per_second``.
        cap_s: the wall-clock cap (s; ``math.inf``: none).
        work_per_second: work units per second of budget.
        clock: the wall clock (s), ``time.perf_counter`` by default.
    """

    def __init__(self, budget_s: float, cap_s: float, work_per_second: float,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.budget_s = budget_s
        self.cap_s = cap_s
        self.work_per_second = work_per_second
        self.budget = budget_s * work_per_second  #: the work budget
        self.work = 0.0  #: the work spent so far
        self.stopped_by = "work"  #: "work", or "clock" once the cap was reached
        self._clock = clock
        self.deadline = clock() + cap_s  #: wall-clock time (``clock()``) past which the search stops

    @classmethod
    def for_budget(cls, time_budget_s: float, wall_cap_s: float | None, config: SearchConfig) -> Terminator:
        """The terminator of a search of ``time_budget_s`` seconds' work, capped at ``wall_cap_s`` seconds
        (None: :func:`default_wall_cap_s`)."""
        cap = wall_cap_s if wall_cap_s is not None else default_wall_cap_s(time_budget_s, config)
        return cls(time_budget_s, cap, config.work_per_second)

    def part(self, share: float, own_clock: bool = True) -> Terminator:
        """A terminator for a part of this run with ``share`` of its budget (its own work count from 0) and,
        with ``own_clock``, ``share`` of its cap from now; else this run's deadline."""
        t = Terminator(share * self.budget_s, share * self.cap_s if own_clock else math.inf, self.work_per_second,
                       self._clock)
        if not own_clock:
            t.deadline = self.deadline
        return t

    def work_for(self, seconds: float) -> float:
        """The work of ``seconds`` of budget."""
        return seconds * self.work_per_second

    # -- work ------------------------------------------------------------------------------------------------
    def spent(self, work: float) -> None:
        """Charge ``work`` units."""
        self.work += work

    def out_of_work(self, limit: float | None = None, pending: float = 0.0) -> bool:
        """Whether the work spent, plus ``pending`` work a phase has counted but not charged yet, reached
        ``limit`` (default: the whole budget)."""
        return self.work + pending >= (self.budget if limit is None else limit)

    # -- clock -----------------------------------------------------------------------------------------------
    def restart_clock(self, span_s: float | None = None) -> None:
        """Set the deadline ``span_s`` (default: the cap) from now."""
        self.deadline = self._clock() + (self.cap_s if span_s is None else span_s)

    def clock_out(self) -> bool:
        """Whether the wall clock is past the deadline (recorded in ``stopped_by``)."""
        if self._clock() > self.deadline:
            self.stopped_by = "clock"
            return True
        return False

    def done(self, limit: float | None = None) -> bool:
        """Out of work (up to ``limit``) or out of time."""
        return self.out_of_work(limit) or self.clock_out()
