"""Risk-aware planning: the shortest plan whose risk under the robot's placement error stays within a bound.

With a placement error declared (:class:`traypack.pack.risk.PlacementError`), the default strategy looks for the
plan that places every object (if at all possible within the risk), then has P(collision or overhang) at most
``max_risk``, then the smallest used length, then the largest free rectangle. The search decides on its own draws,
by the one-sided 95% upper bound, so that the plan's stated risk, computed once on draws the search never saw,
meets the bound too (if it does not, the plan says so: ``met`` false). The objects the plan without error cannot
place (larger than the tray, wider than the hand opens, no room at all) keep that plan's reasons and take no part.
It works in three steps:

1. *Rungs of clearance.* The raster optimiser (:func:`traypack.pack.optimise.optimise`) packs with a clearance
   between objects (``gap_mm``) and from the walls (``margin_mm``) that the error calls for: ``tau`` standard
   deviations of the relative displacement of two objects, and of one object against a wall (a wall moves only
   one surface). ``tau`` starts where each of the about two contacts per object would take an equal share of the
   risk, and a ladder of ``tau`` values is probed with the constructive plan and the Monte-Carlo model
   (:mod:`traypack.pack.risk`) until the plan meets the bound.
2. *Search.* The rungs just below where the risk crosses the bound are searched with several seeds each
   (``SEARCH_RUNGS``; the optimiser's local optima differ by several millimetres between seeds).
3. *Clearance where it buys risk.* The shortest layouts near the bound, and the best within it, are re-spread by
   linear programming over their exact geometry (:mod:`traypack.pack.spread`): the used length is minimised with
   the summed failure probability of every clearance (object-object, object-wall, object-obstacle; larger objects
   and corners far from a centroid turn farther) within a budget, each clearance's modelled probability calibrated
   on its own Monte-Carlo failures (:func:`polish`). A layout short of the bound gets room where it is cheapest, one
   well within it gives back room where that shortens it.

Every candidate is a valid plan on the user's tray (the optimiser's and the constructive plans on a tray with more
clearance, the spread ones checked with :func:`traypack.pack.validate.check_plan`). When no plan of all objects
meets the bound, the number of objects kept (the first in execution order) is bisected down to the most that do;
the plan then says which objects were left out for the risk, and the best risk found with each of them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
from scipy.stats import norm

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.fields import ShapeField, footprint_field, polygon_field
from traypack.pack.metrics import compute_metrics
from traypack.pack.order import execution_order
from traypack.pack.planner import plan_objects
from traypack.pack.risk import DEFAULT_TRIALS, PlacementError, Risk, RiskModel, TrayGrid
from traypack.pack.search.terminator import default_wall_cap_s
from traypack.pack.settings import PackSettings
from traypack.pack.spread import Spreader, SpreadObject, group_risk, spread
from traypack.pack.tray import Tray
from traypack.pack.validate import check_plan, footprint_cells
from traypack.plan import Placement, Plan

#: the rungs searched (TAU_STEPs from the lowest rung that meets the bound) and the optimiser's seeds at each
SEARCH_RUNGS = ((-1.0, 4), (0.0, 2))
#: candidates re-spread per object list (the shortest near the bound, and the best within it)
POLISHED = 2
#: step of the ladder of clearances, in standard deviations
TAU_STEP = 0.35
#: Monte-Carlo trials of the search's own risk estimates (the stated risk uses RiskSettings.trials)
SEARCH_TRIALS = 2000
#: spreads per candidate (the risk budget adjusted after each)
BUDGET_STEPS = 3
#: clearances within this many standard deviations take part in the spread's model
SPREAD_SIGMAS = 4.5
#: the spread's first risk budget, as a share of the bound
FIRST_BUDGET = 0.85
#: the budget's share after a spread that broke a hard constraint
INVALID_BUDGET = 0.8
#: the 95% bound a spread aims at, as a share of the bound
AIM = 0.97
#: how far one spread's budget may move from the last (times)
BUDGET_MOVE = (0.6, 1.5)
#: candidates re-spread: those whose 95% bound is within this many times the bound
NEAR_BOUND = 3.0
#: the calibration weights' range (Monte-Carlo frequency over modelled probability)
WEIGHT_RANGE = (0.05, 20.0)
#: wall-clock guard of one round of objects, in the optimiser's wall caps (it stops only a much slower machine)
ROUND_CAP_FACTOR = 12.0


@dataclass(frozen=True)
class RiskSettings:
    """What the risk-aware planner plans for: the error, the bound on P(either) and the stated risk's trials."""

    error: PlacementError
    max_risk: float = 0.05
    trials: int = DEFAULT_TRIALS

    def __post_init__(self) -> None:
        if isinstance(self.max_risk, bool) or not (isinstance(self.max_risk, int | float) and 0 < self.max_risk < 1):
            raise BadInput(f"max risk must be a probability in (0, 1), got {self.max_risk!r}", "pass e.g. 0.05")
        if isinstance(self.trials, bool) or not (isinstance(self.trials, int) and 100 <= self.trials <= 1_000_000):
            raise BadInput(f"risk trials must be 100..1000000, got {self.trials!r}", "pass e.g. 2000")


