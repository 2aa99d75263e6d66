"""The feasibility engine: for one kernel (footprint at one yaw), every position where it fits, at once.

One question, reused by every strategy and optimiser: "where can this kernel go on the tray as it is now?"
Like segment-anything's predictor, the expensive part is done once per tray state (:meth:`set_state`
computes the spectrum of the occupancy grid) and queries per kernel are cheap (one spectrum product and one
inverse DFT, with the kernel's spectrum cached).

A kernel placed with its top-left cell at padded-grid cell (r0, c0) fits when
- its ``core`` cells all lie on the usable floor (inside the margin, on the floor mask), and
- its ``hit`` cells (core dilated by the gap, plus finger zones) meet no occupied cell.
The occupancy is correlated with ``hit`` by DFT; the counts are integers, so "fits" is "count < 0.5" and the
result is exact (tests compare it with the naive sliding-window AND scan).

Whole layouts (:class:`traypack.pack.layout.Layout`) are checked in execution order by :func:`exact_ok` (the
engine's own test, object by object) and :func:`direct_ok` (the same definition by direct AND tests, no DFT).

Coordinates: the padded grid is the tray grid (see :mod:`traypack.pack.tray`) with ``pad`` cells added on
every side; padded cell (r, c) is tray cell (r - pad, c - pad). Finger zones may reach into the padding.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from traypack.pack.layout import Layout
from traypack.pack.raster import Kernel
from traypack.pack.spectra import KernelSpectra, real_spectrum
from traypack.pack.tray import Tray


@dataclass
class Feasible:
    """Every feasible top-left position of one kernel.

    Attributes:
        kernel: the kernel queried.
        ok: bool (nr, nc): ok[i, j] is True when the kernel fits with its top-left at padded cell
            (r_off + i, c_off + j).
        r_off, c_off: padded-grid cell of ok[0, 0].
    """

    kernel: Kernel
    ok: np.ndarray
    r_off: int
    c_off: int

    def any(self) -> bool:
        return bool(self.ok.any())


class FeasibilityEngine:
    """Exact all-positions feasibility on one tray. See the module docstring."""

    def __init__(self, tray: Tray, pad: int, cols: int | None = None) -> None:
        """``cols``: keep only the first ``cols`` padded columns (a crop toward x = 0). Positions whose kernel
        lies inside the crop are answered exactly; the others are not offered."""
        self.tray = tray
        self.pad = int(pad)
        rows, tcols = tray.shape
        p = self.pad
        self.full_shape = (rows + 2 * p, tcols + 2 * p)
        self.cols = self.full_shape[1] if cols is None else max(1, min(int(cols), self.full_shape[1]))
        self.grid_shape = (self.full_shape[0], self.cols)
        self.dft_shape = (cv2.getOptimalDFTSize(self.grid_shape[0]), cv2.getOptimalDFTSize(self.grid_shape[1]))
        usable = tray.usable()
        walls = np.ones(self.full_shape, dtype=bool)
        walls[p : p + rows, p : p + tcols] = ~usable
        self.walls = walls[:, : self.cols].copy()
        xs = np.flatnonzero(usable.any(axis=0))
        ys = np.flatnonzero(usable.any(axis=1))
        # bounding box of the usable floor in padded coordinates (half-open), clipped to the crop
        self.usable_box = (int(xs.min()) + p, min(self.cols, int(xs.max()) + 1 + p), int(ys.min()) + p, int(ys.max()) + 1 + p)
        self._kspectra = KernelSpectra(self.dft_shape)
        self.spectra = 0  # grid spectra computed (walls, states: one forward DFT each)
        self._walls_spec = None if tray.walls_are_box else self._spectrum(self.walls)
        self.objects = np.zeros(self.grid_shape, dtype=bool)
        self._obj_spec: np.ndarray | None = None
        self._earlier_spec: np.ndarray | None = None
        self._core_spec: np.ndarray | None = self._walls_spec
        self._earlier: np.ndarray | None = None
        self._no_earlier = False
        self._body_blockers = self.objects
        self.queries = 0

    # -- spectra ---------------------------------------------------------------------------------------------
    @property
    def walls_spectrum(self) -> np.ndarray | None:
        """Float32 CCS spectrum of ``walls`` zero-padded to ``dft_shape`` (computed once, with the engine), None
        when the usable floor is the tray's box (the valid ranges then keep every kernel off the walls)."""
        return self._walls_spec

    def _spectrum(self, grid: np.ndarray) -> np.ndarray:
        self.spectra += 1
        return real_spectrum(grid, self.dft_shape)

    def _kspec(self, k: Kernel, part: str) -> np.ndarray:
        """Cached spectrum of one part ("hit", "body", "core", "fingers") of kernel ``k``."""
        return self._kspectra.get(k, part)

    # -- state -------------------------------------------------------------------------------------------------
    def padded(self, grid: np.ndarray | None) -> np.ndarray:
        """A tray-sized (rows, cols) or full padded-size bool grid as a new bool array of this engine's (cropped)
        padded grid, ``grid_shape`` (None: all False). Tray cells land ``pad`` cells in from the top-left."""
        rows, cols = self.tray.shape
        p = self.pad
        if grid is not None and grid.shape == self.full_shape:
            return grid[:, : self.cols].copy()
        full = np.zeros(self.full_shape, dtype=bool)
        if grid is not None:
            full[p : p + rows, p : p + cols] = grid
        return full[:, : self.cols].copy()

    def set_state(self, objects: np.ndarray, earlier: np.ndarray | None = None,
                  later_fingers: np.ndarray | None = None) -> None:
        """Set what stands on the tray. Bool grids, tray-sized (rows, cols) or padded (see module docstring).

        - ``objects``: every occupied cell (objects already placed and pre-occupied floor).
        - ``earlier``: the subset executed before the object about to be placed (its fingers must avoid
          them); None means all of ``objects`` (the usual case: placing in execution order).
        - ``later_fingers``: finger zones of objects already placed but executed *after* the one about to be
          placed: it must leave their fingers free, by its gap too (they block its ``body`` like objects do);
          None means none.
        """
        self.objects = self.padded(objects)
        blk = self.objects
        if later_fingers is not None and later_fingers.any():
            blk = self.objects | self.padded(later_fingers)
        self._body_blockers = blk
        self._obj_spec = self._spectrum(blk)
        self._earlier = None if earlier is None else self.padded(earlier)
        # nothing executed earlier: the fingers have nothing to avoid, only the body channel is asked
        self._no_earlier = self._earlier is not None and not self._earlier.any()
        self._earlier_spec = None if self._earlier is None or self._no_earlier else self._spectrum(self._earlier)
        self._core_spec = self._walls_spec

    def add(self, k: Kernel, r0: int, c0: int) -> None:
        """Draw kernel ``k``'s core at padded top-left (r0, c0) into the occupancy (in execution order)."""
        kh, kw = k.shape
        objects = self.objects.copy()
        objects[r0 : r0 + kh, c0 : c0 + kw] |= k.core
        self.set_state(objects)

    # -- the query ---------------------------------------------------------------------------------------------
    def valid_range(self, k: Kernel) -> tuple[int, int, int, int] | None:
        """Top-left offsets (r_lo, r_hi, c_lo, c_hi), half-open, where the kernel lies inside the padded grid
        and its core's bounding box inside the usable floor's bounding box; None if there are none."""
        kh, kw = k.shape
        gh, gw = self.grid_shape
        bc0, bc1, br0, br1 = k.bbox
        uc0, uc1, ur0, ur1 = self.usable_box
        r_lo, r_hi = max(0, ur0 - br0), min(gh - kh, ur1 - br1) + 1
        c_lo, c_hi = max(0, uc0 - bc0), min(gw - kw, uc1 - bc1) + 1
        if r_hi <= r_lo or c_hi <= c_lo:
            return None
        return r_lo, r_hi, c_lo, c_hi

    def counts(self, k: Kernel) -> tuple[np.ndarray, int, int] | None:
        """Collision counts (float32 (nr, nc), integers up to DFT rounding) over the valid range, with offsets."""
        if self._obj_spec is None:
            self.set_state(np.zeros(self.tray.shape, dtype=bool))
        rng = self.valid_range(k)
        if rng is None:
            return None
        r_lo, r_hi, c_lo, c_hi = rng
        self.queries += 1
        if self._earlier_spec is None or k.fingers is None:
            part = "hit" if self._earlier is None else "body"
            prod = cv2.mulSpectrums(self._obj_spec, self._kspec(k, part), 0, conjB=True)
        else:
            prod = cv2.mulSpectrums(self._obj_spec, self._kspec(k, "body"), 0, conjB=True)
            prod += cv2.mulSpectrums(self._earlier_spec, self._kspec(k, "fingers"), 0, conjB=True)
        if self._core_spec is not None:
            prod += cv2.mulSpectrums(self._core_spec, self._kspec(k, "core"), 0, conjB=True)
        corr = cv2.dft(prod, flags=cv2.DFT_INVERSE | cv2.DFT_REAL_OUTPUT | cv2.DFT_SCALE)
        return corr[r_lo:r_hi, c_lo:c_hi], r_lo, c_lo

    def feasible(self, k: Kernel) -> Feasible:
        """Every position where kernel ``k`` fits on the tray as it is now."""
        res = self.counts(k)
        if res is None:
            return Feasible(k, np.zeros((0, 0), dtype=bool), 0, 0)
        corr, r_lo, c_lo = res
        return Feasible(k, corr < 0.5, r_lo, c_lo)

    def fits_at(self, k: Kernel, r0: int, c0: int) -> bool:
        """Direct AND test of one position (padded top-left (r0, c0)): the definition the DFT must match."""
        kh, kw = k.shape
        gh, gw = self.grid_shape
        if r0 < 0 or c0 < 0 or r0 + kh > gh or c0 + kw > gw:
            return False
        win = (slice(r0, r0 + kh), slice(c0, c0 + kw))
        if (self.walls[win] & k.core).any():
            return False
        if self._earlier is None:
            return not (self._body_blockers[win] & k.hit).any()
        if (self._body_blockers[win] & k.body).any():
            return False
        return k.fingers is None or not (self._earlier[win] & k.fingers).any()

    # -- grid <-> tray frame -------------------------------------------------------------------------------
    def pose_mm(self, k: Kernel, r0: int, c0: int) -> tuple[float, float]:
        """Tray-frame centroid position (x_mm, y_mm) of kernel ``k`` at padded top-left (r0, c0)."""
        x, y = self.tray.grid_to_mm(c0 - self.pad + k.cx, r0 - self.pad + k.cy)
        return float(x), float(y)


