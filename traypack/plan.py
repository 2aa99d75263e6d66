"""The Plan: where each object goes on the tray, in which order, and how good the result is.

This is a contract (the robot, ``localize``, ``report`` and outside checkers read it). plan.json holds::

    {"schema": "traypack.plan/1",
     "tray": {"length_mm", "width_mm", "mm_per_px", "margin_mm", ...},
     "strategy", "order", "settings": {...},
     "placements": [{"name", "step", "placed", "reason", "x_mm", "y_mm", "yaw_deg", "height_mm",
                     "mask_sha256", ...}],
     "metrics": {"placed", "requested", "fill_ratio", "used_length_mm", "largest_free_rect_mm",
                 "remaining_usable_ratio", ...},
     "timing_ms": {...}}

(x_mm, y_mm, yaw_deg) is the pose of the footprint's mask centroid in the tray frame exactly as
../shared/DESIGN.md defines it (mm, degrees counter-clockwise from +x). ``step`` is the execution order
(0 first); unplaced objects have ``placed: false``, a ``reason`` and null pose.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

from traypack.errors import BadInput
from traypack.inputs.documents import read_json
from traypack.inputs.plan_schema import check_plan_document
from traypack.outputs import write_atomic

__all__ = ["SCHEMA", "Placement", "Plan", "check_plan_masks", "dumps_plan", "read_json_file", "read_plan", "write_atomic",
           "write_plan"]

if TYPE_CHECKING:
    from traypack.footprint import Footprint

SCHEMA = "traypack.plan/1"


@dataclass
class Placement:
    """One requested object and where it goes (tray frame, mm and degrees)."""

    name: str
    step: int | None
    placed: bool
    reason: str | None
    x_mm: float | None
    y_mm: float | None
    yaw_deg: float | None
    height_mm: float
    mask_sha256: str
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        extra = d.pop("extra")
        d.update(extra)
        return d

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Placement:
        known = {"name", "step", "placed", "reason", "x_mm", "y_mm", "yaw_deg", "height_mm", "mask_sha256"}
        missing = sorted(k for k in known if k not in d)
        if missing:
            raise BadInput(f"plan placement is missing {', '.join(missing)}", "write plans with `traypack pack`")
        return cls(**{k: d[k] for k in known}, extra={k: v for k, v in d.items() if k not in known})


@dataclass
class Plan:
    """A whole plan; see the module docstring for the JSON layout."""

    tray: dict[str, Any]
    strategy: str
    order: str
    placements: list[Placement]
    metrics: dict[str, Any]
    timing_ms: dict[str, float] = field(default_factory=dict)
    settings: dict[str, Any] = field(default_factory=dict)
    schema: str = SCHEMA

    @property
    def placed(self) -> list[Placement]:
        """Placed objects in execution order."""
        return sorted((p for p in self.placements if p.placed), key=lambda p: p.step if p.step is not None else 0)

    @property
    def unplaced(self) -> list[Placement]:
        return [p for p in self.placements if not p.placed]

    def to_json(self) -> dict[str, Any]:
        return {
            "schema": self.schema, "tray": self.tray, "strategy": self.strategy, "order": self.order,
            "settings": self.settings, "placements": [p.to_json() for p in self.placements],
            "metrics": self.metrics, "timing_ms": self.timing_ms,
        }

    @classmethod
    def from_json(cls, d: Any, source: str = "plan") -> Plan:
        """The plan in the parsed document ``d``, schema-checked (:mod:`traypack.inputs.plan_schema`)."""
        check_plan_document(d, source)
        return cls(
            tray=d["tray"], strategy=d.get("strategy", ""), order=d.get("order", ""),
            placements=[Placement.from_json(p) for p in d["placements"]], metrics=d["metrics"],
            timing_ms=d.get("timing_ms", {}), settings=d.get("settings", {}), schema=d["schema"],
        )


def dumps_plan(plan: Plan) -> str:
    """The plan as pretty, stable JSON text (keys in a fixed order, floats as computed); a non-finite number in
    the plan is BadInput (JSON has no NaN or infinity)."""
    try:
        return json.dumps(plan.to_json(), indent=2, allow_nan=False) + "\n"
    except ValueError as exc:
        raise BadInput(f"the plan holds a non-finite number ({exc})", "check the inputs it was made from") from exc


def write_plan(plan: Plan, path: str | os.PathLike[str]) -> None:
    """Write plan.json atomically."""
    write_atomic(path, dumps_plan(plan))


def read_json_file(path: str | os.PathLike[str], what: str, missing_fix: str, invalid_fix: str) -> Any:
    """The parsed JSON document at ``path``; a missing file or one that is not UTF-8 JSON is bad input, with
    ``what`` naming the file ("plan", "poses") and the two fixes to suggest."""
    return read_json(path, what, missing_fix, invalid_fix)


def read_plan(path: str | os.PathLike[str]) -> Plan:
    """Read plan.json; a missing, malformed or schema-breaking file is bad input."""
    d = read_json_file(path, "plan", "write one with `traypack pack ... --out plan.json`",
                       "pass a plan.json written by `traypack pack`")
    return Plan.from_json(d, str(path))


def check_plan_masks(plan: Plan, footprints: Mapping[str, Footprint], what: str = "the plan",
                     fix: str = "pass the --db the plan was made from") -> None:
    """Refuse a plan made with other masks: a placement whose ``mask_sha256`` differs from that of the footprint of
    the same name in ``footprints`` (name -> footprint, e.g. from the DB) raises :class:`BadInput` (``fix`` says
    what to do)."""
    for p in plan.placements:
        fp = footprints.get(p.name)
        if fp is not None and p.mask_sha256 and fp.mask_sha256() != p.mask_sha256:
            raise BadInput(f"{what}: the DB's mask of {p.name} is not the one the plan was made with (sha256 differs)", fix)
