"""Robustness of a plan to placement error: Monte-Carlo perturbation, and the gap that makes it safe.

The paper measured the robot's actual placements 1.65-2.83 cm (average Euclidean) away from the plan, and a
plan failing because one object shifted. Here every placed object of a plan is perturbed independently, in
each of ``trials`` trials, by a translation drawn from N(0, ``sigma_mm``²) along x and along y (so the mean
Euclidean shift is sigma·sqrt(pi/2) ≈ 1.25·sigma) and a yaw error from N(0, ``yaw_sigma_deg``²) (default
:data:`YAW_DEG_PER_MM` · sigma, so a 10 mm sigma comes with a 2 degree yaw error), and the
perturbed layout is tested on the tray grid (the plan's resolution, cell-centre rasterisation as in
:func:`traypack.pack.validate.footprint_cells`):

- *collision*: two footprints share a grid cell;
- *overhang*: a footprint has a cell outside the usable floor (beyond the walls or the margin).

Per object: the probability it is involved in a collision, that it overhangs, and either. For the plan: the
probability that anything collides, that anything overhangs, and either ("failure"). Execution order is not
simulated: all errors
are drawn at once, which is what the robot sees at the end (a later object placed onto a shifted earlier one
collides with it).

:func:`safe_gap` re-plans the same objects with larger ``--gap-mm`` and returns the smallest gap (on a
``step_mm`` grid, found by bisection assuming the probability falls as the gap grows) whose *collision*
probability is at most ``target`` with 95% confidence (one-sided Wilson upper bound), and what that costs
in used length and objects placed. The gap separates objects from each other, not from the walls: an object
packed against a wall overhangs as soon as it is pushed outwards, whatever the gap; the lever for that is the
wall margin (``--margin-mm``), and the overhang probability is reported beside the collision probability.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.hand import Hand
from traypack.pack.tray import Tray
from traypack.plan import Plan

Z95 = 1.6448536269514722  # one-sided 95%
YAW_DEG_PER_MM = 0.2  # default yaw error per mm of translation error (sigma)


def wilson_upper(k: int, n: int, z: float = Z95) -> float:
    """One-sided Wilson score upper bound of a binomial proportion k/n (1.0 when n == 0)."""
    if n <= 0:
        return 1.0
    p = k / n
    z2 = z * z
    centre = p + z2 / (2 * n)
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return float(min(1.0, (centre + half) / (1 + z2 / n)))


def tray_from_plan(plan: Plan) -> Tray:
    """The plan's tray (size, resolution, margin). Floor/occupied images are not stored in plans: BadInput."""
    t = plan.tray
    if t.get("has_floor_mask") or t.get("has_occupied_mask"):
        raise BadInput("the plan was made with a tray floor or occupied mask, which plan.json does not store",
                       "re-evaluate it with the library, passing the same Tray")
    try:
        return Tray(float(t["length_mm"]), float(t["width_mm"]), float(t.get("mm_per_px", 1.0)),
                    float(t.get("margin_mm") or 0.0))
    except (KeyError, TypeError, ValueError) as exc:
        raise BadInput("the plan's tray has no length_mm/width_mm", "pass a plan.json written by `traypack pack`") from exc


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


class _Raster:
    """Fast cell-centre rasteriser of one footprint onto a padded tray grid (cv2.warpAffine, nearest)."""

    def __init__(self, fp: Footprint, res: float, width_mm: float, pad: int) -> None:
        self.f = max(1, int(np.ceil(res / fp.mm_per_px - 1e-9)))
        self.mask = fp.mask.astype(np.uint8)
        self.cu, self.cv = fp.centroid_px
        self.s = fp.mm_per_px
        h, w = fp.shape_px
        self.reach = 0.5 * np.hypot(h, w) * fp.mm_per_px + 2 * res
        self.res = res
        self.width_mm = width_mm
        self.pad = pad

    def cells(self, x: float, y: float, yaw_deg: float) -> tuple[int, int, np.ndarray]:
        """(row0, col0, bool block) in padded grid coordinates of the footprint at (x, y, yaw)."""
        r, f, P = self.res, self.f, self.pad
        c0 = int(np.floor((x - self.reach) / r)) + P
        r0 = int(np.floor((self.width_mm - y - self.reach) / r)) + P
        n = int(np.ceil(2 * self.reach / r)) + 2
        rs = r / f
        a = np.deg2rad(yaw_deg)
        c, sn = np.cos(a), np.sin(a)
        k = rs / self.s
        # sub-cell (j, i) of the block: centre X = (c0 - P) r + (j + 0.5) rs, Y = W - ((r0 - P) r + (i + 0.5) rs)
        X0 = (c0 - P) * r + 0.5 * rs - x
        Y0 = self.width_mm - (r0 - P) * r - 0.5 * rs - y
        M = np.array([
            [c * k, -sn * k, self.cu - 0.5 + (c * X0 + sn * Y0) / self.s],
            [sn * k, c * k, self.cv - 0.5 + (sn * X0 - c * Y0) / self.s],
        ])
        out = cv2.warpAffine(self.mask, M, (n * f, n * f), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
                             borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        b = out.astype(bool)
        if f > 1:
            b = b.reshape(n, f, n, f).any(axis=(1, 3))
        return r0, c0, b


@dataclass
class ObjectRisk:
    """Per object: probabilities over the trials (0..1)."""

    name: str
    step: int | None
    p_collision: float
    p_overhang: float
    p_any: float

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "step": self.step, "p_collision": round(self.p_collision, 4),
                "p_overhang": round(self.p_overhang, 4), "p_any": round(self.p_any, 4)}


