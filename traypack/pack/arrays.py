"""Small array helpers shared by the planner's hot loops."""

from __future__ import annotations

import numpy as np


def nonzero2d(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) int64 indices of the non-zero cells of a 2-D array, row-major like ``np.nonzero``
    (several times faster than ``np.nonzero`` on 2-D arrays: one flat scan and a divmod)."""
    flat = np.flatnonzero(a)
    return np.divmod(flat, a.shape[1])
