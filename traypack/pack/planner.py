"""The planner: order the objects, place them one by one with a strategy, measure the result.

Library entry point for robot code::

    from traypack.pack import plan_objects, Tray
    plan = plan_objects(footprints, Tray(370, 290))

Objects are executed lowest first (the paper), ties broken by name then input position, so a plan is a
deterministic function of its inputs.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.coarse import CoarseBound
from traypack.pack.feasibility import Feasible, FeasibilityEngine
from traypack.pack.freespace import largest_free_rect
from traypack.pack.hand import HSR, Hand
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import Kernel, rasterise, yaws
from traypack.pack.strategies import STRATEGIES, Choice, Compact, PackState, bottom_left, first_fit
from traypack.pack.tray import Tray
from traypack.plan import Placement, Plan

ORDERS = ("height", "given", "area")
DEFAULT_GAP_MM = 2.0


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


def execution_order(fps: Sequence[Footprint], order: str) -> list[int]:
    """Indices of ``fps`` in execution order: ``height`` (lowest first), ``given``, or ``area`` (largest first)."""
    idx = list(range(len(fps)))
    if order == "given":
        return idx
    if order == "height":
        return sorted(idx, key=lambda i: (fps[i].height_mm, fps[i].name, i))
    return sorted(idx, key=lambda i: (-fps[i].area_mm2, fps[i].name, i))


@dataclass
class ObjectKernels:
    """All kernels of one requested object (distinct yaws; near-duplicates from symmetry removed)."""

    footprint: Footprint
    kernels: list[Kernel] = field(default_factory=list)
    reason: str | None = None  # why it cannot be placed at all (hand)
    grasp_deg: float | None = None


def build_kernels(fp: Footprint, tray: Tray, settings: PackSettings, yaw_list: Sequence[float],
                  dedupe: bool = True) -> ObjectKernels:
    """Rasterise ``fp`` at every yaw of ``yaw_list``, dropping kernels identical to an earlier one."""
    fingers = None
    grasp = None
    too_big = _too_big(fp, tray, yaw_list)
    if too_big:
        return ObjectKernels(fp, [], too_big, None)
    if settings.hand is not None:
        grasp, fingers, reason = settings.hand.grasp(fp)
        if reason:
            return ObjectKernels(fp, [], reason, grasp)
    out = ObjectKernels(fp, [], None, grasp)
    res, gap = tray.mm_per_px, settings.gap_mm
    made: dict[float, Kernel] = {}

    def kern(y: float) -> Kernel:
        if y not in made:
            made[y] = rasterise(fp, y, res, gap, fingers_mm=fingers, pool=tray.fine_factor)
        return made[y]

    todo = list(yaw_list)
    if dedupe and len(todo) > 1:
        # symmetry probes: a shape that looks the same turned by 180, 90 or any angle needs fewer yaws
        k0 = kern(todo[0])
        if all(_same(k0, kern(todo[0] + a)) for a in (todo[1] - todo[0], 45.0, 90.0)):
            todo = todo[:1]
        elif _same(k0, kern(todo[0] + 90.0)):
            todo = [y for y in todo if y - todo[0] < 90.0 - 1e-9]
        elif _same(k0, kern(todo[0] + 180.0)):
            todo = [y for y in todo if y - todo[0] < 180.0 - 1e-9]
    seen: list[tuple[Kernel, int]] = []  # kept kernels with their hit cell counts
    for y in todo:
        k = kern(y)
        if dedupe:
            n = int(np.count_nonzero(k.hit))
            if any(_same(k, s, na=n, nb=ns) for s, ns in seen):
                continue
            seen.append((k, n))
        out.kernels.append(k)
    return out


def _too_big(fp: Footprint, tray: Tray, yaw_list: Sequence[float]) -> str | None:
    """A reason when ``fp`` is larger than the usable floor's bounding box at every yaw, else None."""
    from traypack.pack.raster import _extent_mm

    m = tray.margin_mm
    room = (tray.length_mm - 2 * m, tray.width_mm - 2 * m)
    best = None
    for y in yaw_list:
        e = _extent_mm(fp, y)
        size = e.max(axis=0) - e.min(axis=0)
        if size[0] <= room[0] + tray.mm_per_px and size[1] <= room[1] + tray.mm_per_px:
            return None
        best = size if best is None else best
    assert best is not None
    return (f"larger than the tray: {best[0]:.0f} x {best[1]:.0f} mm does not fit in "
            f"{room[0]:g} x {room[1]:g} mm at any of {len(yaw_list)} yaws")