@dataclass
class Robustness:
    """Result of :func:`perturb`: per-object and plan probabilities at one sigma."""

    sigma_mm: float
    yaw_sigma_deg: float
    trials: int
    seed: int
    objects: list[ObjectRisk]
    p_collision: float
    p_overhang: float
    p_fail: float
    fail_count: int
    upper95: float
    elapsed_ms: float = 0.0
    gap: GapSearch | None = None

    def to_json(self) -> dict[str, Any]:
        return {"schema": "traypack.robustness/1", "sigma_mm": self.sigma_mm,
                "mean_shift_mm": round(self.sigma_mm * np.sqrt(np.pi / 2), 3), "yaw_sigma_deg": self.yaw_sigma_deg,
                "trials": self.trials, "seed": self.seed, "p_collision": round(self.p_collision, 4),
                "p_overhang": round(self.p_overhang, 4), "p_fail": round(self.p_fail, 4),
                "p_fail_upper95": round(self.upper95, 4), "objects": [o.to_json() for o in self.objects],
                "elapsed_ms": round(self.elapsed_ms, 1), "gap_search": self.gap.to_json() if self.gap else None}


def perturb(plan: Plan, footprints: Mapping[str, Footprint], sigma_mm: float, trials: int = 500,
            yaw_sigma_deg: float | None = None, seed: int = 0, tray: Tray | None = None) -> Robustness:
    """Monte-Carlo robustness of ``plan`` (see the module docstring). ``footprints`` by name.

    Trials use common random numbers: the same ``seed`` gives the same draws for every plan with the same
    number of placed objects, so plans (and gaps) compare fairly.
    """
    if not (np.isfinite(sigma_mm) and sigma_mm >= 0):
        raise BadInput(f"--shift-sigma-mm must be >= 0, got {sigma_mm}", "pass the placement error, e.g. 10")
    if yaw_sigma_deg is None:
        yaw_sigma_deg = YAW_DEG_PER_MM * float(sigma_mm) if np.isfinite(sigma_mm) else 0.0
    if not (np.isfinite(yaw_sigma_deg) and yaw_sigma_deg >= 0):
        raise BadInput(f"yaw sigma must be >= 0 degrees, got {yaw_sigma_deg}", "pass e.g. 2")
    if trials < 1:
        raise BadInput(f"--trials must be at least 1, got {trials}", "pass e.g. --trials 500")
    t0 = time.perf_counter()
    tray = tray or tray_from_plan(plan)
    placed = plan.placed
    missing = sorted({p.name for p in placed if p.name not in footprints})
    if missing:
        raise BadInput(f"no footprint for {', '.join(missing)}", "pass --db with the DB the plan was made from")
    res = tray.mm_per_px
    rasters = [_Raster(footprints[p.name], res, tray.width_mm, 0) for p in placed]
    pad = int(np.ceil(max((r.reach for r in rasters), default=0) / res + 3 * sigma_mm / res)) + 4
    for r in rasters:
        r.pad = pad
    rows, cols = tray.shape
    usable = np.zeros((rows + 2 * pad, cols + 2 * pad), bool)
    usable[pad : pad + rows, pad : pad + cols] = tray.usable()
    n = len(placed)
    rng = np.random.default_rng(seed)
    dxy = rng.normal(0.0, 1.0, (trials, n, 2)) * sigma_mm
    dyaw = rng.normal(0.0, 1.0, (trials, n)) * yaw_sigma_deg
    coll = np.zeros((trials, n), bool)
    over = np.zeros((trials, n), bool)
    H, W = usable.shape
    count = np.zeros((H, W), np.int16)
    owner = np.full((H, W), -1, np.int32)
    for t in range(trials):
        count[:] = 0
        owner[:] = -1
        for i, (p, r) in enumerate(zip(placed, rasters, strict=True)):
            r0, c0, b = r.cells(float(p.x_mm) + dxy[t, i, 0], float(p.y_mm) + dxy[t, i, 1],  # type: ignore[arg-type]
                                float(p.yaw_deg) + dyaw[t, i])  # type: ignore[arg-type]
            h, w = b.shape
            rr0, cc0 = max(r0, 0), max(c0, 0)
            rr1, cc1 = min(r0 + h, H), min(c0 + w, W)
            blk = b[rr0 - r0 : rr1 - r0, cc0 - c0 : cc1 - c0]
            if blk.sum() < b.sum():
                over[t, i] = True  # beyond the padded grid: certainly off the tray
            cnt = count[rr0:rr1, cc0:cc1]
            if (blk & ~usable[rr0:rr1, cc0:cc1]).any():
                over[t, i] = True
            hit = blk & (cnt > 0)
            if hit.any():
                coll[t, i] = True
                for j in np.unique(owner[rr0:rr1, cc0:cc1][hit]):
                    coll[t, int(j)] = True
            cnt += blk
            owner[rr0:rr1, cc0:cc1][blk] = i
    anyo = coll | over
    fail = anyo.any(axis=1)
    objs = [ObjectRisk(p.name, p.step, float(coll[:, i].mean()), float(over[:, i].mean()), float(anyo[:, i].mean()))
            for i, p in enumerate(placed)]
    k = int(fail.sum())
    return Robustness(float(sigma_mm), float(yaw_sigma_deg), int(trials), int(seed), objs,
                      float(coll.any(axis=1).mean()) if n else 0.0, float(over.any(axis=1).mean()) if n else 0.0,
                      float(fail.mean()) if n else 0.0, k, wilson_upper(k, trials),
                      (time.perf_counter() - t0) * 1000)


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
