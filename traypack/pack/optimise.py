"""The anytime optimiser: start from the constructive plan, search for a denser one, return the best valid plan.

Library entry point::

    from traypack.pack.optimise import optimise
    plan = optimise(footprints, Tray(), PackSettings(), time_budget_s=1.0, seed=0)

Objective (smaller is better, compared lexicographically; see docs/density.md): the objects left unplaced, the
used length along x from the origin side, minus the area of the largest free axis-aligned rectangle.

The search (:mod:`traypack.pack.search`), on the tray's grid or on a K times coarser one:

1. the start: the best constructive layout of every building order (:mod:`~traypack.pack.search.start`), so the
   result is never worse than :func:`traypack.pack.planner.plan_objects`;
2. the order search (:mod:`~traypack.pack.search.order_search`), a share of the budget;
3. ruin and recreate (:mod:`~traypack.pack.search.ruin_recreate`): the whole budget while an object is left out,
   else up to the order search's share;
4. strip-length reduction (:mod:`~traypack.pack.search.strip`), the rest;
5. with a coarser search grid, the tray grid's phase (:mod:`~traypack.pack.search.two_grid`).

Every improvement is re-verified on the full tray with the exact test, and the plan with the independent raster
check :func:`traypack.pack.validate.check_plan`. The budget is work, not time, so a plan is a function of
(footprints, tray, settings, budget, seed) alone (:mod:`~traypack.pack.search.terminator`); ``time_budget_s``
counts the search only, after the constructive start.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.fine import coarse_tray, search_factor
from traypack.pack.freespace import largest_free_rect
from traypack.pack.layout import Layout
from traypack.pack.planner import layout_key, layout_to_plan, plan_objects
from traypack.pack.search.config import SearchConfig
from traypack.pack.search.inserter import Inserter
from traypack.pack.search.order_search import order_search
from traypack.pack.search.outcome import SearchResult, SearchStats
from traypack.pack.search.ruin_recreate import ruin_and_recreate
from traypack.pack.search.start import constructive_start
from traypack.pack.search.strip import reduce_length
from traypack.pack.search.terminator import Terminator
from traypack.pack.search.two_grid import plan_on_tray_grid
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray
from traypack.pack.validate import check_plan
from traypack.plan import Plan

#: The CLI's default search budget (s).
DEFAULT_TIME_BUDGET_S = 1.0


def optimise(footprints: Sequence[Footprint], tray: Tray | None = None, settings: PackSettings | None = None,
             time_budget_s: float = 1.0, seed: int = 0, wall_cap_s: float | None = None,
             config: SearchConfig | None = None) -> Plan:
    """Plan ``footprints`` with the constructive planner, then search for ``time_budget_s`` seconds' worth of
    work (see the module docstring) with random seed ``seed``; return the best valid plan (never worse than
    the constructive one by the objective; with ``settings.search_res_mm``, the constructive plan on the search
    grid). ``time_budget_s <= 0`` returns the constructive plan itself.

    ``wall_cap_s``: wall-clock safety cap of the search in seconds (default
    :func:`~traypack.pack.search.terminator.default_wall_cap_s`, 3 x budget + 2); pass ``math.inf`` for a run
    that is deterministic whatever the machine's load. ``config``: the search's tuning (default: the measured one).
    """
    tray = tray or Tray()
    settings = settings or PackSettings()
    cfg = config or SearchConfig()
    if not (np.isfinite(time_budget_s) and time_budget_s >= 0):
        raise BadInput(f"--time-budget must be >= 0 seconds, got {time_budget_s}", "pass e.g. --time-budget 1")
    if wall_cap_s is not None and not wall_cap_s > 0:
        raise BadInput(f"--wall-cap must be > 0 seconds, got {wall_cap_s}", "pass e.g. --wall-cap 10, or inf for none")
    if time_budget_s == 0 or settings.strategy != "compact":
        return plan_objects(footprints, tray, settings)
    if not footprints:
        raise BadInput("no objects to plan", "name at least one object, or pass --objects-file")
    t0 = time.perf_counter()
    term = Terminator.for_budget(time_budget_s, wall_cap_s, cfg)
    k = search_factor(settings.search_res_mm, tray.mm_per_px)
    if k > 1:
        coarse = term.part(1.0 - cfg.fine_share - cfg.shorten_share)
        r = search(footprints, coarse_tray(tray, k), replace(settings, search_res_mm=None), coarse, seed, cfg)
        return plan_on_tray_grid(footprints, tray, settings, k, r, term, seed, cfg, t0)
    r = search(footprints, tray, settings, term, seed, cfg)
    plan = layout_to_plan(footprints, tray, settings, r.objs, r.order, r.full, r.best, r.timing,
                          {"optimiser": r.stats.to_json(time_budget_s, seed, r.stopped_by)})
    if r.best is not r.start:
        validity = check_plan(plan, footprints, tray, hand=settings.hand, gap_mm=settings.gap_mm)
        if not validity.ok:  # never expected: the exact test passed; fall back to the constructive start
            r.stats.rejected_by_check += 1
            r.stats.improvements = 0
            plan = layout_to_plan(footprints, tray, settings, r.objs, r.order, r.full, r.start, r.timing,
                                  {"optimiser": r.stats.to_json(time_budget_s, seed, r.stopped_by)})
    return plan


def search(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings, term: Terminator, seed: int,
           cfg: SearchConfig) -> SearchResult:
    """The search's phases on ``tray``'s grid (see the module docstring), stopped by ``term``. The order search
    may take its share of the wall-clock cap, the later phases the whole cap from their start."""
    t0 = time.perf_counter()
    st = constructive_start(footprints, tray, settings)
    stats = SearchStats(start_used_length_mm=st.used_length_mm)
    share = cfg.order_share_for(len(footprints))
    start0 = st.layout
    if share > 0 and len(footprints) > 1:
        term.restart_clock(share * term.cap_s)
        _, start0 = order_search(st.objs, st.build, st.rank, st.pool, st.layout, term, np.random.default_rng([seed, 1]),
                                 stats, limit=term.work_for(share * term.budget_s), long_along_x=settings.hand is None,
                                 config=cfg)
    pad = st.pad + cfg.variant_pad  # room for the kernel variants of refine moves
    full = FeasibilityEngine(tray, pad)
    start = Layout(None if v is None else v.at(v.r0 + cfg.variant_pad, v.c0 + cfg.variant_pad) for v in start0)
    t_start = time.perf_counter()
    term.restart_clock()
    rng = np.random.default_rng(seed)
    placeable = [i for i, o in enumerate(st.objs) if o.reason is None and o.kernels]
    best = start.copy()
    if placeable:
        ins = Inserter(tray, settings, st.objs, st.rank, full, start, term, cfg)
        limit = term.budget if start.missing(placeable) else share * term.budget
        best, missing = ruin_and_recreate(ins, placeable, start, full, st.order, term, limit, rng, stats, cfg)
        if not missing and term.stopped_by == "work":
            best = reduce_length(ins.engine, ins.base, [o.kernels for o in st.objs], st.rank, placeable, best, full,
                                 st.order, term, rng, stats, cfg)
        if layout_key(full, best) == layout_key(full, start) and _free_area(full, best) < _free_area(full, start):
            best = start  # same count and length, smaller free rectangle: the start stays
            stats.improvements = 0
    t_end = time.perf_counter()
    timing = {"construct": round((t_start - t0) * 1e3, 2), "search": round((t_end - t_start) * 1e3, 2),
              "total": round((t_end - t0) * 1e3, 2)}
    return SearchResult(st.objs, st.order, full, best, start, stats, term.stopped_by, timing)


def _free_area(engine: FeasibilityEngine, layout: Layout) -> float:
    """Largest free rectangle (cells) of the full tray with ``layout``'s cores drawn."""
    g = layout.draw(engine.grid_shape)
    p = engine.pad
    rows, cols = engine.tray.shape
    free = engine.tray.usable() & ~g[p : p + rows, p : p + cols] & ~engine.tray.occupied_grid()
    _, _, nr, nc = largest_free_rect(free)
    return float(nr * nc)
