"""Placement strategies: which feasible position to take. Each sees the same :class:`Feasible` maps.

- ``first-fit``: the paper's method as described (yaw 0 only, raster scan of the storage image from row 0,
  the first position whose AND test passes).
- ``bottom-left``: over every yaw, the position whose footprint's left edge is smallest, then bottom edge.
- ``compact`` (default): pack toward the x = 0 end, so the free space left is one contiguous block at the far
  end: the smallest resulting used length first, then the most contact with walls and neighbours (the
  footprint's outline touching occupied cells or walls), then left/bottom.
- ``fixed-slots`` is not a choice among feasible positions (it deposits at fixed points regardless) and lives
  in :mod:`traypack.pack.fixed_slots`.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from traypack.pack.arrays import nonzero2d
from traypack.pack.feasibility import Feasible, FeasibilityEngine
from traypack.pack.raster import Kernel


@dataclass(frozen=True)
class Choice:
    """A chosen position: kernel and padded-grid top-left cell."""

    kernel: Kernel
    r0: int
    c0: int
    score: tuple[float, ...] = ()


def first_fit(engine: FeasibilityEngine, feas: list[Feasible], state: PackState) -> Choice | None:
    for f in feas:  # only yaw 0 is offered to first-fit
        if f.ok.any():
            i = int(np.argmax(f.ok.ravel()))  # row-major: first row first, then first column
            r, c = divmod(i, f.ok.shape[1])
            return Choice(f.kernel, f.r_off + r, f.c_off + c)
    return None


def bottom_left(engine: FeasibilityEngine, feas: list[Feasible], state: PackState) -> Choice | None:
    best: Choice | None = None
    for f in feas:
        if not f.ok.any():
            continue
        k = f.kernel
        rr, cc = nonzero2d(f.ok)
        left = cc + f.c_off + k.bbox[0]
        bottom = -(rr + f.r_off + k.bbox[3])  # larger row = lower y; minimise y of the lowest edge
        key = left.astype(np.int64) * 1_000_000 + bottom
        j = int(np.argmin(key))
        score = (float(left[j]), float(bottom[j]))
        if best is None or score < best.score:
            best = Choice(k, int(rr[j] + f.r_off), int(cc[j] + f.c_off), score)
    return best


@dataclass
class PackState:
    """What strategies may look at besides the feasibility maps."""

    used_hi: int  # padded column one past the rightmost occupied cell of placed objects (pad if none)


def contact_ring(core: np.ndarray) -> np.ndarray:
    """The cells just outside a footprint: bool (kh, kw), ``core`` dilated by one cell (8-neighbourhood) minus
    ``core``. Contact with walls and neighbours is counted on these cells."""
    return cv2.dilate(core.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & ~core


class Compact:
    """The default strategy (see the module docstring). ``tol_px``: used-length slack within which contact wins."""

    def __init__(self, tol_px: int = 4) -> None:
        self.tol_px = tol_px
        self._rings: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, int]] = {}

    def _ring_offsets(self, k: Kernel) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        key = id(k)
        v = self._rings.get(key)
        if v is None:
            ring = contact_ring(k.core)
            rr, cc = nonzero2d(ring)
            v = (rr, cc, ring, int(rr.size))
            self._rings[key] = v
            self._keep = getattr(self, "_keep", [])
            self._keep.append(k)
        return v

    def __call__(self, engine: FeasibilityEngine, feas: list[Feasible], state: PackState) -> Choice | None:
        # pass 1: the smallest used length each kernel can reach
        cands = []
        best_len = None
        for f in feas:
            if not f.ok.any():
                continue
            cols_ok = np.flatnonzero(f.ok.any(axis=0))
            right = cols_ok + f.c_off + f.kernel.bbox[1]
            new_len = np.maximum(right, state.used_hi)
            m = int(new_len.min())
            cands.append((f, m))
            best_len = m if best_len is None else min(best_len, m)
        if not cands:
            return None
        occ = engine.objects | engine.walls
        occ_flat = occ.ravel()
        best: Choice | None = None
        for f, m in cands:
            if m > best_len + self.tol_px:
                continue
            k = f.kernel
            rr, cc = nonzero2d(f.ok)
            r0 = rr + f.r_off
            c0 = cc + f.c_off
            right = c0 + k.bbox[1]
            new_len = np.maximum(right, state.used_hi)
            keep = new_len <= best_len + self.tol_px
            r0, c0, new_len = r0[keep], c0[keep], new_len[keep]
            # contact is only possible where a neighbour position is infeasible: boundary of the ok map
            ok = f.ok
            pad = np.zeros((ok.shape[0] + 2, ok.shape[1] + 2), dtype=bool)
            pad[1:-1, 1:-1] = ok
            pr, pc = r0 - f.r_off + 1, c0 - f.c_off + 1
            on_edge = ~(pad[pr - 1, pc] & pad[pr + 1, pc] & pad[pr, pc - 1] & pad[pr, pc + 1])
            if on_edge.any():
                r0, c0, new_len = r0[on_edge], c0[on_edge], new_len[on_edge]
            ring_r, ring_c, _, n_ring = self._ring_offsets(k)
            if r0.size > 4000:  # thin out huge candidate sets (open tray): keep the most left/bottom ones
                order = np.lexsort((-(r0 + k.bbox[3]), c0 + k.bbox[0], new_len))[:4000]
                r0, c0, new_len = r0[order], c0[order], new_len[order]
            gw = occ.shape[1]  # flat gathers: one index per (candidate, ring cell)
            hits = occ_flat[(r0 * gw + c0)[:, None] + (ring_r * gw + ring_c)[None, :]]
            contact = np.count_nonzero(hits, axis=1) / max(n_ring, 1)
            # score: used length (px, coarse), then contact, then left, then bottom
            score = (new_len - best_len) * 0.05 - contact + 1e-4 * (c0 + k.bbox[0]) - 1e-7 * (r0 + k.bbox[3])
            j = int(np.argmin(score))
            s = (float(score[j]),)
            if best is None or s < best.score:
                best = Choice(k, int(r0[j]), int(c0[j]), s)
        return best


STRATEGIES = ("compact", "bottom-left", "first-fit", "fixed-slots")
