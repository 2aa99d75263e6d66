"""The search's start: the best layout of every constructive building order, so the optimiser is never worse
than the constructive planner (:func:`traypack.pack.planner.plan_objects` stops at the first building order that
places every object)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from traypack.footprint import Footprint
from traypack.pack.construct import EnginePool, construct
from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.kernels import ObjectKernels, object_kernels, pad_for
from traypack.pack.layout import Layout
from traypack.pack.order import construction_orders, execution_order
from traypack.pack.planner import layout_key
from traypack.pack.raster import yaws
from traypack.pack.settings import PackSettings
from traypack.pack.strategies import Compact
from traypack.pack.tray import Tray


@dataclass
class Start:
    """The constructive start on one tray grid."""

    objs: list[ObjectKernels]  #: every object's kernels
    order: list[int]  #: execution order (object indices)
    rank: dict[int, int]  #: object index -> execution step
    pool: EnginePool  #: the engines the start was built with (padded by ``pad``)
    pad: int  #: the grid padding the kernels need
    build: list[int]  #: the building order of the start
    layout: Layout  #: its layout (padded cells of ``pool.full``)
    used_length_mm: float  #: its used length


def constructive_start(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings) -> Start:
    """The best layout (by :func:`traypack.pack.planner.layout_key`) of every building order of the default
    strategy, with every yaw of ``settings.rotations``."""
    order = execution_order(footprints, settings.order)
    objs = object_kernels(footprints, tray, settings, yaws(settings.rotations))
    pad = pad_for([k for o in objs for k in o.kernels])
    rank = {i: r for r, i in enumerate(order)}
    engine = FeasibilityEngine(tray, pad)
    pool = EnginePool(engine)
    best: tuple[tuple[float, ...], Layout, list[int]] | None = None
    for build in construction_orders(footprints, order):
        lay = construct(objs, build, rank, pool, Compact())
        key = layout_key(engine, lay)
        if best is None or key < best[0]:
            best = (key, lay, list(build))
    assert best is not None
    key, layout, build = best
    return Start(objs, order, rank, pool, pad, build, layout, float(max(key[1] - pad, 0)) * tray.mm_per_px)
