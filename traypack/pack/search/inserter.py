"""One object inserted into a layout at its best position: the move of ruin and recreate.

The engine works on the tray cropped to the start's used length (plus the margin), a cheaper DFT; every answer
is exact there. The score is a fast version of the Compact strategy: the smallest resulting used length, then the
most contact with walls and neighbours (the contact of every position at once by one inverse DFT of the
kernel's contact ring), then left and bottom. The insertion keeps the finger clearance of the execution order:
its fingers avoid objects executed earlier, and it stays off the fingers of objects executed later.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from traypack.pack.feasibility import FeasibilityEngine, Feasible
from traypack.pack.kernels import ObjectKernels
from traypack.pack.layout import Layout, Placed
from traypack.pack.raster import Kernel, rasterise
from traypack.pack.search.config import SearchConfig
from traypack.pack.search.terminator import Terminator
from traypack.pack.settings import PackSettings
from traypack.pack.spectra import KernelSpectra, real_spectrum
from traypack.pack.strategies import contact_ring
from traypack.pack.tray import Tray

#: the insertion's score per cell of used length beyond the shortest, per column of left edge, per row of bottom
#: edge (contact counts 1 for a ring wholly in contact)
LENGTH_WEIGHT, LEFT_WEIGHT, ROW_WEIGHT = 0.05, 1e-4, 1e-7


def cropped_tray(tray: Tray, cols: int) -> Tray:
    """``tray``'s first ``cols`` columns (from the origin side) as a tray of its own."""
    fgrid = tray.floor_grid()
    return Tray(cols * tray.mm_per_px, tray.width_mm, tray.mm_per_px, tray.margin_mm,
                floor=None if fgrid is None else fgrid[:, :cols],
                occupied=None if tray.occupied is None else tray.occupied[:, :cols], fine_factor=tray.fine_factor)