def _same(a: Kernel, b: Kernel, tol: float = 0.03, na: int | None = None, nb: int | None = None) -> bool:
    """Kernels that differ in at most ``tol`` of their cells once their centroids are aligned (a disc at two
    yaws) offer the same positions to within a cell; only one of them is worth querying. Each kernel that
    is kept is still tested exactly."""
    (ha, wa), (hb, wb) = a.shape, b.shape
    if abs(ha - hb) > 2 or abs(wa - wb) > 2:
        return False
    # na, nb: the hit cell counts when the caller has them
    na = int(np.count_nonzero(a.hit)) if na is None else na
    nb = int(np.count_nonzero(b.hit)) if nb is None else nb
    if abs(na - nb) > tol * max(1, na):  # the symmetric difference is at least the difference in counts
        return False
    dr, dc = int(round(a.cy - b.cy)), int(round(a.cx - b.cx))
    h, w = max(ha, hb + dr) - min(0, dr), max(wa, wb + dc) - min(0, dc)
    oa_r, oa_c = -min(0, dr), -min(0, dc)
    ca = np.zeros((h, w), dtype=bool)
    cb = np.zeros((h, w), dtype=bool)
    ca[oa_r : oa_r + ha, oa_c : oa_c + wa] = a.hit
    cb[oa_r + dr : oa_r + dr + hb, oa_c + dc : oa_c + dc + wb] = b.hit
    diff = np.count_nonzero(ca ^ cb)
    return diff <= tol * max(1, na)


def pad_for(kernels: Sequence[Kernel]) -> int:
    """Cells the grid must be padded by so every kernel's hit zone may reach past the floor's edge."""
    pad = 1
    for k in kernels:
        kh, kw = k.shape
        c0, c1, r0, r1 = k.bbox
        pad = max(pad, c0, kw - c1, r0, kh - r1)
    return pad


def object_kernels(fps: Sequence[Footprint], tray: Tray, settings: PackSettings,
                   yaw_list: Sequence[float]) -> list[ObjectKernels]:
    """:func:`build_kernels` of every footprint on ``tray``'s grid, one entry per object (a footprint requested
    several times is rasterised once and its kernels shared)."""
    cache: dict[int, ObjectKernels] = {}
    for fp in fps:
        if id(fp) not in cache:
            cache[id(fp)] = build_kernels(fp, tray, settings, yaw_list)
    return [cache[id(fp)] for fp in fps]


def plan_objects(footprints: Sequence[Footprint], tray: Tray | None = None,
                 settings: PackSettings | None = None) -> Plan:
    """Plan ``footprints`` onto ``tray`` (default 370 x 290 mm at 1 mm/px) with ``settings``."""
    tray = tray or Tray()
    settings = settings or PackSettings()
    if not footprints:
        raise BadInput("no objects to plan", "name at least one object, or pass --objects-file")
    t0 = time.perf_counter()
    if settings.strategy == "fixed-slots":
        from traypack.pack.fixed_slots import plan_fixed_slots

        return plan_fixed_slots(footprints, tray, settings)
    order = execution_order(footprints, settings.order)
    yaw_list = [0.0] if settings.strategy == "first-fit" else yaws(settings.rotations)
    objs = object_kernels(footprints, tray, settings, yaw_list)
    t_raster = time.perf_counter()
    engine = FeasibilityEngine(tray, pad_for([k for o in objs for k in o.kernels]))
    rank = {i: r for r, i in enumerate(order)}
    pool = EnginePool(engine)
    if settings.strategy == "compact":
        builds = construction_orders(footprints, order, settings)
    else:
        builds = [order]
    best: tuple[tuple[float, ...], Layout] | None = None
    for build in builds:
        choose = {"first-fit": first_fit, "bottom-left": bottom_left, "compact": Compact()}[settings.strategy]
        layout = construct(objs, build, rank, pool if settings.strategy == "compact" else engine, choose)
        key = layout_key(engine, layout)
        if best is None or key < best[0]:
            best = (key, layout)
        if best[0][0] == 0:
            break  # every object placed: the next building orders are only a fallback (the optimiser tries them)
    assert best is not None
    layout = best[1]
    t_place = time.perf_counter()
    plan = layout_to_plan(footprints, tray, settings, objs, order, engine, layout, {})
    t_end = time.perf_counter()
    plan.timing_ms = {"rasterise": round((t_raster - t0) * 1e3, 2), "place": round((t_place - t_raster) * 1e3, 2),
                      "metrics": round((t_end - t_place) * 1e3, 2), "total": round((t_end - t0) * 1e3, 2),
                      "feasibility_queries": engine.queries + sum(e.queries for e in pool._crops.values())}
    return plan


