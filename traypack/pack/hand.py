"""The robot hand's finger clearance at the moment of release.

A parallel gripper holds the object across the footprint's narrowest width. At release its two fingers
stand on either side of the object, so free floor is needed there: two rectangles, ``finger_thickness_mm``
deep along the closing direction, just outside the object's extent, and ``finger_width_mm`` wide across it,
centred on the footprint's centroid. The finger zones must not overlap objects already on the tray
(they may reach over the tray wall: the fingers hold the object above the rim). An object whose narrowest
width exceeds ``max_opening_mm`` cannot be held at all.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from traypack.errors import BadInput
from traypack.footprint import Footprint
from traypack.pack.angles import cos_sin


@dataclass(frozen=True)
class Hand:
    """A two-finger hand. Sizes in mm."""

    name: str = "hsr"
    finger_width_mm: float = 40.0
    finger_thickness_mm: float = 20.0
    max_opening_mm: float = 137.0

    def to_json(self) -> dict[str, Any]:
        return {"name": self.name, "finger_width_mm": self.finger_width_mm,
                "finger_thickness_mm": self.finger_thickness_mm, "max_opening_mm": self.max_opening_mm}

    def grasp(self, fp: Footprint) -> tuple[float, np.ndarray | None, str | None]:
        """Where the fingers go for ``fp``, in the footprint's own frame (mm, x right, y up, centroid origin).

        Returns (closing angle deg, finger polygons float64 (2, 4, 2) or None, reason or None). The reason
        is set (and polygons None) when the object is wider than the hand opens.
        """
        width, ang = fp.narrowest_width_mm()
        if width > self.max_opening_mm:
            return ang, None, (f"narrowest width {width:.0f} mm exceeds the hand's maximum opening "
                               f"{self.max_opening_mm:.0f} mm")
        nx, ny = cos_sin(ang)  # closing direction (CPU-independent trig, see cos_sin)
        n = np.array([nx, ny])
        t = np.array([-ny, nx])  # across it
        pts = fp.points_mm()
        half = fp.mm_per_px / 2 * (abs(nx) + abs(ny))  # pixel squares reach this far beyond their centres
        proj = pts[:, 0] * nx + pts[:, 1] * ny  # elementwise, not BLAS: the same bits on every CPU
        lo, hi = proj.min() - half, proj.max() + half
        w2 = self.finger_width_mm / 2
        polys = []
        for start, end in ((hi, hi + self.finger_thickness_mm), (lo - self.finger_thickness_mm, lo)):
            polys.append([start * n - w2 * t, end * n - w2 * t, end * n + w2 * t, start * n + w2 * t])
        return ang, np.array(polys, dtype=np.float64), None


HSR = Hand()
MAX_HAND_MM = 1000.0  # largest finger width, thickness or opening of a custom hand, mm


def parse_hand(text: str | None) -> Hand | None:
    """``none`` -> None, ``hsr`` -> :data:`HSR`, ``W,T,OPEN`` (mm) -> a custom hand."""
    t = "hsr" if text is None else text.strip().lower()
    if t == "none":
        return None
    if t == "hsr":
        return HSR
    m = re.fullmatch(r"([0-9]*\.?[0-9]+),([0-9]*\.?[0-9]+),([0-9]*\.?[0-9]+)", t)
    if m:
        w, th, op = (float(g) for g in m.groups())
        if 0 < min(w, th, op) and max(w, th, op) <= MAX_HAND_MM:
            return Hand("custom", w, th, op)
    raise BadInput(f"unknown hand {text!r}", f"pass --hand none, --hand hsr, or --hand WIDTH,THICKNESS,OPENING in mm (each > 0, <= {MAX_HAND_MM:g})")
