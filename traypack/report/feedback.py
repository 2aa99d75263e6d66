"""Feedback (the paper's future work): observe the tray as it is, and re-plan what is not placed yet.

Input: a plan, the footprints, and an observation of the tray - a photo with the marker (rectified and
segmented as in :mod:`traypack.report.actual`) or a top-view mask of the tray floor (white = something
stands there, far edge at the top). Then:

1. Blobs of the observation are matched to the plan's placed objects (optimal assignment, as in experiment
   II). A matched object is *on the tray*: it stays where it is, at its observed position. Unmatched blobs are
   *extra* (unknown things): they stay occupied too.
2. The occupied grid (tray resolution of the plan, a cell is occupied when any observed pixel in it is,
   grown by ``observed_margin_mm``) becomes ``Tray(occupied=...)``.
3. Every object not on the tray is checked at its planned pose, in execution order, against the observed
   objects and the objects kept before it: footprint off the usable floor, overlap with an observed object
   (grown by the margin), closer than the planner's gap to one (one cell of raster tolerance, as
   :func:`traypack.pack.validate.check_plan` allows), or the hand's finger zone at release hitting something. A still-feasible
   placement is *kept* unchanged; the others are *no longer feasible*, with the reason, and are re-planned
   (with the plan's strategy, order, gap, rotations and hand) around everything observed and kept, together
   with the objects the original plan could not place.
4. The new plan (schema traypack.plan/1) executes the kept objects first (original order), then the re-planned
   ones (planner order), so every finger zone is checked against what already stands on the tray. Each
   placement carries ``status``: ``on-tray`` (observed; its pose is the observed centroid with the planned
   yaw), ``kept``, ``replanned`` (with ``was`` and ``why``) or ``unplaced``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.tray import Tray
from traypack.pack.validate import footprint_cells
from traypack.plan import Placement, Plan
from traypack.report.actual import (
    MatchSettings,
    Segmentation,
    match,
    rectify,
    segment_tray,
    split_merged,
    tray_pose_from_photo,
)
from traypack.report.robustness import settings_from_plan, tray_from_plan


@dataclass
class Infeasible:
    """A planned position that is no longer feasible: object name, planned pose (mm, deg) and why."""

    name: str
    step: int | None
    planned: tuple[float, float, float]
    reasons: list[str]

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "step": self.step, "planned": {"x_mm": self.planned[0], "y_mm": self.planned[1],
                                                                  "yaw_deg": self.planned[2]},
                "reasons": self.reasons}


@dataclass
class Replan:
    """Result of :func:`replan`.

    Attributes:
        plan: the new plan (see the module docstring for ``status``).
        on_tray: names of the plan's objects found on the tray, with their observed centroid (mm).
        kept: names whose planned placement is still feasible (unchanged).
        infeasible: planned positions no longer feasible, with reasons.
        extra: observed blobs that match no planned object (centroid mm, area mm²).
        occupied: (rows, cols) bool, the observed occupancy at the plan's tray resolution.
    """

    plan: Plan
    on_tray: dict[str, tuple[float, float]]
    kept: list[str]
    infeasible: list[Infeasible]
    extra: list[dict[str, Any]]
    occupied: np.ndarray
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        return {"schema": "traypack.replan/1",
                "on_tray": {k: [round(v[0], 2), round(v[1], 2)] for k, v in self.on_tray.items()},
                "kept": self.kept, "no_longer_feasible": [i.to_json() for i in self.infeasible],
                "replanned": [p.name for p in self.plan.placements if p.extra.get("status") == "replanned"],
                "unplaced": [{"name": p.name, "reason": p.reason} for p in self.plan.unplaced],
                "extra": self.extra, "notes": self.notes, "metrics": self.plan.metrics}


def occupancy(seg: Segmentation, tray: Tray, margin_mm: float = 1.0) -> np.ndarray:
    """(rows, cols) bool tray grid: a cell is occupied when any observed object pixel of ``seg`` lies in it,
    grown by ``margin_mm`` (disc)."""
    rows, cols = tray.shape
    m = seg.mask
    f = tray.mm_per_px / seg.res_mm
    if abs(f - round(f)) < 1e-6 and round(f) >= 1 and m.shape == (rows * round(f), cols * round(f)):
        k = int(round(f))
        occ = m.reshape(rows, k, cols, k).any(axis=(1, 3))
    else:
        occ = cv2.resize(m.astype(np.float32), (cols, rows), interpolation=cv2.INTER_AREA) > 1e-6
    r = int(np.ceil(margin_mm / tray.mm_per_px - 1e-9))
    if r > 0:
        occ = cv2.dilate(occ.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))).astype(bool)
    return occ


def _label_grid(seg: Segmentation, tray: Tray) -> np.ndarray:
    """Blob labels resampled (nearest) to the tray grid, for naming what a footprint hits."""
    rows, cols = tray.shape
    return cv2.resize(seg.labels.astype(np.int32).astype(np.float32), (cols, rows),
                      interpolation=cv2.INTER_NEAREST).astype(np.int32)


def finger_cells(fp: Footprint, hand: Any, x_mm: float, y_mm: float, yaw_deg: float, tray: Tray) -> np.ndarray:
    """(rows, cols) bool: tray cells under the hand's two finger zones at release (cell centres inside)."""
    rows, cols = tray.shape
    out = np.zeros((rows, cols), np.uint8)
    if hand is None:
        return out.astype(bool)
    _, polys, _ = hand.grasp(fp)
    if polys is None:
        return out.astype(bool)
    a = np.deg2rad(yaw_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    for poly in polys:
        q = poly @ R.T + np.array([x_mm, y_mm])
        col, row = tray.mm_to_grid(q[:, 0], q[:, 1])
        pts = np.stack([np.asarray(col) - 0.5, np.asarray(row) - 0.5], 1)
        cv2.fillPoly(out, [np.round(pts * 16).astype(np.int32)], 1, lineType=cv2.LINE_8, shift=4)
    return out.astype(bool)


def _dilate(m: np.ndarray, r: int) -> np.ndarray:
    if r <= 0:
        return m
    return cv2.dilate(m.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))).astype(bool)


