"""Robustness of a plan to placement error (the report's view of :mod:`traypack.pack.risk`), and the uniform gap
that makes it safe.

The paper measured the robot's actual placements 1.65-2.83 cm (average Euclidean) away from the plan, and a
plan failing because one object shifted. :func:`perturb` states a plan's risk under an error with the project's
one risk model (:func:`traypack.pack.risk.plan_risk`: every placed object shifted by N(0, sigma²) per axis and
turned by N(0, yaw sigma²), the perturbed layout tested as the plan checker tests plans); the report's default yaw
error is :data:`YAW_DEG_PER_MM` degrees per mm of sigma.

:func:`safe_gap` is the uniform answer the risk-aware planner (:mod:`traypack.pack.safe`) is measured against: it
re-plans the same objects with larger ``--gap-mm`` and returns the smallest gap (on a ``step_mm`` grid, found by
bisection assuming the probability falls as the gap grows) whose *collision* probability is at most ``target``
with 95% confidence, and what that costs in used length and objects placed. The gap separates objects from each
other, not from the walls; the lever for overhangs is the wall margin (``--margin-mm``).
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.hand import Hand
from traypack.pack.risk import PlacementError, Risk, plan_risk, wilson_upper
from traypack.pack.tray import Tray
from traypack.plan import Plan

YAW_DEG_PER_MM = 0.2  # the report's default yaw error per mm of translation error (sigma)

__all__ = ["GapSearch", "GapTry", "Robustness", "perturb", "safe_gap", "settings_from_plan", "tray_from_plan",
           "wilson_upper"]


def tray_from_plan(plan: Plan) -> Tray:
    """The plan's tray (:meth:`traypack.pack.tray.Tray.from_json`)."""
    return Tray.from_json(plan.tray)


def settings_from_plan(plan: Plan, gap_mm: float | None = None) -> Any:
    """:class:`traypack.pack.PackSettings` the plan was made with (strategy, order, gap, rotations, hand)."""
    from traypack.pack import PackSettings

    s = plan.settings or {}
    h = s.get("hand")
    hand = None if not h else Hand(str(h.get("name", "custom")), float(h["finger_width_mm"]),
                                   float(h["finger_thickness_mm"]), float(h["max_opening_mm"]))
    return PackSettings(strategy=plan.strategy or "compact", order=plan.order or "height",
                        gap_mm=float(s.get("gap_mm", 2.0) if gap_mm is None else gap_mm),
                        rotations=int(s.get("rotations", 24)), hand=hand)


@dataclass
class Robustness:
    """A plan's :class:`traypack.pack.risk.Risk` at one error, as the report shows it (and the gap search)."""

    risk: Risk
    gap: GapSearch | None = None

    @property
    def p_collision(self) -> float:
        return self.risk.p_collision

    @property
    def p_overhang(self) -> float:
        return self.risk.p_overhang

    @property
    def p_fail(self) -> float:
        return self.risk.p_either

    @property
    def objects(self) -> list[Any]:
        """Per placed object (:class:`traypack.pack.risk.ObjectRisk`)."""
        return self.risk.objects

    @property
    def yaw_sigma_deg(self) -> float:
        return self.risk.yaw_sigma_deg

    def to_json(self) -> dict[str, Any]:
        r = self.risk
        return {"schema": "traypack.robustness/1", "sigma_mm": r.sigma_mm,
                "mean_shift_mm": round(r.sigma_mm * np.sqrt(np.pi / 2), 3), "yaw_sigma_deg": r.yaw_sigma_deg,
                "trials": r.trials, "seed": r.seed, "p_collision": round(r.p_collision, 4),
                "p_overhang": round(r.p_overhang, 4), "p_fail": round(r.p_either, 4),
                "p_fail_upper95": round(r.p_either_upper95, 4),
                "objects": [{**o.to_json(), "p_any": round(o.p_either, 4)} for o in r.objects],
                "elapsed_ms": round(r.elapsed_ms, 1), "gap_search": self.gap.to_json() if self.gap else None}


def perturb(plan: Plan, footprints: Mapping[str, Footprint], sigma_mm: float, trials: int = 500,
            yaw_sigma_deg: float | None = None, seed: int = 0, tray: Tray | None = None) -> Robustness:
    """The risk of ``plan`` at ``sigma_mm`` (and ``yaw_sigma_deg``, default :data:`YAW_DEG_PER_MM` per mm of
    sigma) with ``trials`` trials of seed ``seed`` (common random numbers: the same draws for every plan of as many
    placed objects); ``footprints`` by name."""
    if not (np.isfinite(sigma_mm) and 0 <= sigma_mm <= 1000):
        raise BadInput(f"--shift-sigma-mm must be 0..1000 mm, got {sigma_mm}", "pass the placement error, e.g. 10")
    if yaw_sigma_deg is None:
        yaw_sigma_deg = min(1000.0, YAW_DEG_PER_MM * float(sigma_mm))
    if not (np.isfinite(yaw_sigma_deg) and 0 <= yaw_sigma_deg <= 1000):
        raise BadInput(f"yaw sigma must be 0..1000 degrees, got {yaw_sigma_deg}", "pass e.g. 2")
    if not (isinstance(trials, int) and 1 <= trials <= 1_000_000):
        raise BadInput(f"--trials must be 1..1000000, got {trials}", "pass e.g. --trials 500")
    t0 = time.perf_counter()
    tray = tray or tray_from_plan(plan)
    r = plan_risk(plan, footprints, tray, PlacementError(float(sigma_mm), float(yaw_sigma_deg)), trials, seed)
    r.elapsed_ms = (time.perf_counter() - t0) * 1000
    return Robustness(r)


