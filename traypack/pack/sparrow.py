"""``--engine sparrow``: the footprints packed by sparrow (the ``spyrrow`` bindings), turned into a plan.

sparrow is a polygon strip-packing optimiser: it knows nothing of raster masks, execution order, hand
clearance or pre-occupied floor. This module adapts our inputs to it and its answer back to our value types:

1. Each footprint becomes one polygon in its own frame (mm, x right, y up, origin at the mask centroid, as in
   ../shared/DESIGN.md) that *contains every mask pixel square*: the mask is upsampled 4x, dilated by
   ``offset_subpx`` sub-pixels, traced (outer contour; holes are filled, sparrow has no holes; several
   components are joined by their convex hull) and simplified by at most 1 sub-pixel inward, so the outline
   stays about 0.25 px outside the pixel squares (tested: every pixel corner lies inside).
2. sparrow packs them in a strip of the tray's usable width (y) with ``min_items_separation = gap``, free
   rotation (or the planner's yaws), minimising the strip length (x).
3. sparrow's placement (rotation about the polygon origin, then translation) is exactly our pose: the
   polygon origin is the mask centroid, so ``x_mm = tx + margin``, ``y_mm = ty + margin``, ``yaw = rotation``.
4. Objects whose polygon reaches past the tray's length are unplaced ("beyond the tray's length").
   The rest are executed in the planner's order (lowest first) and checked on the raster by
   :func:`traypack.pack.validate.check_plan` (overlap, containment, gap); any that fail become unplaced with
   the check's sentence. With a hand model the finger clearance is *not* enforced (sparrow cannot model it):
   each placement reports ``finger_clearance_ok`` and ``finger_conflicts`` for its step.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.angles import rotate
from traypack.pack.metrics import compute_metrics
from traypack.pack.order import execution_order
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray
from traypack.pack.validate import check_plan, footprint_cells, footprint_finger_cells
from traypack.plan import Placement, Plan

UPSAMPLE = 4


def require_spyrrow() -> Any:
    """The ``spyrrow`` module; BadInput (with how to install it) when the optional package is absent."""
    try:
        import spyrrow
    except ImportError as exc:
        raise BadInput("--engine sparrow needs the optional spyrrow package, which is not installed",
                       "pip install 'traypack[sparrow]'") from exc
    return spyrrow


def polygonise(fp: Footprint, offset_subpx: int = 2) -> np.ndarray:
    """Outer polygon of ``fp`` containing every mask pixel square: float64 (N, 2), mm, footprint frame
    (x right, y up, origin at the mask centroid), counter-clockwise. See the module docstring."""
    k = UPSAMPLE
    m = np.pad(fp.mask, 2).astype(np.uint8)
    up = cv2.resize(m, (m.shape[1] * k, m.shape[0] * k), interpolation=cv2.INTER_NEAREST)
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * offset_subpx + 1, 2 * offset_subpx + 1))
    d = cv2.dilate(up, disk)
    d = cv2.morphologyEx(d, cv2.MORPH_CLOSE, np.ones((3, 3), np.uint8))
    contours, _ = cv2.findContours(d, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if len(contours) > 1:
        pts = cv2.convexHull(np.concatenate(contours))
    else:
        pts = contours[0]
    pts = cv2.approxPolyDP(pts, 1.0, True).reshape(-1, 2).astype(np.float64)
    cu, cv_ = fp.centroid_px
    s = fp.mm_per_px
    u = (pts[:, 0] + 0.5) / k - 2  # sub-pixel centres back to mask pixel coordinates (pixel u spans [u, u+1])
    v = (pts[:, 1] + 0.5) / k - 2
    poly = np.stack([(u - cu) * s, -(v - cv_) * s], axis=1)
    area2 = float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1) - np.roll(poly[:, 0], -1) * poly[:, 1]))
    if area2 < 0:
        poly = poly[::-1]
    return poly


def _transform(poly: np.ndarray, x: float, y: float, yaw_deg: float) -> np.ndarray:
    return rotate(poly, yaw_deg) + np.array([x, y])


def plan_sparrow(footprints: Sequence[Footprint], tray: Tray | None = None, settings: PackSettings | None = None,
                 time_budget_s: float = 5.0, seed: int = 0, free_rotation: bool = True,
                 num_workers: int = 1) -> Plan:
    """Plan with sparrow (see the module docstring). ``time_budget_s``: sparrow's total computation time
    (s, at least 1; sparrow takes whole seconds); ``free_rotation``: any yaw (else the planner's
    ``settings.rotations`` yaws); ``num_workers``: sparrow's threads."""
    spyrrow = require_spyrrow()
    tray = tray or Tray()
    settings = settings or PackSettings()
    if not footprints:
        raise BadInput("no objects to plan", "name at least one object, or pass --objects-file")
    if not tray.walls_are_box or tray.occupied is not None:
        raise BadInput("--engine sparrow cannot model a tray mask, marker keep-outs or a pre-occupied tray",
                       "use --engine native for --tray-mask/--occupied or a tray calibration with markers on the floor")
    t0 = time.perf_counter()
    m = tray.margin_mm
    strip_w = tray.width_mm - 2 * m
    room_l = tray.length_mm - 2 * m
    order = execution_order(footprints, settings.order)
    polys = [polygonise(fp) for fp in footprints]
    unplaced: dict[int, str] = {}
    items = []
    for i, (fp, poly) in enumerate(zip(footprints, polys)):
        (_, _), (rw, rh), _ = cv2.minAreaRect(poly.astype(np.float32))
        if min(rw, rh) > strip_w or max(rw, rh) > room_l and min(rw, rh) > room_l:
            unplaced[i] = (f"larger than the tray: its outline ({max(rw, rh):.0f} x {min(rw, rh):.0f} mm) does not "
                           f"fit in {room_l:g} x {strip_w:g} mm")
            continue
        if settings.hand is not None:
            _, _, reason = settings.hand.grasp(fp)
            if reason:
                unplaced[i] = reason
                continue
        orient = None if free_rotation else [360.0 * j / settings.rotations for j in range(settings.rotations)]
        items.append(spyrrow.Item(str(i), [tuple(map(float, p)) for p in poly], demand=1, allowed_orientations=orient))
    poses, strip_len = _solve(spyrrow, items, strip_w, m, settings.gap_mm, time_budget_s, seed, num_workers)
    t_solve = time.perf_counter()
    for i, (x, y, yaw) in list(poses.items()):
        q = _transform(polys[i], x, y, yaw)
        if q[:, 0].max() > m + room_l + 1e-6:
            unplaced[i] = f"beyond the tray's length in sparrow's strip ({strip_len:.0f} mm long)"
            del poses[i]
    placements = _placements(footprints, order, poses, unplaced)
    plan = Plan(tray=tray.to_json(), strategy="sparrow", order=settings.order, placements=placements, metrics={},
                settings=settings.to_json())
    _drop_failing(plan, footprints, tray, settings.gap_mm, order, poses, unplaced)
    _report_fingers(plan, footprints, tray, settings)
    cells = np.zeros(tray.shape, dtype=bool)
    for p in plan.placed:
        fp = next(f for f in footprints if f.name == p.name)
        cells |= footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, tray)  # type: ignore[arg-type]
    placed_fps = [footprints[i] for i in poses]
    plan.metrics = compute_metrics(tray, cells, placed_fps, len(footprints))
    plan.metrics["sparrow_strip_length_mm"] = round(strip_len, 3)
    plan.metrics["finger_conflicts"] = sum(1 for p in plan.placed if p.extra.get("finger_clearance_ok") is False)
    t_end = time.perf_counter()
    plan.timing_ms = {"sparrow": round((t_solve - t0) * 1e3, 2), "check": round((t_end - t_solve) * 1e3, 2),
                      "total": round((t_end - t0) * 1e3, 2)}
    plan.settings["engine"] = {"name": "sparrow", "time_budget_s": time_budget_s, "seed": seed,
                               "free_rotation": free_rotation, "polygon_offset_mm": "~0.25 mask px outside the pixel squares"}
    return plan