@dataclass
class Candidate:
    """One layout the planner considered: how it was made, its plan and its risk (search draws)."""

    label: str
    plan: Plan
    risk: Risk

    @property
    def placed(self) -> int:
        return int(self.plan.metrics["placed"])

    def key(self, bound: float) -> tuple[float, ...]:
        """The objective (smaller is better): objects placed, how far the risk's 95% upper bound (search draws)
        lies above ``bound``, the used length, the largest free rectangle."""
        m = self.plan.metrics
        w, h = m["largest_free_rect_mm"]
        return (-float(self.placed), max(0.0, self.risk.p_either_upper95 - bound), float(m["used_length_mm"]),
                -float(w) * float(h))


@dataclass
class _Context:
    """What every step shares: inputs, the fields of each footprint, the tray's grid."""

    footprints: list[Footprint]
    tray: Tray
    settings: PackSettings
    risk: RiskSettings
    time_budget_s: float
    seed: int
    wall_cap_s: float | None
    grid: TrayGrid
    workers: int = 1
    fields: dict[int, ShapeField] = field(default_factory=dict)
    fingers: dict[int, ShapeField | None] = field(default_factory=dict)
    log: list[dict[str, Any]] = field(default_factory=list)

    def field_of(self, fp: Footprint) -> ShapeField:
        if id(fp) not in self.fields:
            self.fields[id(fp)] = footprint_field(fp)
        return self.fields[id(fp)]

    def fingers_of(self, fp: Footprint) -> ShapeField | None:
        if id(fp) not in self.fingers:
            polys = self.settings.hand.grasp(fp)[1] if self.settings.hand is not None else None
            self.fingers[id(fp)] = None if polys is None else polygon_field(polys)
        return self.fingers[id(fp)]


def clearance_sigmas(error: PlacementError, footprints: Sequence[Footprint]) -> tuple[float, float]:
    """(pair, wall): the standard deviation (mm) of how far two neighbours' facing surfaces move toward each other,
    and an object's surface toward a wall, for an object of the median size (its mean radius turns by the yaw)."""
    radii = [math.sqrt(fp.area_mm2 / math.pi) for fp in footprints]
    r = float(np.median(radii)) if radii else 0.0
    yaw = math.radians(error.yaw_sigma_deg)
    wall = math.sqrt(error.sigma_mm ** 2 + (r * yaw) ** 2)
    return math.sqrt(2.0) * wall, wall


def start_tau(n: int, max_risk: float) -> float:
    """Standard deviations of clearance at which each of about ``2 n`` contacts takes an equal share of the risk."""
    return float(norm.isf(max_risk / max(2, 2 * n)))


def rung(tau: float, error: PlacementError, footprints: Sequence[Footprint], mm_per_px: float, min_gap_mm: float,
         min_margin_mm: float) -> tuple[float, float]:
    """(gap_mm, margin_mm) of the rung ``tau`` (:func:`clearance_sigmas`), less half a cell of the raster's own slack,
    at least ``min_gap_mm`` / ``min_margin_mm``, in whole cells of ``mm_per_px`` as the raster takes them."""
    s_pair, s_wall = clearance_sigmas(error, footprints)
    res = mm_per_px
    gap = max(min_gap_mm, tau * s_pair - 0.5 * res)
    margin = max(min_margin_mm, tau * s_wall - 0.5 * res)
    return math.ceil(gap / res - 1e-9) * res, math.ceil(margin / res - 1e-9) * res


def _rung(ctx: _Context, tau: float) -> tuple[float, float]:
    return rung(tau, ctx.risk.error, ctx.footprints, ctx.tray.mm_per_px, ctx.settings.gap_mm, ctx.tray.margin_mm)


