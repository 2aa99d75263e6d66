"""Experiment I (the paper's figure 5) for any object list: the default strategy against the paper's baselines.

The same footprints are planned with the default strategy (``compact``), the paper's method as described
(``first-fit``) and the fixed-point deposition (``fixed-slots``), and each plan is summarised in one table
row: objects stored (placed of requested), collisions and falls (fixed-slots reports them; the packing
strategies never place an object onto another or over the edge: what does not fit stays unplaced, with its
reason), remaining usable space (``remaining_usable_ratio`` of the plan's metrics: the largest free
axis-aligned rectangle over the tray area; for fixed-slots the free slots only), used length and fill ratio.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from traypack.footprint import Footprint
from traypack.pack import PackSettings, Tray, plan_objects
from traypack.plan import Plan
from traypack.render import render_plan

METHODS = (("default (compact)", "compact"), ("paper: first-fit", "first-fit"), ("paper: fixed-slots", "fixed-slots"))


@dataclass
class Comparison:
    """Plans of one object list by several methods, keyed by method label (insertion order kept)."""

    plans: dict[str, Plan] = field(default_factory=dict)

    def table(self) -> list[dict[str, Any]]:
        """Experiment I rows, one per method (see the module docstring)."""
        return [table_row(label, p) for label, p in self.plans.items()]

    def to_json(self) -> dict[str, Any]:
        return {"schema": "traypack.compare/1", "rows": self.table()}


def table_row(label: str, plan: Plan) -> dict[str, Any]:
    """One experiment I row for ``plan``."""
    m = plan.metrics
    return {
        "method": label, "strategy": plan.strategy,
        "stored": int(m.get("placed", 0)), "requested": int(m.get("requested", 0)),
        "collisions": int(m.get("collisions", 0)), "falls": int(m.get("falls", 0)),
        "unplaced_other": int(m.get("requested", 0)) - int(m.get("placed", 0)) - int(m.get("collisions", 0))
        - int(m.get("falls", 0)),
        "remaining_usable_ratio": float(m.get("remaining_usable_ratio", 0.0)),
        "largest_free_rect_mm": m.get("largest_free_rect_mm"),
        "used_length_mm": float(m.get("used_length_mm", 0.0)),
        "fill_ratio": float(m.get("fill_ratio", 0.0)),
        "time_ms": float(plan.timing_ms.get("total", 0.0)),
    }


def compare(footprints: Sequence[Footprint], tray: Tray | None = None, settings: PackSettings | None = None,
            methods: Sequence[tuple[str, str]] = METHODS) -> Comparison:
    """Plan ``footprints`` with each method ((label, strategy) pairs); other settings from ``settings``."""
    tray = tray or Tray()
    base = settings or PackSettings()
    out = Comparison()
    for label, strategy in methods:
        s = PackSettings(strategy=strategy, order=base.order, gap_mm=base.gap_mm, rotations=base.rotations, hand=base.hand)
        out.plans[label] = plan_objects(footprints, tray, s)
    return out


def side_by_side(comp: Comparison, footprints: Mapping[str, Footprint], px_per_mm: float = 1.6) -> np.ndarray:
    """The plans' pictures next to each other: RGB uint8 (H, W, 3), titled with the method."""
    imgs = [render_plan(p, footprints, px_per_mm, title=f"{label}: {p.metrics.get('placed')}/{p.metrics.get('requested')} stored")
            for label, p in comp.plans.items()]
    h = max(i.shape[0] for i in imgs)
    padded = [np.pad(i, ((0, h - i.shape[0]), (0, 8), (0, 0)), constant_values=255) for i in imgs]
    out = np.concatenate(padded, axis=1)
    return np.ascontiguousarray(out[:, :-8]) if out.shape[1] > 8 else out


def table_text(rows: Sequence[Mapping[str, Any]]) -> str:
    """The experiment I table as fixed-width text (for the terminal)."""
    head = f"{'method':<22} {'stored':>7} {'collisions':>10} {'falls':>5} {'remaining usable':>16} {'used length':>11} {'fill':>5}"
    lines = [head]
    for r in rows:
        lines.append(f"{r['method']:<22} {r['stored']:>3}/{r['requested']:<3} {r['collisions']:>10} {r['falls']:>5} "
                     f"{100 * r['remaining_usable_ratio']:>15.1f}% {r['used_length_mm']:>9.0f}mm {100 * r['fill_ratio']:>4.0f}%")
    return "\n".join(lines)