def _solve(spyrrow: Any, items: list, strip_w: float, margin: float, gap_mm: float, time_budget_s: float,
           seed: int, num_workers: int) -> tuple[dict[int, tuple[float, float, float]], float]:
    """sparrow's packing of ``items`` in a strip ``strip_w`` mm wide: per item index its pose on the tray (x, y mm,
    yaw deg; the strip starts ``margin`` mm in from the tray's origin corner), and the strip's length (mm)."""
    poses: dict[int, tuple[float, float, float]] = {}
    if not items:
        return poses, 0.0
    inst = spyrrow.StripPackingInstance("traypack", float(strip_w), items)
    cfg = spyrrow.StripPackingConfig(early_termination=False, total_computation_time=max(1, round(time_budget_s)),
                                     num_workers=num_workers, seed=int(seed),
                                     min_items_separation=float(gap_mm) if gap_mm > 0 else None)
    try:
        sol = inst.solve(cfg)
    except (ValueError, RuntimeError) as exc:  # e.g. an outline wider than the strip at every yaw
        raise BadInput(f"sparrow could not pack these objects ({exc})", "use --engine native") from exc
    for pi in sol.placed_items:
        tx, ty = pi.translation
        poses[int(pi.id)] = (float(tx) + margin, float(ty) + margin, float(pi.rotation) % 360.0)
    return poses, float(sol.width)


