"""The placement-error model: how likely a plan is to fail when the robot does not put objects exactly where
the plan says. One model for the whole project: the planner minimises it, plans state it, reports show it.

The robot's error is :class:`PlacementError`: every placed object lands at its planned pose plus a translation
drawn from N(0, sigma_mm²) along x and along y of the tray frame (independently; the mean Euclidean shift is
sigma·sqrt(pi/2) ≈ 1.25·sigma) and a yaw error drawn from N(0, yaw_sigma_deg²) about its centroid, independently
for every object. In each of ``trials`` Monte-Carlo trials all objects are perturbed at once (what the robot sees
at the end: an object placed onto a shifted earlier one collides with it), and the perturbed layout fails where
the plan checker (:func:`traypack.pack.validate.check_plan`) would refuse it, on the plan's own grid:

- *collision*: two footprints share floor, i.e. a cell centre of the tray grid lies on both (on a pixel of each
  mask), or a footprint covers a cell centre of a pre-occupied area;
- *overhang*: a footprint covers the centre of a cell that is not usable floor: beyond a wall, in the wall
  margin, off a floor mask, or in a marker's keep-out (the marker square grown by its quiet zone).

:class:`Risk` holds P(some collision), P(some overhang), P(either) with its one-sided 95% Wilson upper bound,
and the same per object. The draws are common random numbers: the same ``seed`` gives the same draws to every
layout of the same number of placed objects (by execution step), so two plans of the same objects compare
fairly and a plan's risk is a deterministic function of the plan, the footprints and the seed.

The test is vectorised in three stages, each exact for what it passes on: the trials in which two objects (or an
object and the floor's edge) moved closer than their nominal clearance; among those, the trials in which their
continuous outlines meet (each footprint's outline points looked up in the other's signed distance field,
:mod:`traypack.pack.fields`; only the points within six standard deviations of the relative displacement, only
the pairs of objects that close); and among those, the cell centres of the overlap's bounding box tested on both
masks, as the plan checker does. Finger zones are not part of the risk: they are
there only during release, and the plan keeps them clear of earlier objects. What the model does not cover:
objects that topple, slide after release or push each other, errors that are correlated between objects (a
mis-calibrated tray pose shifts everything together: `localize` reports that).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from traypack.errors import BadInput
from traypack.pack.fields import FloorField, ShapeField, floor_field, footprint_field, place, to_frame

if TYPE_CHECKING:
    from traypack.footprint import Footprint
    from traypack.pack.tray import Tray
    from traypack.plan import Plan

Z95 = 1.6448536269514722  # one-sided 95% normal quantile
#: relative displacements beyond this many standard deviations are not drawn often enough to matter
REACH_SIGMAS = 6.0
#: default Monte-Carlo trials of a plan's stated risk
DEFAULT_TRIALS = 2000


def wilson_upper(k: int, n: int, z: float = Z95) -> float:
    """One-sided Wilson score upper bound of a binomial proportion k/n (1.0 when n == 0)."""
    if n <= 0:
        return 1.0
    p = k / n
    z2 = z * z
    centre = p + z2 / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return float(min(1.0, (centre + half) / (1 + z2 / n)))


@dataclass(frozen=True)
class PlacementError:
    """The robot's placement error, 1-sigma: translation per axis of the tray frame (mm), yaw (degrees)."""

    sigma_mm: float = 0.0
    yaw_sigma_deg: float = 0.0

    def __post_init__(self) -> None:
        for name, unit in (("sigma_mm", "mm"), ("yaw_sigma_deg", "degrees")):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int | float) and math.isfinite(v) and 0 <= v <= 1000):
                raise BadInput(f"placement error {name} must be a number of {unit} in 0..1000, got {v!r}",
                               "give the robot's 1-sigma placement error, e.g. 2.4 mm and 0.5 degrees")

    @property
    def declared(self) -> bool:
        """True when there is an error to plan for (sigma or yaw sigma above 0)."""
        return self.sigma_mm > 0 or self.yaw_sigma_deg > 0

    def to_json(self) -> dict[str, float]:
        return {"sigma_mm": self.sigma_mm, "yaw_sigma_deg": self.yaw_sigma_deg}


@dataclass
class ObjectRisk:
    """One placed object's probabilities over the trials (0..1)."""

    name: str
    step: int | None
    p_collision: float
    p_overhang: float
    p_either: float

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "step": self.step, "p_collision": round(self.p_collision, 4),
                "p_overhang": round(self.p_overhang, 4), "p_either": round(self.p_either, 4)}