def layout_to_plan(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings, objs: Sequence[ObjectKernels],
                   order: Sequence[int], engine: FeasibilityEngine, layout: Layout,
                   timing_ms: dict[str, Any], extra_settings: dict[str, Any] | None = None) -> Plan:
    """A :class:`Plan` from a layout (padded cells of ``engine``), executed in ``order``: placements with steps,
    reasons for the unplaced, metrics."""
    placements: list[Placement | None] = [None] * len(footprints)
    drawn: list[Placed] = []
    step = 0
    for i in order:
        o = objs[i]
        fp = o.footprint
        if o.reason:
            placements[i] = _unplaced(fp, o.reason)
            continue
        cell = layout[i]
        if cell is None:
            why = "no free position on the tray" + (f" at any of {len(o.kernels)} yaws" if len(o.kernels) > 1 else " at yaw 0")
            if settings.hand is not None:
                why += " (with the hand's finger clearance)"
            placements[i] = _unplaced(fp, why)
            continue
        k = cell.kernel
        drawn.append(cell)
        x, y = engine.pose_mm(k, cell.r0, cell.c0)
        placements[i] = Placement(
            name=fp.name, step=step, placed=True, reason=None, x_mm=round(x, 4), y_mm=round(y, 4),
            yaw_deg=round(k.yaw_deg % 360.0, 6), height_mm=fp.height_mm, mask_sha256=fp.mask_sha256(),
            extra={"grasp_deg": None if o.grasp_deg is None else round((o.grasp_deg + k.yaw_deg) % 180.0, 3)},
        )
        step += 1
    placed_grid = _placed_grid(engine, drawn)
    metrics = compute_metrics(tray, placed_grid, [fp for fp, p in zip(footprints, placements) if p and p.placed],
                              len(footprints))
    s = settings.to_json()
    if extra_settings:
        s.update(extra_settings)
    return Plan(tray=tray.to_json(), strategy=settings.strategy, order=settings.order,
                placements=[p for p in placements if p is not None], metrics=metrics, timing_ms=timing_ms, settings=s)


def construction_orders(fps: Sequence[Footprint], exec_order: list[int], settings: PackSettings) -> list[list[int]]:
    """Orders in which the default strategy builds candidate layouts: largest area first, then, as fallbacks
    when objects are left out, longest side first and the execution order itself. (On the YCB sets measured
    largest-first was the densest; building in execution order never won.)

    Building order is not execution order: the plan is always executed in ``exec_order``; the finger
    clearance is kept against the objects executed earlier whatever order the layout was built in.
    """
    area = sorted(exec_order, key=lambda i: (-fps[i].area_mm2, exec_order.index(i)))
    def longest(i: int) -> float:
        h, w = fps[i].shape_px
        return max(h, w) * fps[i].mm_per_px
    long_first = sorted(exec_order, key=lambda i: (-longest(i), exec_order.index(i)))
    out: list[list[int]] = []
    for o in (area, long_first, list(exec_order)):
        if o not in out:
            out.append(o)
    return out


class EnginePool:
    """Feasibility engines cropped toward x = 0 (widths rounded up to a multiple of ``step`` cells and then to a
    fast DFT size), sharing one
    tray: a layout that fills the tray from x = 0 only needs the columns up to its used length plus one object,
    and a narrower grid is a cheaper DFT. Each engine keeps its own kernel-spectrum cache."""

    def __init__(self, full: FeasibilityEngine, step: int = 8) -> None:
        self.full = full
        self.step = step
        self._crops: dict[int, FeasibilityEngine] = {}
        self.coarse = CoarseBound(full)

    def crop(self, cols: int) -> FeasibilityEngine:
        cols = int(np.ceil(cols / self.step) * self.step)
        cols = cv2.getOptimalDFTSize(cols)  # the engine's DFT is then exactly as wide as its grid
        if cols >= self.full.full_shape[1]:
            return self.full
        eng = self._crops.get(cols)
        if eng is None:
            eng = FeasibilityEngine(self.full.tray, self.full.pad, cols=cols)
            self._crops[cols] = eng
        return eng