def _drop_failing(plan: Plan, footprints: Sequence[Footprint], tray: Tray, gap_mm: float, order: Sequence[int],
                  poses: dict[int, tuple[float, float, float]], unplaced: dict[int, str]) -> None:
    """The raster check of our own (overlap, containment, gap; finger clearance is reported, not enforced): while
    ``plan`` fails it, the first placed object the check names becomes unplaced with the check's sentence
    (``poses``, ``unplaced`` and ``plan.placements`` updated in place)."""
    for _ in range(len(footprints)):
        v = check_plan(plan, footprints, tray, hand=None, gap_mm=gap_mm)
        if v.ok:
            break
        bad = {s.split(":")[0]: s for s in v.problems}
        for i in list(poses):
            if footprints[i].name in bad:
                unplaced[i] = "failed the raster check: " + bad[footprints[i].name]
                del poses[i]
                break
        plan.placements = _placements(footprints, order, poses, unplaced)


def _placements(footprints: Sequence[Footprint], order: Sequence[int], poses: dict[int, tuple[float, float, float]],
                unplaced: dict[int, str]) -> list[Placement]:
    out: list[Placement | None] = [None] * len(footprints)
    step = 0
    for i in order:
        fp = footprints[i]
        if i in poses:
            x, y, yaw = poses[i]
            out[i] = Placement(fp.name, step, True, None, round(x, 4), round(y, 4), round(yaw, 6), fp.height_mm,
                               fp.mask_sha256())
            step += 1
        else:
            out[i] = Placement(fp.name, None, False, unplaced.get(i, "not placed by sparrow"), None, None, None,
                               fp.height_mm, fp.mask_sha256())
    return [p for p in out if p is not None]


def _report_fingers(plan: Plan, footprints: Sequence[Footprint], tray: Tray, settings: PackSettings) -> None:
    """Per placed object, in execution order: do its finger zones meet objects placed at earlier steps?"""
    hand = settings.hand
    by = {fp.name: fp for fp in footprints}
    taken = np.zeros(tray.shape, dtype=np.int64) - 1
    for idx, p in enumerate(plan.placed):
        fp = by[p.name]
        cells = footprint_cells(fp, p.x_mm, p.y_mm, p.yaw_deg, tray)  # type: ignore[arg-type]
        if hand is not None:
            fz = footprint_finger_cells(fp, hand, p.x_mm, p.y_mm, p.yaw_deg, tray)  # type: ignore[arg-type]
            hit = sorted({plan.placed[j].name for j in np.unique(taken[fz]) if j >= 0})
            p.extra["finger_clearance_ok"] = not hit
            p.extra["finger_conflicts"] = hit
        else:
            p.extra["finger_clearance_ok"] = None
            p.extra["finger_conflicts"] = []
        taken[cells] = idx