@dataclass
class Risk:
    """A layout's risk under a :class:`PlacementError` (see the module docstring)."""

    sigma_mm: float
    yaw_sigma_deg: float
    trials: int
    seed: int
    p_collision: float
    p_overhang: float
    p_either: float
    p_either_upper95: float
    failures: int
    objects: list[ObjectRisk]
    elapsed_ms: float = 0.0

    def to_json(self) -> dict[str, Any]:
        """The plan's ``metrics.risk`` (probabilities rounded to 4 decimals)."""
        return {"sigma_mm": self.sigma_mm, "yaw_sigma_deg": self.yaw_sigma_deg, "trials": self.trials,
                "seed": self.seed, "p_collision": round(self.p_collision, 4), "p_overhang": round(self.p_overhang, 4),
                "p_either": round(self.p_either, 4), "p_either_upper95": round(self.p_either_upper95, 4),
                "objects": [o.to_json() for o in self.objects]}


@dataclass
class TrialFlags:
    """Per trial and object, bool (trials, n): collision and overhang; per colliding pair (i < j), bool (trials,)."""

    collision: np.ndarray
    overhang: np.ndarray
    pairs: dict[tuple[int, int], np.ndarray]


@dataclass(frozen=True)
class TrayGrid:
    """The plan's grid as the risk model tests it: ``usable`` bool (rows, cols) (cell (r, c) covering x in [c, c +
    1) * res and y in [width - (r + 1) res, width - r res), as :class:`traypack.pack.tray.Tray`), ``occupied``
    bool (rows, cols) or None, their fields (:func:`traypack.pack.fields.floor_field`)."""

    usable: np.ndarray
    occupied: np.ndarray | None
    mm_per_px: float
    width_mm: float
    floor: FloorField
    free: FloorField | None
    #: float (k, 2): the corners (tray frame, mm) of the usable floor's outline and of the occupied area's
    usable_corners: np.ndarray
    occupied_corners: np.ndarray

    @classmethod
    def of(cls, tray: Tray) -> TrayGrid:
        occ = tray.occupied if tray.occupied is not None and tray.occupied.any() else None
        usable = tray.usable()
        res, w = tray.mm_per_px, tray.width_mm
        return cls(usable, occ, res, w, floor_field(usable, res, w),
                   None if occ is None else floor_field(~occ, res, w),
                   _outline_corners(usable, res, w),
                   np.zeros((0, 2)) if occ is None else _outline_corners(occ, res, w))

    def cell_value(self, grid: np.ndarray, rr: np.ndarray, cc: np.ndarray, outside: bool) -> np.ndarray:
        """``grid[rr, cc]`` (bool (k,)), ``outside`` for cells beyond the grid."""
        rows, cols = grid.shape
        ok = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        out = np.full(rr.shape, outside, dtype=bool)
        out[ok] = grid[rr[ok], cc[ok]]
        return out


def _outline_corners(grid: np.ndarray, res: float, width_mm: float) -> np.ndarray:
    """The grid vertices (tray frame, mm; (k, 2)) where the outline of the union of ``grid``'s True cells turns."""
    g = np.pad(grid.astype(np.int8), 1)
    a, b, c, d = g[:-1, :-1], g[:-1, 1:], g[1:, :-1], g[1:, 1:]
    n = a + b + c + d
    turn = (n == 1) | (n == 3) | ((n == 2) & (a == d))
    rr, cc = np.nonzero(turn)  # vertex (rr, cc) of the padded grid = corner (row rr - 1 + 1, col cc) ... unpadded
    # vertex between padded cells (rr, cc) and (rr + 1, cc + 1) is the unpadded grid corner (rr, cc)
    return np.stack([cc * res, width_mm - rr * res], axis=1).astype(np.float64)


