"""Real DFT spectra of grids and kernels, as the feasibility engines correlate them.

Spectra use OpenCV's packed real format (CCS), float32, zero-padded to a DFT shape (rows, cols) chosen with
``cv2.getOptimalDFTSize``; a correlation is ``cv2.mulSpectrums(grid_spec, kernel_spec, 0, conjB=True)`` followed
by one inverse DFT.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

from traypack.pack.raster import Kernel


def real_spectrum(grid: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Spectrum of a bool/float grid (h, w) zero-padded to ``shape`` (h <= rows, w <= cols): float32 CCS."""
    buf = np.zeros(shape, dtype=np.float32)
    buf[: grid.shape[0], : grid.shape[1]] = grid
    return cv2.dft(buf, nonzeroRows=int(grid.shape[0]))


class KernelSpectra:
    """Spectra of kernel parts ("core", "body", "hit", "fingers") at one DFT shape, computed once each.

    ``transform``: applied to the part's bool array before the DFT (a coarse kernel, a contact ring), or None.
    Keyed by kernel identity: the kernels are kept alive so an ``id()`` is never reused for another one.
    ``computed`` counts the spectra computed so far.
    """

    def __init__(self, shape: tuple[int, int], transform: Callable[[np.ndarray], np.ndarray] | None = None) -> None:
        self.shape = shape
        self.transform = transform
        self._cache: dict[tuple[int, str], np.ndarray] = {}
        self._keep: list[Kernel] = []
        self.computed = 0

    def get(self, k: Kernel, part: str) -> np.ndarray:
        key = (id(k), part)
        spec = self._cache.get(key)
        if spec is None:
            a = getattr(k, part)
            spec = real_spectrum(a if self.transform is None else self.transform(a), self.shape)
            self._cache[key] = spec
            self._keep.append(k)
            self.computed += 1
        return spec
