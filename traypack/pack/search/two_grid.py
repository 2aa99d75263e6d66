"""The two-grid path's last phase (``PackSettings.search_res_mm``): the search grid's best layout onto the tray's.

The search ran on a grid K times coarser (:func:`traypack.pack.fine.coarse_tray`) with ``1 - fine_share -
shorten_share`` of the budget; its best layout is mapped onto the tray's grid at the same poses
(:func:`traypack.pack.fine.to_fine`), slid toward x = 0 (deterministic), shortened cell by cell with the
separator's local moves (``shorten_share`` of the budget, charged as work) and slid again. The plan is valid on
the tray's grid and never longer than the search grid's layout; should the mapped layout not be valid (never
seen: each search-grid kernel covers its tray-grid kernel) the constructive plan on the tray's grid is returned.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from traypack.footprint import Footprint
from traypack.pack.feasibility import FeasibilityEngine, direct_ok
from traypack.pack.fine import shorten, slide, to_fine
from traypack.pack.kernels import pad_for
from traypack.pack.planner import layout_to_plan, plan_objects
from traypack.pack.search.config import SearchConfig
from traypack.pack.search.outcome import SearchResult
from traypack.pack.search.terminator import Terminator
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray
from traypack.pack.validate import check_plan
from traypack.plan import Plan


def plan_on_tray_grid(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings, k: int,
                      r: SearchResult, term: Terminator, seed: int, cfg: SearchConfig, t0: float) -> Plan:
    """The plan on ``tray``'s grid from search ``r`` on the grid ``k`` times coarser; ``term``: the whole run's
    terminator (the shortening gets ``shorten_share`` of its budget, up to its deadline); ``t0``: when the run
    started (``time.perf_counter()``, for the timing)."""
    t1 = time.perf_counter()
    res = tray.mm_per_px
    info: dict[str, Any] = {"optimiser": r.stats.to_json(term.budget_s, seed, r.stopped_by)}
    opt = info["optimiser"]
    opt["search_res_mm"] = k * res
    opt["search_used_length_mm"] = float(max(r.best.right(r.full.pad) - r.full.pad, 0)) * k * res

    def fallback(why: str) -> Plan:  # never expected: the constructive plan on the tray's grid
        plan = plan_objects(footprints, tray, settings)
        opt["fallback"] = why + ": the constructive plan"
        plan.settings.update(info)
        return plan

    pad = pad_for([v.kernel.fine for _, v in r.best.placed() if v.kernel.fine is not None])
    start = to_fine(r.best, r.full.pad, k, pad)
    full = FeasibilityEngine(tray, pad)
    if not direct_ok(full, start, r.order):
        return fallback("the search's layout is not feasible on the tray's grid")
    opt["mapped_used_length_mm"] = float(max(start.right(pad) - pad, 0)) * res  # before the slide
    rank = {i: n for n, i in enumerate(r.order)}
    best, moves = slide(full, start, rank, k, cfg)
    if not direct_ok(full, best, r.order):  # never expected: the slide keeps feasibility
        best, moves = start, 0
    opt["slid_used_length_mm"] = float(max(best.right(pad) - pad, 0)) * res
    short_term = term.part(cfg.shorten_share, own_clock=False)
    short, attempts, done = shorten(full, best, rank, r.order, k, short_term, np.random.default_rng((seed, 1)), cfg)
    if done:
        short, more = slide(full, short, rank, k, cfg)
        if direct_ok(full, short, r.order):  # never expected otherwise: shorten and slide keep feasibility
            best, moves = short, moves + more
    opt["shorten_attempts"], opt["shorten_done"] = attempts, done
    if short_term.stopped_by == "clock":
        opt["stopped_by"] = "clock"
    opt["slide_moves"] = moves
    t2 = time.perf_counter()
    timing = {"construct": r.timing["construct"], "search": r.timing["search"],
              "fine": round((t2 - t1) * 1e3, 2), "total": round((t2 - t0) * 1e3, 2)}
    for lay in (best, start):
        plan = layout_to_plan(footprints, tray, settings, r.objs, r.order, full, lay, timing, info)
        if check_plan(plan, footprints, tray, hand=settings.hand, gap_mm=settings.gap_mm).ok:
            return plan
    return fallback("the independent check refused the search's layout")