@dataclass
class BuildState:
    """What :func:`construct` has built after a prefix of its building order (to resume from)."""

    prefix: tuple[int, ...]
    layout: Layout
    cores: np.ndarray
    used_hi: int
    placed: list[int]


def construct(objs: Sequence[ObjectKernels], build: Sequence[int], rank: dict[int, int],
              engine: FeasibilityEngine | EnginePool, choose: Any, resume: BuildState | None = None,
              states: list[BuildState] | None = None) -> Layout:
    """Place the objects in ``build`` order; ``rank[i]`` is object i's execution step.

    With an :class:`EnginePool` and the :class:`Compact` strategy each step first bounds every yaw's reach on
    the pool's coarse grid (:mod:`traypack.pack.coarse`; yaws that cannot be chosen are never asked exactly),
    then asks a crop of the tray just wide enough for the best bound (or the used length plus this object);
    the answer is kept only when it is provably the one the whole tray would give (every position outside the
    crop ends further right than the chosen one plus the strategy's tolerance), else the whole tray is asked.

    ``resume``: a state recorded by an earlier call whose ``prefix`` starts ``build``: the steps of that prefix are
    taken from it instead of being recomputed (the result is the same). ``states``: when given, the state after
    every step is appended to it (for later calls to resume from).

    Returns the layout (padded cells of the full tray's engine); None for the objects with no position.
    """
    pool = engine if isinstance(engine, EnginePool) else None
    full = pool.full if pool else engine
    assert isinstance(full, FeasibilityEngine)
    tray = full.tray
    base = full._padded(tray.occupied_grid())
    layout = Layout.empty(len(objs))
    cores = np.zeros(full.grid_shape, dtype=bool)
    used_hi = full.pad
    placed: list[int] = []
    start = 0
    if resume is not None:
        assert tuple(build[: len(resume.prefix)]) == resume.prefix, "resume from a prefix of this building order"
        layout, cores, used_hi, placed = resume.layout.copy(), resume.cores.copy(), resume.used_hi, list(resume.placed)
        start = len(resume.prefix)
    tol = getattr(choose, "tol_px", None)
    for step, i in enumerate(build):
        if step < start:
            continue
        if states is not None and step > start:
            states.append(BuildState(tuple(build[:step]), layout.copy(), cores.copy(), used_hi, list(placed)))
        o = objs[i]
        if o.reason or not o.kernels:
            continue
        later = [j for j in placed if rank[j] > rank[i]]
        earlier_g = later_f = None
        if later:
            earlier_g = base.copy()
            later_f = np.zeros(full.grid_shape, dtype=bool)
            for j in placed:
                v = layout.placement(j)
                if rank[j] < rank[i]:
                    earlier_g[v.window] |= v.kernel.core
                elif v.kernel.fingers is not None:
                    later_f[v.window] |= v.kernel.fingers
        choice: Choice | None = None
        bounds = None
        if pool is not None and tol is not None:
            pool.coarse.set_state(base | cores, earlier=earlier_g, later_fingers=later_f)
            bounds = [pool.coarse.reach(k) for k in o.kernels]
            if all(b is None for b in bounds):
                continue  # fits nowhere for sure
        engines = [full]
        overhang = max(k.shape[1] - k.bbox[1] for k in o.kernels)
        if pool is not None and tol is not None and bounds is not None:
            width = min(k.bbox[1] - k.bbox[0] for k in o.kernels)
            need = used_hi + width
            # the coarse bound of the best yaw is a few cells (the coarse factor, twice) below its exact reach
            reach = max(min(b for b in bounds if b is not None), used_hi) + 2 * pool.coarse.f + 2
            eng = pool.crop(min(need, reach) + tol + overhang + 1)
            if eng is not full:
                engines = [eng, full]
        for eng in engines:
            eng.set_state(base | cores, earlier=earlier_g, later_fingers=later_f)
            if bounds is None:
                feas = [eng.feasible(k) for k in o.kernels]
            else:
                feas = _pruned_queries(eng, o.kernels, bounds, used_hi, tol)
            choice = choose(eng, feas, PackState(used_hi=used_hi))
            if eng is full:
                break
            if choice is not None:
                new_len = max(used_hi, choice.c0 + choice.kernel.bbox[1])
                if new_len + tol <= eng.cols - overhang:
                    break  # provably the whole tray's answer
        if choice is None:
            continue
        k, r0, c0 = choice.kernel, choice.r0, choice.c0
        kh, kw = k.shape
        cores[r0 : r0 + kh, c0 : c0 + kw] |= k.core
        used_hi = max(used_hi, c0 + k.bbox[1])
        layout[i] = Placed(k, r0, c0)
        placed.append(i)
    return layout