def without_markers(seg: Segmentation, tray: Tray) -> Segmentation:
    """``seg`` without what it saw on the tray's keep-outs: the tray's own markers, which a photo shows as black and
    white squares on the floor, are not objects. Only the keep-out pixels are cleared: an object standing against a
    marker keeps the rest of its blob (the keep-out is no floor to plan on anyway); a blob left with nothing is
    dropped, the others' area, centroid and box are measured again."""
    if not tray.keepouts or not seg.blobs:
        return seg
    from traypack.keepout import keepout_cells

    on = keepout_cells(tray.keepouts, seg.labels.shape, seg.res_mm, seg.width_mm)
    labels = np.where(on, 0, seg.labels)
    keep = []
    for b in seg.blobs:
        rr, cc = np.nonzero(labels == b.index)
        if rr.size == 0:
            continue
        r, w = seg.res_mm, seg.width_mm
        keep.append(replace(b, centroid_mm=(float((cc.mean() + 0.5) * r), float(w - (rr.mean() + 0.5) * r)),
                            area_mm2=float(rr.size * r * r),
                            bbox_mm=(float(cc.min() * r), float(w - (rr.max() + 1) * r), float((cc.max() + 1) * r),
                                     float(w - rr.min() * r))))
    return replace(seg, labels=labels.astype(seg.labels.dtype), blobs=keep)


def observe_photo(plan: Plan, image: np.ndarray, intr: Any, calib: Any, res_mm: float = 0.5,
                  name: str = "photo") -> Segmentation:
    """The tray as it is in a photo, for :func:`replan`: the plan must be for the calibrated tray; the tray's
    markers give ``T_camera_tray`` (:func:`traypack.report.actual.tray_pose_from_photo`, whose refusals apply),
    the floor is rectified at ``res_mm`` mm per pixel and segmented.

    ``image``: (H, W) or (H, W, 3) BGR uint8; ``intr``: :class:`traypack.frames.intrinsics.CameraIntrinsics`;
    ``calib``: :class:`traypack.frames.calibration.TrayCalibration`. Bad input raises :class:`BadInput`.
    """
    from traypack.frames.localize import check_plan_matches

    check_plan_matches(plan, calib)
    T, _ = tray_pose_from_photo(image, intr, calib, name)
    t = tray_from_plan(plan)
    return segment_tray(rectify(image, intr, T, t.length_mm, t.width_mm, res_mm))