def _model(ctx: _Context, plan: Plan, trials: int, seed: int) -> tuple[RiskModel, np.ndarray]:
    fields = {fp.name: ctx.field_of(fp) for fp in ctx.footprints}
    return RiskModel.for_plan(plan, fields, ctx.grid, ctx.risk.error, trials, seed)


def _evaluate(ctx: _Context, plan: Plan, trials: int, seed: int) -> Risk:
    model, poses = _model(ctx, plan, trials, seed)
    return model.evaluate_plan(plan, poses)


def _search_seed(ctx: _Context) -> int:
    return ctx.seed * 7919 + 101  # the search's draws: never the stated risk's


def inflated_tray(tray: Tray, margin_mm: float) -> Tray:
    """``tray`` with ``margin_mm`` of clearance from every edge of its usable floor: the walls (``margin_mm``), and
    the floor mask's and the marker keep-outs' edges and the pre-occupied areas (eroded and grown by as many whole
    cells), for the optimiser to pack a rung on. Its keep-outs are folded into its floor grid."""
    r = int(math.ceil(margin_mm / tray.mm_per_px - 1e-9))
    floor, occupied = tray.floor_grid(), tray.occupied
    if r > 0:
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        if floor is not None:  # beyond the grid is the wall, which the margin keeps
            floor = cv2.erode(floor.astype(np.uint8), disc, borderType=cv2.BORDER_CONSTANT, borderValue=1).astype(bool)
        if occupied is not None:
            occupied = cv2.dilate(occupied.astype(np.uint8), disc).astype(bool)
    return Tray(tray.length_mm, tray.width_mm, tray.mm_per_px, max(tray.margin_mm, margin_mm), floor=floor,
                occupied=occupied)


def _inflated(ctx: _Context, gap: float, margin: float) -> tuple[Tray, PackSettings]:
    return inflated_tray(ctx.tray, margin), replace(ctx.settings, gap_mm=gap)


def _restore(ctx: _Context, plan: Plan) -> Plan:
    """``plan`` (made on an inflated rung) restated for the user's tray and settings: same poses, the user's tray,
    the metrics on it."""
    return _with_poses(ctx, plan, None)


def _with_poses(ctx: _Context, plan: Plan, poses: np.ndarray | None) -> Plan:
    """A copy of ``plan`` with its placed objects (execution order) at ``poses`` (n, 3) (None: where they are),
    on the user's tray, with its metrics recomputed."""
    by_name = {fp.name: fp for fp in ctx.footprints}
    placed = plan.placed
    new: list[Placement] = []
    k = 0
    grid = np.zeros(ctx.tray.shape, bool)
    placed_fps = []
    index = {id(p): i for i, p in enumerate(placed)}
    for p in plan.placements:
        q = Placement(p.name, p.step, p.placed, p.reason, p.x_mm, p.y_mm, p.yaw_deg, p.height_mm, p.mask_sha256,
                      dict(p.extra))
        if p.placed:
            i = index[id(p)]
            if poses is not None:
                q.x_mm, q.y_mm = round(float(poses[i, 0]), 4), round(float(poses[i, 1]), 4)
            fp = by_name[p.name]
            grid |= footprint_cells(fp, float(q.x_mm), float(q.y_mm), float(q.yaw_deg), ctx.tray)  # type: ignore[arg-type]
            placed_fps.append(fp)
            k += 1
        new.append(q)
    metrics = compute_metrics(ctx.tray, grid, placed_fps, len(plan.placements))
    settings = dict(plan.settings)
    settings.update(ctx.settings.to_json())
    return Plan(tray=ctx.tray.to_json(), strategy=plan.strategy, order=plan.order, placements=new, metrics=metrics,
                timing_ms=dict(plan.timing_ms), settings=settings)


def _valid(ctx: _Context, plan: Plan) -> bool:
    return check_plan(plan, ctx.footprints, ctx.tray, hand=ctx.settings.hand, gap_mm=ctx.settings.gap_mm).ok


def _spreader(ctx: _Context, plan: Plan) -> tuple[Spreader, np.ndarray]:
    by_name = {fp.name: fp for fp in ctx.footprints}
    placed = plan.placed
    objs = [SpreadObject(ctx.field_of(by_name[p.name]), ctx.fingers_of(by_name[p.name]),
                         np.array([float(p.x_mm), float(p.y_mm), float(p.yaw_deg)]))  # type: ignore[arg-type]
            for p in placed]
    sp = Spreader(objs, ctx.grid.floor, ctx.risk.error, ctx.settings.gap_mm, ctx.grid.free)
    return sp, np.array([o.pose for o in objs]).reshape(-1, 3)