class RiskModel:
    """The error model prepared for a set of placed footprints on one tray; :meth:`evaluate` takes their poses.

    Args:
        fields: one footprint :class:`ShapeField` per placed object (:func:`traypack.pack.fields.footprint_field`),
            in execution order.
        grid: the tray's grid (:meth:`TrayGrid.of`).
        error: the placement error.
        trials: Monte-Carlo trials; seed: the draws' seed (common random numbers, see the module docstring).
    """

    def __init__(self, fields: Sequence[ShapeField], grid: TrayGrid, error: PlacementError,
                 trials: int = DEFAULT_TRIALS, seed: int = 0) -> None:
        if isinstance(trials, bool) or not (isinstance(trials, int) and 1 <= trials <= 1_000_000):
            raise BadInput(f"Monte-Carlo trials must be 1..1000000, got {trials!r}", "pass e.g. 2000 trials")
        if any(f.mask is None for f in fields):
            raise ValueError("the risk model takes footprint fields")
        self.fields = list(fields)
        self.grid = grid
        self.floor = grid.floor
        self.obstacles = grid.free
        self.error = error
        self.trials = int(trials)
        self.seed = int(seed)
        n = len(self.fields)
        z = np.random.default_rng(self.seed).standard_normal((self.trials, n, 3))
        self.dxy = z[:, :, :2] * error.sigma_mm  # (T, n, 2) mm
        self.dyaw = z[:, :, 2] * error.yaw_sigma_deg  # (T, n) degrees
        self._turn = np.deg2rad(np.abs(self.dyaw))  # (T, n) rad
        self._shift = np.hypot(self.dxy[:, :, 0], self.dxy[:, :, 1])  # (T, n) mm

    def spread_mm(self, i: int, j: int | None = None) -> float:
        """Standard deviation (mm) of how far an outline point of object ``i`` (relative to object ``j``, or to
        the tray when None) moves along a direction, at its farthest from the centroid."""
        yaw = math.radians(self.error.yaw_sigma_deg)
        v = self.error.sigma_mm ** 2 + (self.fields[i].radius_mm * yaw) ** 2
        if j is not None:
            v += self.error.sigma_mm ** 2 + (self.fields[j].radius_mm * yaw) ** 2
        return math.sqrt(v)

    def flags(self, poses: np.ndarray) -> TrialFlags:
        """Collision and overhang flags per trial for ``poses`` float (n, 3): (x_mm, y_mm, yaw_deg) per object."""
        poses = np.asarray(poses, dtype=np.float64)
        n = len(self.fields)
        if poses.shape != (n, 3):
            raise ValueError(f"poses must be ({n}, 3), got {poses.shape}")
        T = self.trials
        coll = np.zeros((T, n), bool)
        over = np.zeros((T, n), bool)
        pairs: dict[tuple[int, int], np.ndarray] = {}
        px = poses[:, 0][None, :] + self.dxy[:, :, 0]
        py = poses[:, 1][None, :] + self.dxy[:, :, 1]
        pa = poses[:, 2][None, :] + self.dyaw
        for i in range(n):
            fi = self.fields[i]
            reach = REACH_SIGMAS * self.spread_mm(i) + self.floor.h_mm
            # a trial can only fail when the object's farthest point moves more than its nominal clearance
            moved = self._shift[:, i] + fi.radius_mm * self._turn[:, i]
            for field, out, bad_cells, outside, corners in (
                    (self.floor, over, ~self.grid.usable, True, self.grid.usable_corners),
                    (self.obstacles, coll, self.grid.occupied, False, self.grid.occupied_corners)):
                if field is None or bad_cells is None:
                    continue
                nominal = field.lookup(place(fi.boundary, *poses[i]))
                keep = nominal < reach
                if not keep.any():
                    continue
                todo = np.flatnonzero(moved >= float(nominal[keep].min()))
                if todo.size == 0:
                    continue
                q = place(fi.boundary[keep], px[todo, i], py[todo, i], pa[todo, i])  # (t, k, 2)
                val = field.lookup(q)
                meet = val.min(axis=1) < 0
                if not meet.any():
                    continue
                tt = todo[meet]
                near = corners[np.hypot(corners[:, 0] - poses[i, 0], corners[:, 1] - poses[i, 1])
                               <= fi.radius_mm + reach + 2 * fi.h_mm]
                pose = (px[tt, i], py[tt, i], pa[tt, i])
                sets = [(q[meet], val[meet] < 0)]
                if near.size:
                    # the bad region's corners inside the footprint are corners of the covered part too
                    sets.append((np.broadcast_to(near, (tt.size, *near.shape)), fi.inside(to_frame(near[None], *pose))))
                out[tt, i] |= self._lattice_hits(sets, [(fi, pose)], (bad_cells, outside), fi.h_mm)
        for i in range(n):
            for j in range(i + 1, n):
                hit = self._pair(i, j, poses, px, py, pa)
                if hit is not None:
                    pairs[(i, j)] = hit
                    coll[:, i] |= hit
                    coll[:, j] |= hit
        return TrialFlags(coll, over, pairs)

    def _pair(self, i: int, j: int, poses: np.ndarray, px: np.ndarray, py: np.ndarray,
              pa: np.ndarray) -> np.ndarray | None:
        """bool (T,): the trials in which objects i and j overlap; None when they never do."""
        fi, fj = self.fields[i], self.fields[j]
        reach = REACH_SIGMAS * self.spread_mm(i, j) + fi.h_mm + fj.h_mm
        if math.hypot(poses[i, 0] - poses[j, 0], poses[i, 1] - poses[j, 1]) > fi.radius_mm + fj.radius_mm + reach:
            return None
        rel = np.hypot(self.dxy[:, i, 0] - self.dxy[:, j, 0], self.dxy[:, i, 1] - self.dxy[:, j, 1])
        hit = np.zeros(self.trials, bool)
        for a, b in ((i, j), (j, i)):
            fa, fb = self.fields[a], self.fields[b]
            nominal = fa.lookup(to_frame(place(fb.boundary, *poses[b]), *poses[a]))
            keep = nominal < reach
            if not keep.any():
                continue
            # a point of b moves in a's frame by at most the relative shift, b's turn about its centroid and a's
            # turn about its own (the point lies within a's radius plus the reach of it)
            moved = rel + fb.radius_mm * self._turn[:, b] + (fa.radius_mm + reach) * self._turn[:, a]
            todo = np.flatnonzero(~hit & (moved >= float(nominal[keep].min())))
            if todo.size == 0:
                continue
            w = place(fb.boundary[keep], px[todo, b], py[todo, b], pa[todo, b])  # (t, k, 2)
            local = to_frame(w, px[todo, a], py[todo, a], pa[todo, a])
            val = fa.lookup(local)
            meet = val.min(axis=1) < 0
            if not meet.any():
                continue
            tt = todo[meet]
            pose_a = (px[tt, a], py[tt, a], pa[tt, a])
            pose_b = (px[tt, b], py[tt, b], pa[tt, b])
            # the other side of the overlap: a's outline points inside b
            wa = place(fa.boundary, *pose_a)
            in_b = fb.lookup(to_frame(wa, *pose_b)) < 0
            sets = [(w[meet], val[meet] < 0), (wa, in_b)]
            hit[tt] |= self._lattice_hits(sets, [(fa, pose_a), (fb, pose_b)], None, max(fa.h_mm, fb.h_mm))
        return hit if hit.any() else None

    def _lattice_hits(self, sets: list[tuple[np.ndarray, np.ndarray]],
                      shapes: list[tuple[ShapeField, tuple[np.ndarray, np.ndarray, np.ndarray]]],
                      bad: tuple[np.ndarray, bool] | None, step_mm: float) -> np.ndarray:
        """bool (t,): per trial, whether a cell centre lies on every footprint of ``shapes`` (each a field and its
        poses (x, y, yaw) per trial, arrays (t,)) and, with ``bad`` = (grid, value beyond the grid), in a cell where
        the grid is True. Only the cell centres of the box of the points marked in ``sets`` (each (points (t, k, 2),
        mask (t, k))), grown by the outline's sampling step and a cell, are tested: the vertices of the region
        tested (an overlap, or a footprint's part off the floor) are among those points."""
        t = sets[0][0].shape[0]
        lo = np.full((t, 2), np.inf)
        hi = np.full((t, 2), -np.inf)
        for pts, m in sets:
            lo = np.minimum(lo, np.where(m[..., None], pts, np.inf).min(axis=1))
            hi = np.maximum(hi, np.where(m[..., None], pts, -np.inf).max(axis=1))
        ok = np.isfinite(lo).all(axis=1)
        out = np.zeros(t, bool)
        if not ok.any():
            return out
        res, width = self.grid.mm_per_px, self.grid.width_mm
        grow = step_mm + res
        idx = np.flatnonzero(ok)
        c0 = np.floor((lo[idx, 0] - grow) / res - 0.5).astype(np.int64)
        c1 = np.ceil((hi[idx, 0] + grow) / res - 0.5).astype(np.int64)
        r0 = np.floor((width - hi[idx, 1] - grow) / res - 0.5).astype(np.int64)
        r1 = np.ceil((width - lo[idx, 1] + grow) / res - 0.5).astype(np.int64)
        nw, nh = c1 - c0 + 1, r1 - r0 + 1
        sizes = nw * nh
        # every trial's own box, flattened (ragged), in chunks of about a million cell centres
        start = 0
        while start < idx.size:
            stop = start + 1
            total = int(sizes[start])
            while stop < idx.size and total + int(sizes[stop]) <= 1_000_000:
                total += int(sizes[stop])
                stop += 1
            sz = sizes[start:stop]
            trial = np.repeat(np.arange(start, stop), sz)
            local = np.arange(int(sz.sum())) - np.repeat(np.cumsum(sz) - sz, sz)
            cc = c0[trial] + local % nw[trial]
            rr = r0[trial] + local // nw[trial]
            cen = np.stack([(cc + 0.5) * res, width - (rr + 0.5) * res], axis=-1)[:, None, :]  # (N, 1, 2)
            hit = np.ones(cc.size, bool)
            rows_ = idx[trial]
            for f, (x, y, a) in shapes:
                hit &= f.inside(to_frame(cen, x[rows_], y[rows_], a[rows_]))[:, 0]
            if bad is not None:
                hit &= self.grid.cell_value(bad[0], rr, cc, bad[1])
            out[idx[start:stop]] = np.bincount(trial[hit] - start, minlength=stop - start) > 0
            start = stop
        return out

    @classmethod
    def for_plan(cls, plan: Plan, fields: Mapping[str, ShapeField], grid: TrayGrid, error: PlacementError,
                 trials: int = DEFAULT_TRIALS, seed: int = 0) -> tuple[RiskModel, np.ndarray]:
        """The model of ``plan``'s placed objects (execution order; ``fields`` by name) and their poses (n, 3)."""
        placed = plan.placed
        model = cls([fields[p.name] for p in placed], grid, error, trials, seed)
        poses = np.array([[float(p.x_mm), float(p.y_mm), float(p.yaw_deg)] for p in placed],  # type: ignore[arg-type]
                         dtype=np.float64).reshape(-1, 3)
        return model, poses

    def evaluate_plan(self, plan: Plan, poses: np.ndarray) -> Risk:
        """:meth:`evaluate` of ``poses`` labelled with ``plan``'s placed objects."""
        placed = plan.placed
        return self.evaluate(poses, [p.name for p in placed], [p.step for p in placed])

    def evaluate(self, poses: np.ndarray, names: Sequence[str] | None = None,
                 steps: Sequence[int | None] | None = None) -> Risk:
        """The :class:`Risk` of ``poses`` (see :meth:`flags`); ``names``/``steps`` label the per-object rows."""
        t0 = time.perf_counter()
        f = self.flags(poses)
        n = len(self.fields)
        names = list(names) if names is not None else [str(i) for i in range(n)]
        steps = list(steps) if steps is not None else list(range(n))
        either = f.collision | f.overhang
        fail = either.any(axis=1)
        k = int(fail.sum())
        objs = [ObjectRisk(names[i], steps[i], float(f.collision[:, i].mean()), float(f.overhang[:, i].mean()),
                           float(either[:, i].mean())) for i in range(n)]
        return Risk(self.error.sigma_mm, self.error.yaw_sigma_deg, self.trials, self.seed,
                    float(f.collision.any(axis=1).mean()), float(f.overhang.any(axis=1).mean()),
                    k / self.trials, wilson_upper(k, self.trials), k, objs, (time.perf_counter() - t0) * 1000)


def plan_risk(plan: Plan, footprints: Mapping[str, Footprint] | Sequence[Footprint], tray: Tray,
              error: PlacementError, trials: int = DEFAULT_TRIALS, seed: int = 0,
              fields: Mapping[str, ShapeField] | None = None) -> Risk:
    """The :class:`Risk` of ``plan``'s placed objects on ``tray``; ``footprints`` by name or as a list;
    ``fields``: footprint fields by name where the caller has them already."""
    fps = footprints if isinstance(footprints, Mapping) else {fp.name: fp for fp in footprints}
    placed = plan.placed
    missing = sorted({p.name for p in placed if p.name not in fps})
    if missing:
        raise BadInput(f"no footprint for {', '.join(missing)}", "pass the DB the plan was made from")
    cache = dict(fields or {})
    for p in placed:
        if p.name not in cache:
            cache[p.name] = footprint_field(fps[p.name])
    model, poses = RiskModel.for_plan(plan, cache, TrayGrid.of(tray), error, trials, seed)
    return model.evaluate_plan(plan, poses)