def replan(plan: Plan, footprints: Mapping[str, Footprint] | Sequence[Footprint], seg: Segmentation,
           tray: Tray | None = None, observed_margin_mm: float = 1.0,
           match_settings: MatchSettings | None = None) -> Replan:
    """Re-plan ``plan`` around the tray observed in ``seg`` (see the module docstring)."""
    from traypack.pack import plan_objects
    from traypack.pack.metrics import compute_metrics

    fps = footprints if isinstance(footprints, Mapping) else {fp.name: fp for fp in footprints}
    missing = sorted({p.name for p in plan.placements if p.name not in fps})
    if missing:
        raise BadInput(f"no footprint for {', '.join(missing)}", "pass --db with the DB the plan was made from")
    tray = tray or tray_from_plan(plan)
    seg = without_markers(seg, tray)
    settings = settings_from_plan(plan)
    rows, cols = tray.shape
    occ = occupancy(seg, tray, observed_margin_mm)
    occ_raw = occupancy(seg, tray, 0.0)
    labels = _label_grid(seg, tray)
    seg, split_notes = split_merged(plan, seg, fps)
    pairs, _, extra_blobs = match(plan, seg, fps, match_settings)
    names_of = {b.index: p.name for p, b, _, _ in pairs}
    for b in extra_blobs:
        names_of[b.index] = f"an unknown object at ({b.centroid_mm[0]:.0f}, {b.centroid_mm[1]:.0f}) mm"
    on_tray = {p.name: b.centroid_mm for p, b, _, _ in pairs}
    on_tray_pl = {id(p): (p, b) for p, b, _, _ in pairs}
    usable = tray.usable()
    gap_px = int(np.ceil(settings.gap_mm / tray.mm_per_px - 1e-9)) if settings.gap_mm > 0 else 0
    # the occupancy dilated by the margin may cover cells whose label is 0: name them by the nearest blob
    grown_labels = labels.copy()
    if (labels > 0).any():
        _, idx = cv2.distanceTransformWithLabels((labels == 0).astype(np.uint8), cv2.DIST_L2, 5,
                                                 labelType=cv2.DIST_LABEL_PIXEL)
        flat = labels.ravel()
        seeds = np.zeros(int(idx.max()) + 1, np.int32)
        nz = np.flatnonzero(flat > 0)
        seeds[idx.ravel()[nz]] = flat[nz]
        grown_labels = seeds[idx]

    def what(cells: np.ndarray) -> list[str]:
        ids = np.unique(grown_labels[cells & occ])
        return sorted({names_of.get(int(i), "an observed object") for i in ids if i > 0}) or ["an observed object"]

    kept_cells = np.zeros((rows, cols), bool)
    kept_owner = np.full((rows, cols), -1, np.int32)
    kept: list[Placement] = []
    infeasible: list[Infeasible] = []
    to_plan: list[Footprint] = []
    why_of: dict[int, list[str]] = {}
    was_of: dict[int, tuple[float, float, float] | None] = {}
    pending = [p for p in plan.placed if id(p) not in on_tray_pl]
    for p in pending:
        fp = fps[p.name]
        assert p.x_mm is not None and p.y_mm is not None and p.yaw_deg is not None
        cells = footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, tray)
        reasons: list[str] = []
        if (cells & ~usable).any():
            reasons.append("its footprint leaves the usable floor")
        hit = cells & occ
        if hit.any():
            reasons.append(f"overlaps {', '.join(what(cells))} as observed "
                           f"({hit.sum() * tray.mm_per_px ** 2:.0f} mm²)")
        elif gap_px > 1 and (_dilate(cells, gap_px - 1) & occ_raw).any():  # one cell of raster tolerance
            reasons.append(f"closer than the {settings.gap_mm:g} mm gap to "
                           f"{', '.join(what(_dilate(cells, gap_px - 1)))} as observed")
        if (cells & kept_cells).any():
            reasons.append("overlaps " + ", ".join(sorted({kept[int(j)].name for j in np.unique(kept_owner[cells & kept_cells])})))
        if settings.hand is not None:
            fc = finger_cells(fp, settings.hand, p.x_mm, p.y_mm, p.yaw_deg, tray)
            if (fc & occ_raw).any():
                reasons.append(f"the hand's finger zone at release hits {', '.join(what(fc))} as observed")
            elif (fc & kept_cells).any():
                reasons.append("the hand's finger zone at release hits " + ", ".join(
                    sorted({kept[int(j)].name for j in np.unique(kept_owner[fc & kept_cells])})))
        if reasons:
            infeasible.append(Infeasible(p.name, p.step, (p.x_mm, p.y_mm, p.yaw_deg), reasons))
            to_plan.append(fp)
            why_of[len(to_plan) - 1] = reasons
            was_of[len(to_plan) - 1] = (p.x_mm, p.y_mm, p.yaw_deg)
        else:
            kept_owner[cells] = len(kept)
            kept_cells |= cells
            kept.append(p)
    for p in plan.unplaced:
        to_plan.append(fps[p.name])
        why_of[len(to_plan) - 1] = [f"not placed by the original plan ({p.reason})"]
        was_of[len(to_plan) - 1] = None
    sub: Plan | None = None
    if to_plan:
        t2 = replace(tray, occupied=occ | kept_cells | tray.occupied_grid())
        sub = plan_objects(to_plan, t2, settings)
    # assemble the new plan
    new: list[Placement] = []
    step = 0
    grid = np.zeros((rows, cols), bool)
    placed_fps: list[Footprint] = []
    for p, b in sorted(on_tray_pl.values(), key=lambda t: t[0].step or 0):
        new.append(Placement(p.name, step, True, None, round(b.centroid_mm[0], 3), round(b.centroid_mm[1], 3),
                             p.yaw_deg, p.height_mm, p.mask_sha256,
                             extra={**p.extra, "status": "on-tray", "planned": [p.x_mm, p.y_mm, p.yaw_deg],
                                    "note": "observed centroid; yaw as planned"}))
        step += 1
        placed_fps.append(fps[p.name])
    grid |= occ & (labels > 0) & np.isin(labels, [b.index for _, b in on_tray_pl.values()])
    for p in kept:
        new.append(Placement(p.name, step, True, None, p.x_mm, p.y_mm, p.yaw_deg, p.height_mm, p.mask_sha256,
                             extra={**p.extra, "status": "kept"}))
        step += 1
        placed_fps.append(fps[p.name])
    grid |= kept_cells
    if sub is not None:
        order = sorted(range(len(sub.placements)), key=lambda i: (not sub.placements[i].placed, sub.placements[i].step or 0))
        for i in order:
            q = sub.placements[i]
            extra = {**q.extra, "status": "replanned" if q.placed else "unplaced", "why": why_of.get(i, []),
                     "was": list(was_of.get(i) or ()) or None}
            if q.placed:
                assert q.x_mm is not None and q.y_mm is not None and q.yaw_deg is not None
                new.append(Placement(q.name, step, True, None, q.x_mm, q.y_mm, q.yaw_deg, q.height_mm, q.mask_sha256, extra))
                step += 1
                placed_fps.append(fps[q.name])
                grid |= footprint_cells(fps[q.name], q.x_mm, q.y_mm, q.yaw_deg, tray)
            else:
                new.append(Placement(q.name, None, False, q.reason, None, None, None, q.height_mm, q.mask_sha256, extra))
    metrics = compute_metrics(tray, grid | occ, placed_fps, len(plan.placements))
    metrics["on_tray"] = len(on_tray_pl)
    metrics["kept"] = len(kept)
    metrics["replanned"] = sum(1 for p in new if p.extra.get("status") == "replanned")
    extra_j = [{"blob": b.index, "centroid_mm": [round(v, 2) for v in b.centroid_mm], "area_mm2": round(b.area_mm2, 1)}
               for b in extra_blobs]
    settings_j = dict(plan.settings)
    settings_j["replan"] = {"observed_margin_mm": observed_margin_mm, "from_strategy": plan.strategy,
                            "extra_objects": len(extra_blobs)}
    timing = dict(sub.timing_ms) if sub is not None else {}
    out = Plan(tray=tray.to_json(), strategy=plan.strategy, order=plan.order, placements=new, metrics=metrics,
               timing_ms=timing, settings=settings_j)
    notes = list(split_notes)
    if extra_blobs:
        notes.append(f"{len(extra_blobs)} observed object(s) match nothing in the plan; they are kept as obstacles")
    return Replan(out, on_tray, [p.name for p in kept], infeasible, extra_j, occ, notes)
