"""A coarse lower bound on where a kernel can reach: which yaws are worth an exact query at all.

The default strategy only takes positions whose resulting used length is within a small tolerance of the best
one over every yaw. An exact all-positions query per yaw (:class:`~traypack.pack.feasibility.FeasibilityEngine`)
costs a full-resolution DFT; this module answers a cheaper question on a grid ``factor`` times coarser in each
direction (a quarter of the cells for factor 2): a *superset* of the exact feasible positions, hence a lower
bound on the leftmost right edge a kernel can reach. Yaws whose bound already exceeds the best exact answer
plus the tolerance cannot change the choice and are never queried exactly, so the plan is the same.

Why it is a superset. Fine (padded-grid) top-left position ``p = factor * q + s`` with ``0 <= s < factor``
(per axis). Coarse cell ``u`` covers fine cells ``factor * u + t``, ``0 <= t < factor``.
- The coarse occupancy marks a coarse cell only when *every* fine cell of its block is occupied (pessimistic).
- The coarse kernel marks coarse cell ``i`` only when, for *every* sub-cell shift ``s``, the fine kernel has a
  cell in the block ``factor * i + t - s`` (optimistic).
So a coarse collision at ``q`` (a marked kernel cell over a marked block) is a fine collision at every
``p = factor * q + s``: coarse-infeasible means infeasible at all of them. Channels as in the exact engine
(``hit`` vs everything in execution order; ``body`` vs objects and later fingers, ``fingers`` vs earlier
objects otherwise; ``core`` vs walls for trays that are not a plain box).
"""

from __future__ import annotations

import cv2
import numpy as np

from traypack.pack.feasibility import FeasibilityEngine
from traypack.pack.raster import Kernel
from traypack.pack.spectra import KernelSpectra, real_spectrum


def _box_min(img: np.ndarray, f: int) -> np.ndarray:
    """uint8 image -> min over the f x f box whose top-left is each pixel (outside counts as 0)."""
    return cv2.erode(img, np.ones((f, f), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=0)


def _box_max(img: np.ndarray, f: int) -> np.ndarray:
    """uint8 image -> max over the f x f box whose top-left is each pixel (outside counts as 0)."""
    return cv2.dilate(img, np.ones((f, f), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_CONSTANT, borderValue=0)


def coarse_grid(grid: np.ndarray, f: int) -> np.ndarray:
    """Pessimistic coarse grid: uint8 0/1 (ceil(H/f), ceil(W/f)), a cell set when its whole f x f block is set
    (cells past the grid's edge count as free)."""
    h, w = grid.shape
    hc, wc = -(-h // f), -(-w // f)
    buf = np.zeros((hc * f, wc * f), dtype=np.uint8)
    buf[:h, :w] = grid
    return _box_min(buf, f)[::f, ::f]


def coarse_kernel(k: np.ndarray, f: int) -> np.ndarray:
    """Optimistic coarse kernel of a fine bool kernel ``k`` (kh, kw): uint8 0/1, cell i set when, for every
    shift s in [0, f)^2, the fine block ``f*i + t - s`` (t in [0, f)^2) holds a set cell. Shape
    ((kh + f - 2) // f + 1, (kw + f - 2) // f + 1).

    With the kernel padded by f - 1 cells at the top/left, the block for shift s starts at f*i + (f - 1 - s):
    "any over the block" is a box maximum, "for every s" a box minimum of that, sampled every f cells."""
    kh, kw = k.shape
    hc, wc = (kh + f - 2) // f + 1, (kw + f - 2) // f + 1
    buf = np.zeros((hc * f + 2 * f, wc * f + 2 * f), dtype=np.uint8)
    buf[f - 1 : f - 1 + kh, f - 1 : f - 1 + kw] = k
    return _box_min(_box_max(buf, f), f)[: hc * f : f, : wc * f : f]


class CoarseBound:
    """Lower bounds on the reachable right edge per kernel, on a ``factor``-times coarser copy of ``engine``'s
    padded grid. Set the same state as the exact engine (:meth:`set_state`), then ask :meth:`reach`."""

    def __init__(self, engine: FeasibilityEngine, factor: int = 3) -> None:
        self.engine = engine
        self.f = int(factor)
        gh, gw = engine.grid_shape
        self.shape = (-(-gh // self.f), -(-gw // self.f))
        # one spare row and column: a coarse kernel may spill one cell past the grid (see coarse_kernel)
        self.dft_shape = (cv2.getOptimalDFTSize(self.shape[0] + 1), cv2.getOptimalDFTSize(self.shape[1] + 1))
        self.spectra = 0  # grid spectra computed (walls, states: one forward DFT each)
        self._walls_spec = None if engine.tray.walls_are_box else self._spectrum(coarse_grid(engine.walls, self.f))
        self._kspectra = KernelSpectra(self.dft_shape, transform=lambda a: coarse_kernel(a, self.f))
        self._blk_spec: np.ndarray | None = None
        self._earlier_spec: np.ndarray | None = None
        self._split = False
        self.queries = 0

    def _spectrum(self, grid: np.ndarray) -> np.ndarray:
        self.spectra += 1
        return real_spectrum(grid, self.dft_shape)

    def _kspec(self, k: Kernel, part: str) -> np.ndarray:
        return self._kspectra.get(k, part)

    def set_state(self, objects: np.ndarray, earlier: np.ndarray | None = None,
                  later_fingers: np.ndarray | None = None) -> None:
        """Same arguments as :meth:`FeasibilityEngine.set_state` (bool grids, tray-sized or padded)."""
        e = self.engine
        blk = e.padded(objects)
        if later_fingers is not None and later_fingers.any():
            blk = blk | e.padded(later_fingers)
        self._blk_spec = self._spectrum(coarse_grid(blk, self.f))
        self._split = earlier is not None  # body and fingers asked apart (fingers only against earlier objects)
        earlier_g = None if earlier is None else e.padded(earlier)
        self._earlier_spec = None if earlier_g is None or not earlier_g.any() else self._spectrum(coarse_grid(earlier_g, self.f))

    def reach(self, k: Kernel) -> int | None:
        """Lower bound on ``c0 + k.bbox[1]`` (the padded column one past the kernel's rightmost core cell) over
        the exact engine's feasible positions of ``k``; None when it has none for sure."""
        e = self.engine
        rng = e.valid_range(k)
        if rng is None:
            return None
        r_lo, r_hi, c_lo, c_hi = rng
        f = self.f
        q_r0, q_r1 = r_lo // f, (r_hi - 1) // f + 1
        q_c0, q_c1 = c_lo // f, (c_hi - 1) // f + 1
        self.queries += 1
        if self._earlier_spec is None or k.fingers is None:
            part = "body" if self._split else "hit"
            prod = cv2.mulSpectrums(self._blk_spec, self._kspec(k, part), 0, conjB=True)
        else:
            prod = cv2.mulSpectrums(self._blk_spec, self._kspec(k, "body"), 0, conjB=True)
            prod += cv2.mulSpectrums(self._earlier_spec, self._kspec(k, "fingers"), 0, conjB=True)
        if self._walls_spec is not None:
            prod += cv2.mulSpectrums(self._walls_spec, self._kspec(k, "core"), 0, conjB=True)
        corr = cv2.dft(prod, flags=cv2.DFT_INVERSE | cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)
        ok = corr[q_r0:q_r1, q_c0:q_c1] < 0.5
        cols = np.flatnonzero(ok.any(axis=0))
        if cols.size == 0:
            return None
        return max(f * (q_c0 + int(cols[0])), c_lo) + k.bbox[1]
