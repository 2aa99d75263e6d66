"""The paper's fixed-point deposition (experiment I baseline).

Slots are laid on a grid whose pitch holds the largest object of the list (its yaw-0 bounding box plus the
gap), starting at the tray origin and running along +x, then +y. Object k (in execution order) goes to slot
k mod n_slots, centred, at yaw 0, whether or not that slot is free: when the slots run out the deposition
starts again at the first slot. A deposit onto an occupied slot is a *collision*; a footprint that reaches
past the tray's floor *falls*. Both are reported as unplaced with the reason, and counted in the metrics.
Remaining usable space is the free slots' area: this method can use nothing else.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from traypack.footprint import Footprint
from traypack.pack.metrics import compute_metrics
from traypack.pack.order import execution_order
from traypack.pack.raster import rasterise
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray
from traypack.plan import Placement, Plan


def plan_fixed_slots(footprints: Sequence[Footprint], tray: Tray, settings: PackSettings) -> Plan:
    """The fixed-point deposition of ``footprints`` onto ``tray`` (see the module docstring), in
    ``settings.order``, slots ``settings.gap_mm`` apart; yaw 0, no hand model."""
    t0 = time.perf_counter()
    gap = float(settings.gap_mm)
    order = execution_order(footprints, settings.order)
    res = tray.mm_per_px
    kernels = {id(fp): rasterise(fp, 0.0, res, 0.0) for fp in footprints}
    pitch_x = max((k.bbox[1] - k.bbox[0]) for k in kernels.values()) * res + gap
    pitch_y = max((k.bbox[3] - k.bbox[2]) for k in kernels.values()) * res + gap
    inner_l = tray.length_mm - 2 * tray.margin_mm
    inner_w = tray.width_mm - 2 * tray.margin_mm
    nx, ny = int(inner_l // pitch_x), int(inner_w // pitch_y)
    slots = [(tray.margin_mm + (i + 0.5) * pitch_x, tray.margin_mm + (j + 0.5) * pitch_y)
             for j in range(ny) for i in range(nx)]
    rows, cols = tray.shape
    usable = tray.usable()
    occ = tray.occupied_grid()
    placed_grid = np.zeros((rows, cols), dtype=bool)
    slot_owner: dict[int, str] = {}
    placements: list[Placement | None] = [None] * len(footprints)
    collisions = falls = 0
    step = 0
    for n, i in enumerate(order):
        fp = footprints[i]
        k = kernels[id(fp)]
        if not slots:
            placements[i] = _failed(fp, "no slot fits on the tray: the largest object is larger than the tray", None)
            falls += 1
            continue
        s = n % len(slots)
        x, y = slots[s]
        # kernel top-left cell so that its centroid lands on the slot centre (nearest cell)
        col, row = tray.mm_to_grid(x, y)
        c0, r0 = int(round(col - k.cx)), int(round(row - k.cy))
        xs, ys = tray.grid_to_mm(c0 + k.cx, r0 + k.cy)
        kh, kw = k.shape
        cells = np.zeros((rows, cols), dtype=bool)
        rr, cc = np.nonzero(k.core)
        rr, cc = rr + r0, cc + c0
        inside = (rr >= 0) & (rr < rows) & (cc >= 0) & (cc < cols)
        cells[rr[inside], cc[inside]] = True
        attempt = {"slot": s, "x_mm": round(float(xs), 4), "y_mm": round(float(ys), 4), "yaw_deg": 0.0}
        if s in slot_owner or (cells & (placed_grid | occ)).any():
            owner = slot_owner.get(s)
            why = (f"collision: slot {s} already holds {owner} (fixed-point deposition ran out of its "
                   f"{len(slots)} slots and started again at the first)") if owner else f"collision at slot {s}"
            placements[i] = _failed(fp, why, attempt)
            collisions += 1
            continue
        if not inside.all() or not usable[rr[inside], cc[inside]].all():
            placements[i] = _failed(fp, f"falls off the tray: its footprint overhangs slot {s}", attempt)
            falls += 1
            continue
        placed_grid |= cells
        slot_owner[s] = fp.name
        placements[i] = Placement(name=fp.name, step=step, placed=True, reason=None, x_mm=attempt["x_mm"],
                                  y_mm=attempt["y_mm"], yaw_deg=0.0, height_mm=fp.height_mm,
                                  mask_sha256=fp.mask_sha256(), extra={"slot": s})
        step += 1
    # free space for a slot method: the free slots
    free = np.zeros((rows, cols), dtype=bool)
    for s, (x, y) in enumerate(slots):
        if s in slot_owner:
            continue
        c_lo, r_hi = tray.mm_to_grid(x - pitch_x / 2, y - pitch_y / 2)
        c_hi, r_lo = tray.mm_to_grid(x + pitch_x / 2, y + pitch_y / 2)
        free[int(np.ceil(r_lo)) : int(r_hi), int(np.ceil(c_lo)) : int(c_hi)] = True
    free &= usable & ~occ
    placed_fps = [fp for fp, p in zip(footprints, placements) if p is not None and p.placed]
    metrics = compute_metrics(tray, placed_grid, placed_fps, len(footprints), free_override=free)
    metrics.update({"collisions": collisions, "falls": falls, "slots": len(slots),
                    "slot_pitch_mm": [round(pitch_x, 3), round(pitch_y, 3)]})
    t1 = time.perf_counter()
    return Plan(tray=tray.to_json(), strategy="fixed-slots", order=settings.order,
                placements=[p for p in placements if p is not None], metrics=metrics,
                timing_ms={"total": round((t1 - t0) * 1e3, 2)}, settings=settings.to_json())


def _failed(fp: Footprint, reason: str, attempt: dict | None) -> Placement:
    return Placement(name=fp.name, step=None, placed=False, reason=reason, x_mm=None, y_mm=None, yaw_deg=None,
                     height_mm=fp.height_mm, mask_sha256=fp.mask_sha256(),
                     extra={"attempt": attempt} if attempt else {})
