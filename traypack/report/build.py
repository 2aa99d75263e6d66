"""Assemble a report folder: pictures (PNG), machine-readable JSON and one self-contained HTML page.

:class:`Report` collects sections in memory; :meth:`Report.write` creates the folder and writes every file
atomically (report.html last), so a run that fails on bad input earlier writes nothing. Files:

- ``report.html``: the page (images embedded; opens offline).
- ``plan_<label>.png`` per plan; ``compare.png`` (experiment I); ``figure6.png`` (experiment II);
  ``replan.png`` (feedback); ``localize_overlay.png``.
- ``report.json``: every table of the page (schemas traypack.compare/1, traypack.actual/1,
  traypack.robustness/1, traypack.replan/1), ``actual.json`` / ``robustness_<label>.json`` / ``replan.json``
  alone as well.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from traypack.footprint import Footprint
from traypack.outputs import Outputs
from traypack.plan import Plan, dumps_plan
from traypack.render import render_plan
from traypack.report import html as H
from traypack.report.actual import ActualResult, figure6
from traypack.report.compare import Comparison, side_by_side
from traypack.report.feedback import Replan
from traypack.report.robustness import Robustness


def _png(rgb: np.ndarray) -> bytes:
    a = np.asarray(rgb)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(a, cv2.COLOR_RGB2BGR) if a.ndim == 3 else a,
                           [cv2.IMWRITE_PNG_COMPRESSION, 6])
    assert ok
    return buf.tobytes()


def safe_label(label: str) -> str:
    """A file-name-safe form of a label (letters, digits, '-', '_')."""
    return re.sub(r"[^A-Za-z0-9_-]+", "_", label).strip("_") or "plan"


class Report:
    """A report being built: ``files`` (name -> bytes), ``data`` (JSON-ready), and the HTML page."""

    def __init__(self, title: str, footprints: Mapping[str, Footprint] | None = None, subtitle: str = "") -> None:
        self.page = H.Page(title, subtitle)
        self.footprints: dict[str, Footprint] = dict(footprints or {})
        self.files: dict[str, bytes] = {}
        self.data: dict[str, Any] = {"schema": "traypack.report/1", "plans": {}}

    # -- sections ---------------------------------------------------------------------------------------------
    def add_plan(self, label: str, plan: Plan, heading: str | None = None) -> None:
        """A plan's picture, metrics, timing and placements."""
        pic = render_plan(plan, self.footprints)
        fname = f"plan_{safe_label(label)}.png"
        self.files[fname] = _png(pic)
        self.page.add(heading or f"Plan: {label}", H.plan_section(plan, pic))
        self.data["plans"][label] = {"strategy": plan.strategy, "metrics": plan.metrics, "timing_ms": plan.timing_ms,
                                     "unplaced": [{"name": p.name, "reason": p.reason} for p in plan.unplaced],
                                     "picture": fname}

    def add_comparison(self, comp: Comparison) -> None:
        """Experiment I: the table and the plans side by side."""
        pic = side_by_side(comp, self.footprints)
        self.files["compare.png"] = _png(pic)
        self.data["compare"] = comp.to_json()
        self.page.add("Experiment I: default strategy against the paper's methods", H.compare_section(comp.table(), pic))

    def add_actual(self, plan: Plan, res: ActualResult, heading: str = "Experiment II: planned against actual placement",
                   label: str | None = None) -> None:
        """Experiment II of one set: its table and figure 6 (files ``figure6[_label].png``,
        ``actual[_label].json``; several sets are summarised by :meth:`add_table1`)."""
        pic = figure6(plan, res, self.footprints)
        suffix = f"_{safe_label(label)}" if label else ""
        self.files[f"figure6{suffix}.png"] = _png(pic)
        j = res.to_json()
        self.files[f"actual{suffix}.json"] = (json.dumps(j, indent=2) + "\n").encode()
        if label:
            self.data.setdefault("actual_sets", {})[label] = j
        else:
            self.data["actual"] = j
        self.page.add(heading, H.actual_section(j, pic))

    def add_table1(self, sets: list[tuple[str, ActualResult]]) -> None:
        """The paper's table 1: average Euclidean shift per set (cm), with matched / not found / extra counts."""
        rows = [(label, "" if r.average_distance_cm is None else f"{r.average_distance_cm:.2f}", len(r.matched),
                 len(r.missing), len(r.extra)) for label, r in sets]
        self.data["table1"] = [{"set": label, "average_distance_cm": r.average_distance_cm, "matched": len(r.matched),
                                "not_found": len(r.missing), "extra": len(r.extra)} for label, r in sets]
        self.page.add("Experiment II: table 1 (shift between planned and actual placement per set)",
                      H.table(("set", "average distance cm", "matched", "not found", "extra"), rows))

    def add_robustness(self, label: str, rob: Robustness) -> None:
        """Monte-Carlo robustness of one plan (and the safe-gap search when it was run)."""
        j = rob.to_json()
        self.files[f"robustness_{safe_label(label)}.json"] = (json.dumps(j, indent=2) + "\n").encode()
        self.data.setdefault("robustness", {})[label] = j
        self.page.add(f"Robustness to placement error: {label}", H.robustness_section(j))

    def add_replan(self, rp: Replan) -> None:
        """Feedback: the re-plan around the observed tray."""
        pic = render_plan(rp.plan, self.footprints, title=f"re-planned: {rp.plan.metrics.get('placed')}/"
                          f"{rp.plan.metrics.get('requested')} placed ({len(rp.on_tray)} on the tray, {len(rp.kept)} kept, "
                          f"{rp.plan.metrics.get('replanned', 0)} re-planned)")
        self.files["replan.png"] = _png(pic)
        self.files["replan.json"] = (json.dumps(rp.to_json(), indent=2) + "\n").encode()
        self.files["plan_replanned.json"] = dumps_plan(rp.plan).encode()
        self.data["replan"] = rp.to_json()
        self.page.add("Feedback: re-plan around the observed tray", H.replan_section(rp.to_json(), pic)
                      + H.plan_section(rp.plan, None))

    def add_poses(self, poses: Mapping[str, Any], overlay_rgb: np.ndarray | None = None) -> None:
        """Localisation (poses.json content) and its overlay picture."""
        if overlay_rgb is not None:
            self.files["localize_overlay.png"] = _png(overlay_rgb)
        self.data["poses"] = {"frame_id": poses.get("frame_id"), "localization": poses.get("localization"),
                              "objects": len(poses.get("objects", []))}
        self.page.add("Robot poses (localize)", H.poses_section(poses, overlay_rgb))

    def add_html(self, title: str, fragment: str) -> None:
        """A free section (trusted HTML fragment)."""
        self.page.add(title, fragment)

    # -- output -------------------------------------------------------------------------------------------------
    def html(self) -> str:
        return self.page.render()

    def folder_files(self) -> dict[str, bytes]:
        """Every file of the report folder by name (pictures, report.json, report.html last)."""
        files = dict(self.files)
        files["report.json"] = (json.dumps(self.data, indent=2, default=_json_default) + "\n").encode()
        files["report.html"] = self.html().encode("utf-8")
        return files

    def add_to(self, outputs: Outputs, out: Path, option: str = "--out") -> None:
        """Add the report folder ``out`` (created if needed, its parent must exist) to a command's outputs."""
        outputs.add_folder(Path(out), self.folder_files(), option)

    def write(self, out: Path) -> list[Path]:
        """Create ``out`` (its parent must exist) and write every file, all or none. Returns the paths."""
        outputs = Outputs()
        self.add_to(outputs, out)
        return outputs.commit()


def _json_default(o: Any) -> Any:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
