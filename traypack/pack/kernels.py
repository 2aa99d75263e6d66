"""Every object's kernels: its footprint rasterised at each yaw of the plan (with the gap and the hand's finger
zones), near-duplicate yaws of symmetric shapes dropped, and the grid padding they need."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from traypack.footprint import Footprint
from traypack.pack.raster import Kernel, extent_mm, rasterise
from traypack.pack.settings import PackSettings
from traypack.pack.tray import Tray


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
    m = tray.margin_mm
    room = (tray.length_mm - 2 * m, tray.width_mm - 2 * m)
    best = None
    for y in yaw_list:
        e = extent_mm(fp, y)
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