def _pruned_queries(eng: FeasibilityEngine, kernels: Sequence[Kernel], bounds: Sequence[int | None], used_hi: int,
                    tol: int) -> list[Feasible]:
    """Exact answers for the kernels that can matter to a strategy taking the smallest used length within
    ``tol`` cells (:class:`Compact`): kernels are asked in order of their coarse lower bound
    (:mod:`traypack.pack.coarse`) until the next bound exceeds the best exact used length plus ``tol``; the
    rest could not be chosen. Returned in the kernels' own order, so ties are broken as without pruning."""
    order = sorted((max(b, used_hi), j) for j, b in enumerate(bounds) if b is not None)
    got: dict[int, Feasible] = {}
    best: int | None = None
    for lb, j in order:
        if best is not None and lb > best + tol:
            break
        f = eng.feasible(kernels[j])
        got[j] = f
        if f.ok.size and f.ok.any():
            cols = np.flatnonzero(f.ok.any(axis=0))
            m = max(int(cols[0]) + f.c_off + f.kernel.bbox[1], used_hi)
            best = m if best is None else min(best, m)
    return [got[j] for j in sorted(got)]


def layout_key(engine: FeasibilityEngine, layout: Layout) -> tuple[float, ...]:
    """The search's objective (smaller is better): objects left out, then used length (padded column)."""
    return (float(layout.missing()), float(layout.right(engine.pad)))


def _unplaced(fp: Footprint, reason: str) -> Placement:
    return Placement(name=fp.name, step=None, placed=False, reason=reason, x_mm=None, y_mm=None, yaw_deg=None,
                     height_mm=fp.height_mm, mask_sha256=fp.mask_sha256())


def _placed_grid(engine: FeasibilityEngine, drawn: Sequence[Placed]) -> np.ndarray:
    """Bool tray grid (rows, cols) of the placed objects' cores (without pre-occupied cells)."""
    g = np.zeros(engine.grid_shape, dtype=bool)
    for v in drawn:
        g[v.window] |= v.kernel.core
    p = engine.pad
    rows, cols = engine.tray.shape
    return g[p : p + rows, p : p + cols]


def compute_metrics(tray: Tray, placed_grid: np.ndarray, placed: Sequence[Footprint], requested: int,
                    free_override: np.ndarray | None = None) -> dict[str, Any]:
    """Plan metrics (see README "Metrics"): counts, fill ratio, used length, largest free rectangle.

    ``placed_grid``: bool (rows, cols) cells of the placed footprints. ``free_override``: bool grid of the
    space still usable when it is not simply "usable floor minus occupied" (fixed slots).
    """
    res = tray.mm_per_px
    cols_used = np.nonzero(placed_grid.any(axis=0))[0]
    used_len = float((cols_used.max() + 1) * res) if cols_used.size else 0.0
    free = free_override if free_override is not None else tray.usable() & ~placed_grid & ~tray.occupied_grid()
    r0, c0, nr, nc = largest_free_rect(free)
    area_rect = nr * nc * res * res
    return {
        "placed": len(placed), "requested": requested,
        "fill_ratio": round(sum(fp.area_mm2 for fp in placed) / tray.area_mm2, 6),
        "used_length_mm": round(used_len, 3),
        "largest_free_rect_mm": [round(nc * res, 3), round(nr * res, 3)],
        "largest_free_rect_origin_mm": [round(c0 * res, 3), round(tray.width_mm - (r0 + nr) * res, 3)],
        "remaining_usable_ratio": round(area_rect / tray.area_mm2, 6),
    }