def _calibration(ctx: _Context, sp: Spreader, poses: np.ndarray, plan: Plan) -> dict[tuple[int, int], float]:
    """Per clearance group (object pair, object and floor), the ratio of its Monte-Carlo failure frequency on
    ``plan`` (search draws) to its modelled probability at ``poses``: the spread's model of each group, calibrated."""
    model, _ = _model(ctx, plan, SEARCH_TRIALS, _search_seed(ctx))
    flags = model.flags(poses)
    w = sp.witnesses(poses, sp.reach(SPREAD_SIGMAS, 4.0))
    g = group_risk(w)
    prior = 1.0 / SEARCH_TRIALS
    out = {}
    for k, p_model in zip(w.keys, g, strict=True):
        a, b = k
        if b == -1:
            f = float(flags.overhang[:, a].mean())
        elif b >= 0:
            hit = flags.pairs.get((min(a, b), max(a, b)))
            f = float(hit.mean()) if hit is not None else 0.0
        else:
            continue
        out[k] = float(np.clip((f + prior) / (p_model + prior), *WEIGHT_RANGE))
    return out


def polish(ctx: _Context, cand: Candidate) -> Candidate:
    """The candidate re-spread (:mod:`traypack.pack.spread`) to the shortest layout whose search risk meets the
    bound. The spread's model of each clearance's failure probability is calibrated on the Monte-Carlo failures of
    that clearance (:func:`_calibration`), on the candidate and again on every spread (``BUDGET_STEPS`` spreads,
    each from the candidate's own layout, the budget the bound less the margin its 95% bound needs); the candidate
    itself when no spread does better."""
    if cand.placed == 0:
        return cand
    bound = ctx.risk.max_risk
    sp, start = _spreader(ctx, cand.plan)
    best = cand
    weights = _calibration(ctx, sp, start, cand.plan)
    b = FIRST_BUDGET * bound
    for _ in range(BUDGET_STEPS):
        new_poses, _, _ = spread(sp, start, b, reach_sigmas=SPREAD_SIGMAS, weight_of=weights)
        plan = _with_poses(ctx, cand.plan, new_poses)
        if not _valid(ctx, plan):
            b *= INVALID_BUDGET
            continue
        r = _evaluate(ctx, plan, SEARCH_TRIALS, _search_seed(ctx))
        c = Candidate(cand.label + f" spread {b:.3g}", plan, r)
        if c.key(bound) < best.key(bound):
            best = c
        # recalibrate on the spread layout, and aim the budget by how far its bound landed from the target
        new_w = _calibration(ctx, sp, new_poses, plan)
        for k, v in new_w.items():
            weights[k] = math.sqrt(weights.get(k, 1.0) * v)
        b *= float(np.clip(AIM * bound / max(r.p_either_upper95, 1e-4), *BUDGET_MOVE))
    return best


def _search_all(ctx: _Context, footprints: list[Footprint], jobs: list[tuple[float, float, float, int]],
                t_end: float) -> list[Plan]:
    """The optimiser's plan of every job (rung, gap, margin, seed), restated on the user's tray: in this process,
    or in ``ctx.workers`` processes (each run is work-counted: the same plans either way). Stops early (fewer
    plans) only past ``t_end``."""
    from traypack.pack.optimise import optimise
    from traypack.pack.portfolio import optimise_in_worker

    args = [(footprints, *_inflated(ctx, gap, margin), ctx.time_budget_s, seed, ctx.wall_cap_s)
            for _, gap, margin, seed in jobs]
    if ctx.workers <= 1:
        out = []
        for a in args:
            if time.perf_counter() > t_end:
                break
            out.append(_restore(ctx, optimise(*a[:3], time_budget_s=a[3], seed=a[4], wall_cap_s=a[5])))
        return out
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=ctx.workers, mp_context=mp.get_context("spawn")) as ex:
        futures = [ex.submit(optimise_in_worker, *a) for a in args]
        return [_restore(ctx, f.result()) for f in futures]