@dataclass
class GapTry:
    """One evaluated gap: the re-planned layout's numbers."""

    gap_mm: float
    placed: int
    requested: int
    used_length_mm: float
    p_collision: float
    upper95: float

    def to_json(self) -> dict[str, Any]:
        return {"gap_mm": self.gap_mm, "placed": self.placed, "requested": self.requested,
                "used_length_mm": self.used_length_mm, "p_collision": round(self.p_collision, 4),
                "p_collision_upper95": round(self.upper95, 4)}


@dataclass
class GapSearch:
    """Result of :func:`safe_gap`. ``gap_mm`` is None when no gap up to ``max_gap_mm`` meets the target with
    every object that the original plan placed still placed."""

    target: float
    base_gap_mm: float
    base_used_length_mm: float
    base_placed: int
    gap_mm: float | None
    used_length_mm: float | None
    placed: int | None
    tries: list[GapTry] = field(default_factory=list)
    plan: Plan | None = None
    note: str = ""

    @property
    def cost_mm(self) -> float | None:
        """Extra used length (mm along x) of the safe gap over the plan's own gap."""
        return None if self.used_length_mm is None else round(self.used_length_mm - self.base_used_length_mm, 3)

    def to_json(self) -> dict[str, Any]:
        return {"target": self.target, "criterion": "one-sided 95% Wilson upper bound of P(collision) <= target, all objects still placed",
                "base_gap_mm": self.base_gap_mm, "base_used_length_mm": self.base_used_length_mm,
                "base_placed": self.base_placed, "gap_mm": self.gap_mm, "used_length_mm": self.used_length_mm,
                "placed": self.placed, "cost_used_length_mm": self.cost_mm, "note": self.note,
                "tries": [t.to_json() for t in sorted(self.tries, key=lambda t: t.gap_mm)]}


def safe_gap(plan: Plan, footprints: Mapping[str, Footprint] | Sequence[Footprint], sigma_mm: float,
             trials: int = 300, yaw_sigma_deg: float | None = None, seed: int = 0, target: float = 0.05,
             step_mm: float = 2.0, max_gap_mm: float = 40.0) -> GapSearch:
    """The smallest planner gap (mm) that keeps the collision probability <= ``target`` (module docstring).

    ``footprints`` must hold every object the plan requested (placed or not), by name or as a list; objects
    are re-planned in the plan's requested order with its strategy, order, rotations and hand.
    """
    from traypack.pack import plan_objects

    fps = footprints if isinstance(footprints, Mapping) else {fp.name: fp for fp in footprints}
    missing = sorted({p.name for p in plan.placements if p.name not in fps})
    if missing:
        raise BadInput(f"no footprint for {', '.join(missing)}", "pass --db with the DB the plan was made from")
    if not (0 < target < 1):
        raise BadInput(f"target probability must be in (0, 1), got {target}", "pass e.g. 0.05")
    if not (step_mm > 0 and max_gap_mm >= 0):
        raise BadInput("gap step must be > 0 and the largest gap >= 0 mm", "pass e.g. step 2, max 40")
    tray = tray_from_plan(plan)
    base = settings_from_plan(plan)
    requested = [fps[p.name] for p in plan.placements]
    base_placed = int(plan.metrics.get("placed", len(plan.placed)))
    out = GapSearch(target, base.gap_mm, float(plan.metrics.get("used_length_mm", 0.0)), base_placed, None, None, None)
    cache: dict[float, tuple[GapTry, Plan]] = {}

    def evaluate(g: float) -> tuple[GapTry, Plan]:
        g = round(g, 6)
        if g not in cache:
            p = plan if abs(g - base.gap_mm) < 1e-9 else plan_objects(requested, tray, settings_from_plan(plan, g))
            r = perturb(p, fps, sigma_mm, trials, yaw_sigma_deg, seed, tray)
            gt = GapTry(g, int(p.metrics["placed"]), int(p.metrics["requested"]), float(p.metrics["used_length_mm"]),
                        r.p_collision, wilson_upper(int(round(r.p_collision * trials)), trials))
            out.tries.append(gt)
            cache[g] = (gt, p)
        return cache[g]

    def good(t: GapTry) -> bool:
        return t.upper95 <= target and t.placed >= base_placed

    grid = [base.gap_mm + k * step_mm for k in range(int(np.floor((max_gap_mm - base.gap_mm) / step_mm + 1e-9)) + 1)]
    if not grid:
        grid = [base.gap_mm]
    t0, _ = evaluate(grid[0])
    if good(t0):
        lo_ok = 0
    else:
        t_hi, _ = evaluate(grid[-1])
        if not good(t_hi):
            # the largest gap fails: find out whether by risk or because objects no longer fit
            why = ("objects no longer all fit" if t_hi.placed < base_placed else
                   f"P(collision) is still {t_hi.p_collision:.0%} (bound {t_hi.upper95:.0%})")
            out.note = (f"no gap up to {grid[-1]:g} mm meets the {target:.0%} bound at sigma {sigma_mm:g} mm: "
                        f"at {grid[-1]:g} mm {why}")
            return out
        lo, hi = 0, len(grid) - 1  # grid[lo] fails, grid[hi] passes
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if good(evaluate(grid[mid])[0]):
                hi = mid
            else:
                lo = mid
        lo_ok = hi
    t, p = evaluate(grid[lo_ok])
    out.gap_mm, out.used_length_mm, out.placed, out.plan = t.gap_mm, t.used_length_mm, t.placed, p
    return out
