"""Keep-out floor: parts of the tray floor no object may cover, such as the tray's own ArUco markers.

A :class:`KeepOut` is a convex polygon in the tray frame (mm; ../shared/DESIGN.md). On the planning grid it takes
every cell whose centre lies within ``KEEPOUT_GROW_CELLS`` cells of the polygon along x and y
(:func:`keepout_cells`): a footprint's cells never lie there, and since a footprint's outline (the union of its
mask pixels) reaches less than that beyond the centres of the cells it covers, the footprint itself never reaches
the polygon either. Markers become keep-outs through
:meth:`traypack.frames.calibration.TrayCalibration.keepouts` (the marker square grown by its quiet zone).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from traypack.errors import BadInput

#: how far (in cells, along x and y) from a keep-out a cell centre is still taken by it: a footprint's outline
#: reaches up to about 1.46 cells beyond the centres of the cells it covers (mask pixels at any yaw)
KEEPOUT_GROW_CELLS = 1.5


@dataclass(frozen=True)
class KeepOut:
    """A convex polygon of floor no footprint may cover.

    Attributes:
        label: what it is, e.g. ``"marker 0"``.
        polygon_mm: float64 (k, 2), vertices in the tray frame (mm), in order (either winding).
    """

    label: str
    polygon_mm: np.ndarray

    def __post_init__(self) -> None:
        p = np.asarray(self.polygon_mm, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3 or not np.isfinite(p).all():
            raise BadInput(f"keep-out {self.label!r} is not a polygon of 3 or more finite (x, y) points",
                           "give its corners in mm in the tray frame")
        if np.abs(p).max() > 1e6:
            raise BadInput(f"keep-out {self.label!r} lies more than 1 km from the tray", "give its corners in mm")
        object.__setattr__(self, "polygon_mm", p)

    def to_json(self) -> dict[str, Any]:
        """``{"label", "polygon_mm": [[x, y], ...]}``: vertices in the tray frame, mm (a plan's ``tray.keepouts``)."""
        return {"label": self.label, "polygon_mm": [[round(float(x), 4), round(float(y), 4)] for x, y in self.polygon_mm]}

    @classmethod
    def from_json(cls, d: Any) -> KeepOut:
        """The keep-out of :meth:`to_json`'s object (vertices in the tray frame, mm); a malformed one is BadInput."""
        if not isinstance(d, dict) or "polygon_mm" not in d:
            raise BadInput("a keep-out in the plan has no polygon_mm", "pass a plan.json written by `traypack pack`")
        try:
            poly = np.array(d["polygon_mm"], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise BadInput("a keep-out polygon in the plan is not a list of (x, y) numbers",
                           "pass a plan.json written by `traypack pack`") from exc
        return cls(str(d.get("label", "keep-out")), poly)


def _project(poly: np.ndarray, axis: np.ndarray) -> tuple[float, float]:
    v = poly @ axis
    return float(v.min()), float(v.max())


def keepout_cells(keepouts: Sequence[KeepOut], shape: tuple[int, int], mm_per_px: float, width_mm: float) -> np.ndarray:
    """Bool grid (rows, cols) of the tray grid (cell (r, c) covers x in [c, c + 1) * res, y in [width - (r + 1) *
    res, width - r * res)): True where the square of half-side ``KEEPOUT_GROW_CELLS`` cells around the cell's centre
    meets a keep-out polygon (separating-axis test, exact for convex polygons)."""
    rows, cols = shape
    out = np.zeros(shape, dtype=bool)
    res = float(mm_per_px)
    half = KEEPOUT_GROW_CELLS * res
    for k in keepouts:
        p = k.polygon_mm
        x0, y0 = p.min(axis=0) - half
        x1, y1 = p.max(axis=0) + half
        c0, c1 = max(0, int(np.floor(x0 / res))), min(cols, int(np.ceil(x1 / res)) + 1)
        r0, r1 = max(0, int(np.floor((width_mm - y1) / res))), min(rows, int(np.ceil((width_mm - y0) / res)) + 1)
        if c1 <= c0 or r1 <= r0:
            continue
        cx = (np.arange(c0, c1) + 0.5) * res
        cy = width_mm - (np.arange(r0, r1) + 0.5) * res
        X, Y = np.meshgrid(cx, cy)
        # the boxes' axes: the box overlaps the polygon's bounding interval on x and on y
        hit = (X + half > p[:, 0].min()) & (X - half < p[:, 0].max()) & (Y + half > p[:, 1].min()) & (Y - half < p[:, 1].max())
        # the polygon's edge normals
        for i in range(len(p)):
            e = p[(i + 1) % len(p)] - p[i]
            nrm = np.array([-e[1], e[0]])
            ln = float(np.hypot(*nrm))
            if ln < 1e-12:
                continue
            nrm /= ln
            lo, hi = _project(p, nrm)
            c = X * nrm[0] + Y * nrm[1]
            r = half * (abs(nrm[0]) + abs(nrm[1]))
            hit &= (c + r > lo) & (c - r < hi)
        out[r0:r1, c0:c1] |= hit
    return out