def naive_feasible(engine: FeasibilityEngine, k: Kernel) -> np.ndarray:
    """The paper's sliding-window AND scan over every position of the valid range (slow; the reference)."""
    rng = engine.valid_range(k)
    if rng is None:
        return np.zeros((0, 0), dtype=bool)
    r_lo, r_hi, c_lo, c_hi = rng
    out = np.zeros((r_hi - r_lo, c_hi - c_lo), dtype=bool)
    for r in range(r_lo, r_hi):
        for c in range(c_lo, c_hi):
            out[r - r_lo, c - c_lo] = engine.fits_at(k, r, c)
    return out


def exact_ok(engine: FeasibilityEngine, layout: Layout, order: Sequence[int]) -> bool:
    """Whether ``layout`` (padded cells of ``engine``, the full tray) is feasible in execution ``order``: each
    object, in turn, where :meth:`FeasibilityEngine.fits_at` accepts it with the earlier ones drawn (fingers
    included); False when a kernel does not fit in the engine's padding."""
    tray = engine.tray
    objects = engine.padded(tray.occupied_grid())
    if engine.pad < max((max(k.bbox[0], k.shape[1] - k.bbox[1], k.bbox[2], k.shape[0] - k.bbox[3])
                         for k in (v.kernel for _, v in layout.placed())), default=0):
        return False
    for i in order:
        v = layout[i]
        if v is None:
            continue
        engine.set_state(objects)
        if not engine.fits_at(v.kernel, v.r0, v.c0):
            return False
        objects = objects.copy()
        objects[v.window] |= v.kernel.core
    return True


def direct_ok(engine: FeasibilityEngine, layout: Layout, order: Sequence[int]) -> bool:
    """Whether ``layout`` is feasible on ``engine``'s full padded grid in execution ``order``, by the engine's
    own definition (:meth:`FeasibilityEngine.fits_at`: the core on the usable floor, the hit zone off the
    pre-occupied floor and every object executed earlier), with direct AND tests only (no DFT)."""
    objects = engine.padded(engine.tray.occupied_grid())
    gh, gw = engine.grid_shape
    for i in order:
        v = layout[i]
        if v is None:
            continue
        kern = v.kernel
        kh, kw = kern.shape
        if v.r0 < 0 or v.c0 < 0 or v.r0 + kh > gh or v.c0 + kw > gw:
            return False
        win = v.window
        if (engine.walls[win] & kern.core).any() or (objects[win] & kern.hit).any():
            return False
        objects[win] |= kern.core
    return True
