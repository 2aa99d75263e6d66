"""Rotations that give the same bits on every CPU.

numpy's vectorised cos/sin and its BLAS-backed matrix products may differ in the last bit between CPUs (their SIMD
paths: AVX-512 uses other approximations than AVX2), and one bit can move a raster cell or a canvas size that
sits on a boundary tie: every kernel, plan and golden file would then depend on the machine. These helpers use
the C library's scalar cos/sin rounded to 12 decimals and elementwise products (correctly rounded IEEE
arithmetic, no fused multiply-add), so a plan depends on its inputs alone.
"""

from __future__ import annotations

import math

import numpy as np


def cos_sin(angle_deg: float) -> tuple[float, float]:
    """(cos, sin) of an angle in degrees, rounded to 12 decimals (so 90 degrees gives exactly (0, 1)): the same on
    every machine."""
    a = math.radians(float(angle_deg) % 360.0)
    return round(math.cos(a), 12) + 0.0, round(math.sin(a), 12) + 0.0


def rotate(pts: np.ndarray, angle_deg: float) -> np.ndarray:
    """Points (..., 2) rotated counter-clockwise by ``angle_deg`` about the origin, with elementwise products
    (no BLAS, so no CPU-dependent rounding), float64."""
    c, s = cos_sin(angle_deg)
    pts = np.asarray(pts, dtype=np.float64)
    x, y = pts[..., 0], pts[..., 1]
    out = np.empty(pts.shape)
    out[..., 0] = c * x - s * y
    out[..., 1] = s * x + c * y
    return out
