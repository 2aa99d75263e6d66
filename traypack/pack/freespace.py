"""Free-space measures of a tray grid: the largest empty axis-aligned rectangle."""

from __future__ import annotations

import numpy as np


def largest_free_rect(free: np.ndarray) -> tuple[int, int, int, int]:
    """Largest axis-aligned all-True rectangle of a bool grid (rows, cols).

    Returns (row0, col0, n_rows, n_cols) (zeros when nothing is free). The maximal-rectangle dynamic
    programme (heights, left and right bounds per row), vectorised along each row: O(rows * cols).
    """
    rows, cols = free.shape
    height = np.zeros(cols, dtype=np.int64)
    left = np.zeros(cols, dtype=np.int64)
    right = np.full(cols, cols, dtype=np.int64)
    idx = np.arange(cols)
    best = (0, 0, 0, 0)
    best_area = 0
    for r in range(rows):
        f = free[r]
        height = np.where(f, height + 1, 0)
        cur_left = np.maximum.accumulate(np.where(~f, idx + 1, 0))
        left = np.where(f, np.maximum(left, cur_left), 0)
        cur_right = np.minimum.accumulate(np.where(~f, idx, cols)[::-1])[::-1]
        right = np.where(f, np.minimum(right, cur_right), cols)
        area = (right - left) * height
        j = int(np.argmax(area))
        if area[j] > best_area:
            best_area = int(area[j])
            best = (r - int(height[j]) + 1, int(left[j]), int(height[j]), int(right[j] - left[j]))
    return best
