"""The plan as a visualization_msgs/MarkerArray for RViz, in the tray frame.

Per placed object: its footprint outline on the tray floor and at its height (``LINE_STRIP``, from the
mask's outer contour placed as DESIGN.md says, :func:`traypack.frames.overlay.footprint_outline_tray_mm`) and
a label ``step: name``; plus the tray's inner outline. Colours: green for the objects still to place, grey for
those observed on the tray. The first marker deletes the previous array (``DELETEALL``).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from typing import Any

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from traypack.footprint import Footprint
from traypack.frames.overlay import footprint_outline_tray_mm
from traypack.plan import Plan

TO_PLACE_RGBA = (0.1, 0.85, 0.2, 1.0)
ON_TRAY_RGBA = (0.6, 0.6, 0.6, 1.0)
TRAY_RGBA = (1.0, 0.85, 0.0, 1.0)
LINE_M = 0.003  # line width, m
TEXT_M = 0.02  # label height, m


def _marker(ns: str, mid: int, kind: int, frame: str, stamp: Any, rgba: tuple[float, float, float, float]) -> Marker:
    m = Marker()
    m.header.frame_id, m.header.stamp = frame, stamp
    m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.color = ColorRGBA(*rgba)
    m.frame_locked = True
    return m


def _strip(ns: str, mid: int, frame: str, stamp: Any, xy_mm: np.ndarray, z_m: float,
           rgba: tuple[float, float, float, float]) -> Marker:
    m = _marker(ns, mid, Marker.LINE_STRIP, frame, stamp, rgba)
    m.scale.x = LINE_M
    closed = np.vstack([xy_mm, xy_mm[:1]]) / 1000.0
    m.points = [Point(float(x), float(y), z_m) for x, y in closed]
    return m


def footprint_markers(plan: Plan, footprints: Mapping[str, Footprint], tray_frame: str, stamp: Any,
                      on_tray: Collection[str] = ()) -> MarkerArray:
    """The MarkerArray of ``plan`` in ``tray_frame`` (metres); ``on_tray`` names the objects already there."""
    out = MarkerArray()
    clear = Marker()
    clear.action = Marker.DELETEALL
    clear.header.frame_id = tray_frame
    out.markers.append(clear)
    L, W = float(plan.tray["length_mm"]), float(plan.tray["width_mm"])
    out.markers.append(_strip("tray", 0, tray_frame, stamp, np.array([[0, 0], [L, 0], [L, W], [0, W]], float), 0.0,
                              TRAY_RGBA))
    n = 0
    for p in plan.placed:
        fp = footprints.get(p.name)
        rgba = ON_TRAY_RGBA if p.name in on_tray else TO_PLACE_RGBA
        h = p.height_mm / 1000.0
        if fp is not None:
            for c in footprint_outline_tray_mm(fp, p):
                if len(c) >= 2:
                    out.markers.append(_strip("footprints", n, tray_frame, stamp, c, 0.0, rgba))
                    out.markers.append(_strip("tops", n, tray_frame, stamp, c, h, rgba))
                    n += 1
        label = _marker("labels", int(p.step or 0), Marker.TEXT_VIEW_FACING, tray_frame, stamp, rgba)
        assert p.x_mm is not None and p.y_mm is not None
        label.pose.position.x, label.pose.position.y, label.pose.position.z = p.x_mm / 1000, p.y_mm / 1000, h + 0.02
        label.scale.z = TEXT_M
        label.text = f"{p.step}: {p.name}"
        out.markers.append(label)
    return out