def _candidates_for(ctx: _Context, footprints: list[Footprint], t_end: float) -> list[Candidate]:
    """Every candidate layout of ``footprints`` (see the module docstring, steps 1-3)."""
    sub = replace(ctx, footprints=footprints)
    bound = ctx.risk.max_risk
    tau0 = start_tau(len(footprints), bound)
    # 1. the ladder: the lowest rung whose constructive plan meets the bound
    probes: dict[int, Candidate] = {}

    def probe(k: int) -> Candidate:
        if k not in probes:
            gap, margin = _rung(sub, tau0 + TAU_STEP * k)
            t, s = _inflated(sub, gap, margin)
            p = _restore(sub, plan_objects(footprints, t, s))
            probes[k] = Candidate(f"rung {k} (gap {gap:g}, margin {margin:g}) constructive", p,
                                  _evaluate(sub, p, SEARCH_TRIALS, _search_seed(sub)))
            ctx.log.append({"rung": k, "gap_mm": gap, "margin_mm": margin, "stage": "probe",
                            "used_length_mm": p.metrics["used_length_mm"], "placed": p.metrics["placed"],
                            "p_either": round(probes[k].risk.p_either, 4)})
        return probes[k]

    def ok(c: Candidate) -> bool:
        return c.placed == len(footprints) and c.risk.p_either_upper95 <= bound

    k = 0
    if ok(probe(0)):
        # the rungs below may still meet it: k is the lowest rung whose constructive plan does
        while k > -6 and ok(probe(k - 1)) and time.perf_counter() < t_end:
            k -= 1
    else:
        while k < 10 and not ok(probe(k)) and probe(k).placed == len(footprints) and time.perf_counter() < t_end:
            k += 1
    # 2. the search at the crossing rung and the one below it
    out: list[Candidate] = list(probes.values())
    jobs: list[tuple[float, float, float, int]] = []
    for dk, seeds in SEARCH_RUNGS:
        kk = k + dk
        gap, margin = _rung(sub, tau0 + TAU_STEP * kk)
        # rungs that round to the same clearances are searched once
        jobs += [(kk, gap, margin, ctx.seed + j) for j in range(seeds)
                 if not any(g == gap and m == margin and sd == ctx.seed + j for _, g, m, sd in jobs)]
    raw: list[Candidate] = []
    for (kk, gap, margin, seed), p in zip(jobs, _search_all(sub, footprints, jobs, t_end), strict=False):
        c = Candidate(f"rung {kk:g} (gap {gap:g}, margin {margin:g}) seed {seed}", p,
                      _evaluate(sub, p, SEARCH_TRIALS, _search_seed(sub)))
        ctx.log.append({"rung": kk, "gap_mm": gap, "margin_mm": margin, "seed": seed, "stage": "search",
                        "used_length_mm": p.metrics["used_length_mm"], "placed": p.metrics["placed"],
                        "p_either": round(c.risk.p_either, 4)})
        raw.append(c)
    out += raw
    # 3. clearance where it buys risk: the shortest layouts not far off the bound, and the best within it
    near = sorted((c for c in raw if c.placed == len(footprints) and c.risk.p_either_upper95 <= NEAR_BOUND * bound),
                  key=lambda c: c.key(NEAR_BOUND * bound))[:POLISHED]
    within = [c for c in raw if c.placed == len(footprints) and c.risk.p_either_upper95 <= bound]
    if within:
        best_in = min(within, key=lambda c: c.key(bound))
        if best_in not in near:
            near.append(best_in)
    for c in near:
        if time.perf_counter() > t_end:
            break
        c2 = polish(sub, c)
        if c2 is not c:
            ctx.log.append({"from": c.label, "stage": "spread", "used_length_mm": c2.plan.metrics["used_length_mm"],
                            "p_either": round(c2.risk.p_either, 4)})
            out.append(c2)
    return out


