"""The planner: order the objects, place them one by one with a strategy, measure the result.

Library entry point for robot code::

    from traypack.pack import plan_objects, Tray
    plan = plan_objects(footprints, Tray(370, 290))

Objects are executed lowest first (the paper), ties broken by name then input position, so a plan is a
deterministic function of its inputs. The pieces: :mod:`traypack.pack.settings` (what to plan with),
:mod:`traypack.pack.order` (execution and building orders), :mod:`traypack.pack.kernels` (each object rasterised
at every yaw), :mod:`traypack.pack.construct` (placing the objects one by one), :mod:`traypack.pack.metrics`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.construct import EnginePool, construct
from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.fixed_slots import plan_fixed_slots
from traypack.pack.kernels import ObjectKernels, object_kernels, pad_for
from traypack.pack.layout import Layout, Placed
from traypack.pack.metrics import compute_metrics
from traypack.pack.order import construction_orders, execution_order
from traypack.pack.raster import yaws
from traypack.pack.settings import PackSettings
from traypack.pack.strategies import Compact, bottom_left, first_fit
from traypack.pack.tray import Tray
from traypack.plan import Placement, Plan


def plan_objects(footprints: Sequence[Footprint], tray: Tray | None = None,
                 settings: PackSettings | None = None) -> Plan:
    """Plan ``footprints`` onto ``tray`` (default 370 x 290 mm at 1 mm/px) with ``settings``."""
    tray = tray or Tray()
    settings = settings or PackSettings()
    if not footprints:
        raise BadInput("no objects to plan", "name at least one object, or pass --objects-file")
    t0 = time.perf_counter()
    if settings.strategy == "fixed-slots":
        return plan_fixed_slots(footprints, tray, settings)
    order = execution_order(footprints, settings.order)
    yaw_list = [0.0] if settings.strategy == "first-fit" else yaws(settings.rotations)
    objs = object_kernels(footprints, tray, settings, yaw_list)
    t_raster = time.perf_counter()
    engine = FeasibilityEngine(tray, pad_for([k for o in objs for k in o.kernels]))
    rank = {i: r for r, i in enumerate(order)}
    pool = EnginePool(engine)
    if settings.strategy == "compact":
        builds = construction_orders(footprints, order)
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
                      "feasibility_queries": sum(e.queries for e in pool.engines())}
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
