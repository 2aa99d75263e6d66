"""Several seeds of the optimiser at once, one process each; the best plan wins (a portfolio of restarts).

The search of :func:`traypack.pack.optimise.optimise` is a function of its seed; different seeds end in different
local optima (ESICUP instances at 60 s: single instances move by up to 2 points of density between seeds). With
``workers`` processes the seeds ``seed, seed + 1, ..., seed + workers - 1`` run side by side, each with the
whole budget, and the best plan is kept: the most objects placed, then the shortest used length, then the
largest free rectangle, then the lowest seed. The result is as deterministic as one run: the winning plan is
exactly what ``optimise(..., seed=winner)`` returns alone (its ``settings["optimiser"]["seed"]`` says which seed
won; ``"portfolio"`` lists every seed's used length). Worth it where the machine has idle cores: the wall time
stays that of one run, the CPU time grows ``workers`` times.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor

from traypack.footprint import Footprint
from traypack.pack.optimise import optimise
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray
from traypack.plan import Plan

MAX_WORKERS = 64


def plan_key(plan: Plan, seed: int) -> tuple[float, ...]:
    """Ranking of a portfolio's plans (smaller is better): objects left out, used length (mm), minus the largest
    free rectangle's area (mm²), seed."""
    m = plan.metrics
    w, h = m["largest_free_rect_mm"]
    return (float(m["requested"] - m["placed"]), float(m["used_length_mm"]), -float(w) * float(h), float(seed))


def optimise_in_worker(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings, time_budget_s: float,
                       seed: int, wall_cap_s: float | None) -> Plan:
    """:func:`~traypack.pack.optimise.optimise` in a worker process of a pool: OpenCV on one thread (the workers are
    the parallelism)."""
    import cv2

    cv2.setNumThreads(1)  # one core per worker: the workers are the parallelism
    return optimise(footprints, tray, settings, time_budget_s=time_budget_s, seed=seed, wall_cap_s=wall_cap_s)


def optimise_portfolio(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings,
                       time_budget_s: float = 1.0, seed: int = 0, workers: int = 1,
                       wall_cap_s: float | None = None) -> Plan:
    """:func:`~traypack.pack.optimise.optimise` with seeds ``seed .. seed + workers - 1``, one process each
    (spawned: nothing but the arguments is shared), each with the whole ``time_budget_s``; returns the best plan
    (:func:`plan_key`). ``workers == 1`` is exactly ``optimise(..., seed=seed)`` in this process, and so is any
    call without a search (budget 0, a strategy other than compact: the constructive plan alone) and a bad budget
    or cap (:class:`~traypack.errors.BadInput` from this process)."""
    if not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"workers must be 1..{MAX_WORKERS}, got {workers}")
    bad_cap = wall_cap_s is not None and not wall_cap_s > 0
    if workers == 1 or not time_budget_s > 0 or bad_cap or settings.strategy != "compact":
        # one process: no search (the constructive plan alone), or bad input optimise reports here as BadInput
        return optimise(footprints, tray, settings, time_budget_s=time_budget_s, seed=seed, wall_cap_s=wall_cap_s)
    seeds = [seed + w for w in range(workers)]
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as ex:
        futures = [ex.submit(optimise_in_worker, list(footprints), tray, settings, time_budget_s, s, wall_cap_s) for s in seeds]
        plans = [f.result() for f in futures]
    best, _ = min(zip(plans, seeds), key=lambda ps: plan_key(*ps))
    opt = best.settings.setdefault("optimiser", {})
    opt["portfolio"] = {"workers": workers, "seeds": seeds,
                        "used_length_mm": [p.metrics["used_length_mm"] for p in plans],
                        "placed": [p.metrics["placed"] for p in plans]}
    return best