def plan_with_risk(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings, risk: RiskSettings,
                   time_budget_s: float = 1.0, seed: int = 0, wall_cap_s: float | None = None,
                   workers: int = 1) -> Plan:
    """The risk-aware plan of ``footprints`` (see the module docstring); ``metrics.risk`` states its risk on draws
    of seed ``seed`` that the search never used. ``workers`` > 1 runs the optimiser's searches in that many
    processes (the same plan, sooner on idle cores).

    ``settings.risk_planner`` records the search: its steps, the rounds of objects left out, ``met`` (the stated
    P(either) within the bound) and ``stopped_by`` (``done``, or ``clock`` when the wall-clock guard,
    ``ROUND_CAP_FACTOR`` times the optimiser's cap per round of objects, ended it early)."""
    from traypack.pack.optimise import optimise

    if not footprints:
        raise BadInput("no objects to plan", "name at least one object, or pass --objects-file")
    if not 1 <= workers <= 64:
        raise BadInput(f"workers must be 1..64, got {workers}", "use one worker per idle core")
    t0 = time.perf_counter()
    fps = list(footprints)
    ctx = _Context(fps, tray, settings, risk, time_budget_s, seed, wall_cap_s, TrayGrid.of(tray), workers=workers)
    cap = wall_cap_s if wall_cap_s is not None else default_wall_cap_s(time_budget_s)
    # the objects that fit at all: the plan without error; the others keep its reasons
    base = optimise(fps, tray, settings, time_budget_s=time_budget_s, seed=seed, wall_cap_s=wall_cap_s)
    fits = [i for i, p in enumerate(base.placements) if p.placed]
    order = [i for i in execution_order(fps, settings.order) if i in set(fits)]
    rounds: list[dict[str, Any]] = []
    chosen: tuple[Candidate, list[int]] | None = None
    best_all: tuple[Candidate, list[int]] | None = None
    stopped_by = "done"
    # how many objects of the execution order to keep: every one first, then bisected (keeping fewer is easier)
    lo, hi = 0, len(order)
    while hi > lo and stopped_by == "done":
        m = hi if not rounds else (lo + hi + 1) // 2
        keep = sorted(order[:m])
        t_end = time.perf_counter() + ROUND_CAP_FACTOR * cap
        cands = _candidates_for(ctx, [fps[i] for i in keep], t_end)
        best = min(cands, key=lambda c: c.key(risk.max_risk))
        met = best.placed == m and best.risk.p_either_upper95 <= risk.max_risk
        rounds.append({"objects": m, "best_p_either": round(best.risk.p_either, 4), "met": met})
        if best_all is None:
            best_all = (best, keep)
        if time.perf_counter() > t_end:
            stopped_by = "clock"
        if met:
            chosen, lo = (best, keep), m
        else:
            hi = m - 1
    if chosen is None:
        # nothing meets the bound, not even one object: the least risky plan of all objects, with its true risk
        chosen = best_all if best_all is not None else (
            Candidate("no error", base, _evaluate(ctx, base, SEARCH_TRIALS, _search_seed(ctx))), list(range(len(fps))))
    cand, keep = chosen
    if not _valid(ctx, cand.plan):  # never expected: every candidate is valid on the user's tray
        cand = Candidate("no error", base, _evaluate(ctx, base, SEARCH_TRIALS, _search_seed(ctx)))
        keep = list(range(len(fps)))
    stated = _evaluate(ctx, cand.plan, risk.trials, seed)
    plan = _merge(ctx, cand.plan, keep, base, order, rounds)
    plan.settings["risk_planner"] = {
        "max_risk": risk.max_risk, **risk.error.to_json(), "chosen": cand.label, "search_trials": SEARCH_TRIALS,
        "steps": ctx.log, "rounds": rounds, "met": stated.p_either <= risk.max_risk, "stopped_by": stopped_by,
    }
    plan.metrics["risk"] = stated.to_json()
    plan.timing_ms = {"total": round((time.perf_counter() - t0) * 1e3, 2)}
    return plan


def _merge(ctx: _Context, chosen: Plan, keep: list[int], base: Plan, order: list[int],
           rounds: list[dict[str, Any]]) -> Plan:
    """The chosen plan of the objects ``keep`` (request indices, in the order its placements hold them) as the plan
    of every requested object, in the request's order: an object the plan without error (``base``) could not place
    keeps that plan's reason; one left out for the risk says so, with the best risk found with it (the rounds that
    kept it, ``order`` being the execution order of the objects that fit)."""
    by_index = dict(zip(keep, chosen.placements, strict=True))
    left = []
    for i, fp in enumerate(ctx.footprints):
        if i in by_index:
            continue
        if not base.placements[i].placed:
            by_index[i] = base.placements[i]
            continue
        pos = order.index(i)
        with_it = [r["best_p_either"] for r in rounds if not r["met"] and r["objects"] > pos]
        why = f"left out to stay within the max risk {ctx.risk.max_risk:g}"
        if with_it:
            why += f" (the best plan with it: P(either) {min(with_it):.3f})"
        by_index[i] = Placement(fp.name, None, False, why, None, None, None, fp.height_mm, fp.mask_sha256())
        left.append(fp.name)
    out = Plan(tray=chosen.tray, strategy=chosen.strategy, order=chosen.order,
               placements=[by_index[i] for i in range(len(ctx.footprints))], metrics=dict(chosen.metrics),
               timing_ms=dict(chosen.timing_ms), settings=dict(chosen.settings))
    out.metrics["requested"] = len(ctx.footprints)
    if left:
        out.settings["risk_left_out"] = ", ".join(left)
    return out
