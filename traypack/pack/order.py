"""The orders of a plan: execution order (the robot's, lowest first by default) and the building orders the
default strategy constructs candidate layouts in."""

from __future__ import annotations

from collections.abc import Sequence

from traypack.footprint import Footprint

#: the execution orders (``PackSettings.order``)
ORDERS = ("height", "given", "area")


def execution_order(fps: Sequence[Footprint], order: str) -> list[int]:
    """Indices of ``fps`` in execution order: ``height`` (lowest first), ``given``, or ``area`` (largest first)."""
    idx = list(range(len(fps)))
    if order == "given":
        return idx
    if order == "height":
        return sorted(idx, key=lambda i: (fps[i].height_mm, fps[i].name, i))
    return sorted(idx, key=lambda i: (-fps[i].area_mm2, fps[i].name, i))


def construction_orders(fps: Sequence[Footprint], exec_order: list[int]) -> list[list[int]]:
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