class Inserter:
    """Insertions of the objects ``objs`` into layouts on ``tray`` (padded cells of ``full``), charged to
    ``term``; ``start`` decides the crop: when it places every object that can be placed, the engine holds the
    columns up to its used length plus the margin, else the whole tray."""

    def __init__(self, tray: Tray, settings: PackSettings, objs: list[ObjectKernels], rank: dict[int, int],
                 full: FeasibilityEngine, start: Layout, term: Terminator, cfg: SearchConfig) -> None:
        self.tray, self.settings, self.objs, self.rank, self.term, self.cfg = tray, settings, objs, rank, term, cfg
        self.pad = p = full.pad
        cols = tray.shape[1]
        m_px = int(math.ceil(tray.margin_mm / tray.mm_per_px - 1e-9))
        complete = all(v is not None for o, v in zip(objs, start) if o.reason is None and o.kernels)
        self.crop_cols = min(cols, start.right(p) - p + m_px) if complete else cols
        ctray = cropped_tray(tray, self.crop_cols) if self.crop_cols < cols else tray
        self.engine = FeasibilityEngine(ctray, p)
        self.base = self.engine.padded(ctray.occupied_grid())
        self.cell_cost = float(self.engine.dft_shape[0] * self.engine.dft_shape[1])
        self._rings = KernelSpectra(self.engine.dft_shape, transform=contact_ring)
        self._ring_cells: dict[int, int] = {}
        self._variants: dict[tuple[int, float, float, float], Kernel] = {}
        self._fingers_mm = [settings.hand.grasp(o.footprint)[1] if o.reason is None and settings.hand is not None
                            else None for o in objs]

    def ring_spec(self, k: Kernel) -> tuple[np.ndarray, int]:
        """Spectrum of kernel ``k``'s contact ring (:func:`traypack.pack.strategies.contact_ring`), and its cells."""
        n = self._ring_cells.get(id(k))
        if n is None:
            n = self._ring_cells[id(k)] = int(np.count_nonzero(contact_ring(k.core)))
        return self._rings.get(k, "core"), n

    def kernel_variant(self, i: int, yaw: float, dx: float, dy: float) -> Kernel:
        """Object ``i`` at ``yaw`` with its centroid shifted by (dx, dy) cells (0 <= d < 1: sub-cell positions the
        integer grid of the plain kernels cannot reach), rasterised once and cached."""
        key = (i, round(yaw % 360.0, 4), dx, dy)
        k = self._variants.get(key)
        if k is None:
            k = self._variants[key] = rasterise(self.objs[i].footprint, yaw % 360.0, self.tray.mm_per_px,
                                                self.settings.gap_mm, fingers_mm=self._fingers_mm[i], offset=(dx, dy),
                                                pool=self.tray.fine_factor)
        return k

    def fits_padding(self, k: Kernel) -> bool:
        """Whether kernel ``k`` fits in the engine's padding (variants may be a little larger than the base)."""
        kh, kw = k.shape
        c0, c1, r0, r1 = k.bbox
        return max(c0, kw - c1, r0, kh - r1) <= self.pad

    def insert(self, layout: Layout, i: int, kernels: Sequence[Kernel], limit: int) -> Placed | None:
        """Best position of object ``i`` among ``kernels`` with the rest of ``layout`` fixed, right edge
        (padded column, exclusive) at most ``limit``. None when nothing fits."""
        used_hi = self._set_state(layout, i)
        cands, best_len = self._shortest(kernels, limit, used_hi)
        if not cands:
            return None
        tol = self.cfg.contact_tol
        # contact maps (one inverse DFT each) only for the kernels reaching the shortest lengths
        cands = sorted((c for c in cands if c[1] <= best_len + tol), key=lambda c: c[1])[: self.cfg.contact_kernels]
        eng = self.engine
        occ_spec: np.ndarray | None = None
        best: tuple[float, Kernel, int, int] | None = None
        for f, _ in cands:
            if occ_spec is None:
                occ_spec = real_spectrum(eng.objects | eng.walls, eng.dft_shape)
                self.term.spent(self.cfg.insert_work * self.cell_cost)
            s, r0, c0 = self._best_contact(f, occ_spec, used_hi, best_len, limit)
            if math.isfinite(s) and (best is None or s < best[0]):
                best = (s, f.kernel, r0, c0)
        if best is None:
            return None
        return Placed(best[1], best[2], best[3])

    def _set_state(self, layout: Layout, i: int) -> int:
        """The engine's state for inserting object ``i`` among the others of ``layout``; returns their used
        length (padded column)."""
        eng = self.engine
        cores = self.base.copy()
        later = False
        earlier = self.base.copy()
        later_f = np.zeros(eng.grid_shape, dtype=bool)
        used_hi = self.pad
        for j, v in layout.placed():
            if j == i:
                continue
            k, win = v.kernel, v.window
            cores[win] |= k.core
            used_hi = max(used_hi, v.right)
            if self.rank[j] < self.rank[i]:
                earlier[win] |= k.core
            else:
                later = True
                if k.fingers is not None:
                    later_f[win] |= k.fingers
        if later:
            eng.set_state(cores, earlier=earlier, later_fingers=later_f)
            self.term.spent(3 * self.cfg.insert_work * self.cell_cost)
        else:
            eng.set_state(cores)
            self.term.spent(self.cfg.insert_work * self.cell_cost)
        return used_hi

    def _shortest(self, kernels: Sequence[Kernel], limit: int, used_hi: int) -> tuple[list[tuple[Feasible, int]], int]:
        """Every kernel with a feasible position under ``limit``, with the shortest used length it reaches, and the
        shortest of all (0 when none)."""
        cands = []
        best_len = None
        for k in kernels:
            f = self.engine.feasible(k)
            self.term.spent(self.cfg.insert_work * self.cell_cost)
            if f.ok.size == 0:
                continue
            cols_ok = f.ok.any(axis=0)
            right = np.arange(f.ok.shape[1]) + f.c_off + k.bbox[1]
            cols_ok &= right <= limit
            if not cols_ok.any():
                continue
            m = int(max(right[cols_ok].min(), used_hi))
            cands.append((f, m))
            best_len = m if best_len is None else min(best_len, m)
        return cands, 0 if best_len is None else best_len

    def _best_contact(self, f: Feasible, occ_spec: np.ndarray, used_hi: int, best_len: int,
                      limit: int) -> tuple[float, int, int]:
        """(score, r0, c0) of kernel ``f.kernel``'s best feasible position (score inf when none is)."""
        k = f.kernel
        ring_spec, ring_cells = self.ring_spec(k)
        prod = cv2.mulSpectrums(occ_spec, ring_spec, 0, conjB=True)
        corr = cv2.dft(prod, flags=cv2.DFT_INVERSE | cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)
        self.term.spent(self.cfg.insert_work * self.cell_cost)
        nr, nc = f.ok.shape
        contact = corr[f.r_off : f.r_off + nr, f.c_off : f.c_off + nc]
        n_ring = max(1.0, float(ring_cells))
        c0s = np.arange(nc) + f.c_off
        r0s = np.arange(nr) + f.r_off
        right_s = c0s + k.bbox[1]
        new_len = np.maximum(right_s, used_hi)
        col_term = (new_len - best_len) * LENGTH_WEIGHT + LEFT_WEIGHT * (c0s + k.bbox[0])
        col_term = np.where((right_s <= limit) & (new_len <= best_len + self.cfg.contact_tol), col_term, np.inf)
        score = col_term[None, :] - contact / n_ring - ROW_WEIGHT * (r0s + k.bbox[3])[:, None]
        score = np.where(f.ok, score, np.inf)
        j = int(np.argmin(score))
        rr, cc = divmod(j, nc)
        return float(score[rr, cc]), int(r0s[rr]), int(c0s[cc])
