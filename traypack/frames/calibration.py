"""Tray calibration: which ArUco markers sit where on the tray, read from a YAML file (docs/frames.md).

Format (lengths in millimetres, angles in degrees; marker poses in the tray frame of ../shared/DESIGN.md)::

    schema: traypack.tray/1          # optional
    tray: {length_mm: 370, width_mm: 290}
    dictionary: DICT_6X6_250         # or a dictionary YAML path, relative to this file
    marker_size_mm: 100              # black square side, default for every marker
    quiet_zone_mm: 10                # optional: white border kept free around every marker (default 10)
    markers:
      - id: 0
        position_mm: [185, -70, 0]   # marker centre in the tray frame
        yaw_deg: 0                   # about the tray's z; or rpy_deg: [r, p, y]; or quaternion_xyzw
        size_mm: 100                 # optional, overrides marker_size_mm
        quiet_zone_mm: 12            # optional, overrides quiet_zone_mm
    corner_refinement: apriltag      # optional: none | subpix | contour | apriltag
    max_reprojection_px: 2.0         # optional refusal threshold

Marker frame (OpenCV's): origin at the marker centre, x towards the right edge of the printed marker, y towards
its top edge, z out of the printed face. A marker lying flat on the tray with yaw 0 has its top edge towards +y.

A marker whose square, grown by its quiet zone, meets the tray floor is floor no object may cover
(:meth:`TrayCalibration.keepouts`): `pack --tray tray.yml` plans around it, so the robot never buries its own
reference. :meth:`TrayCalibration.sha256` identifies the calibration's geometry; plans record it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from traypack.errors import BadInput
from traypack.frames.markers import check_marker_id, load_dictionary
from traypack.inputs.documents import read_yaml
from traypack.inputs.sizing import MAX_TRAY_MM
from traypack.frames.transforms import apply_T, make_T

SCHEMA = "traypack.tray/1"
REFINEMENTS = ("none", "subpix", "contour", "apriltag")
#: default white border kept free around each marker (mm): the margin `traypack marker` prints
DEFAULT_QUIET_ZONE_MM = 10.0
#: a marker within this distance of the floor plane (mm) lies on the floor
FLOOR_PLANE_TOLERANCE_MM = 5.0
MAX_ANGLE_DEG = 720.0  # largest |angle| of a marker's yaw or roll/pitch/yaw, degrees


@dataclass(frozen=True)
class MarkerSpec:
    """One marker of the tray target: its id, black-square side (mm) and pose ``T_tray_marker`` (4x4, metres)."""

    id: int
    size_mm: float
    T_tray_marker: np.ndarray
    quiet_zone_mm: float = DEFAULT_QUIET_ZONE_MM

    def corners_marker(self) -> np.ndarray:
        """Corners (4, 3) float64 metres in the marker frame, in ArUco's order TL, TR, BR, BL (IPPE_SQUARE)."""
        h = self.size_mm / 2000.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def corners_tray(self) -> np.ndarray:
        """The same corners (4, 3) float64 in metres in the tray frame."""
        return apply_T(self.T_tray_marker, self.corners_marker())

    def keepout_corners_tray(self) -> np.ndarray:
        """Corners (4, 3) float64 metres in the tray frame of the square grown by the quiet zone."""
        h = (self.size_mm / 2 + self.quiet_zone_mm) / 1000.0
        sq = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        return apply_T(self.T_tray_marker, sq)


@dataclass
class TrayCalibration:
    """The tray target: dictionary, markers with their poses in the tray frame, and the tray's inner size (mm)."""

    length_mm: float
    width_mm: float
    dictionary_spec: str
    markers: list[MarkerSpec]
    corner_refinement: str = "apriltag"
    max_reprojection_px: float = 2.0
    source: str = ""
    base_dir: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def dictionary(self) -> cv2.aruco.Dictionary:
        """The OpenCV dictionary object."""
        return load_dictionary(self.dictionary_spec, self.base_dir)

    def marker(self, marker_id: int) -> MarkerSpec | None:
        """The marker with this id, or None."""
        return next((m for m in self.markers if m.id == marker_id), None)

    @property
    def ids(self) -> list[int]:
        return [m.id for m in self.markers]

    def tray_corners_m(self) -> np.ndarray:
        """Inner corners of the tray floor (4, 3) float64 metres in the tray frame: (0,0), (L,0), (L,W), (0,W)."""
        L, W = self.length_mm / 1000.0, self.width_mm / 1000.0
        return np.array([[0, 0, 0], [L, 0, 0], [L, W, 0], [0, W, 0]], float)

    def keepouts(self) -> list[Any]:
        """The floor the markers take: for every marker within ``FLOOR_PLANE_TOLERANCE_MM`` of the floor plane
        whose square grown by its quiet zone meets the floor rectangle, that grown square projected onto the
        floor, as a :class:`traypack.keepout.KeepOut` (tray frame, mm)."""
        from traypack.keepout import KeepOut

        out = []
        for m in self.markers:
            c = m.keepout_corners_tray() * 1000.0
            if np.abs(c[:, 2]).min() > FLOOR_PLANE_TOLERANCE_MM:
                continue
            xy = c[:, :2]
            if xy[:, 0].max() <= 0 or xy[:, 0].min() >= self.length_mm or xy[:, 1].max() <= 0 or \
                    xy[:, 1].min() >= self.width_mm:
                continue
            if not _meets_rect(xy, self.length_mm, self.width_mm):
                continue
            out.append(KeepOut(f"marker {m.id}", xy))
        return out

    def sha256(self) -> str:
        """sha256 (hex) of the calibration's geometry: tray size, dictionary (a dictionary file by its content),
        every marker's id, size, pose and quiet zone. Detection settings (corner refinement, reprojection
        threshold) and the file's formatting do not change it."""
        dict_id: Any = self.dictionary_spec
        if self.base_dir is not None:
            p = Path(self.dictionary_spec)
            p = p if p.is_absolute() else self.base_dir / p
            if p.is_file():
                dict_id = {"file_sha256": hashlib.sha256(p.read_bytes()).hexdigest()}
        doc = {"schema": SCHEMA, "tray_mm": [round(self.length_mm, 6), round(self.width_mm, 6)], "dictionary": dict_id,
               "markers": [{"id": m.id, "size_mm": round(m.size_mm, 6), "quiet_zone_mm": round(m.quiet_zone_mm, 6),
                            "T_tray_marker": [round(float(v), 9) + 0.0 for v in m.T_tray_marker[:3, :].ravel()]}
                           for m in sorted(self.markers, key=lambda m: m.id)]}
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()

    def coplanar(self) -> bool:
        """True when every marker lies in the tray plane z = 0 facing up (a flat sheet)."""
        return all(abs(m.T_tray_marker[2, 3]) < 1e-6 and m.T_tray_marker[2, 2] > 1 - 1e-9 for m in self.markers)

    def to_yaml(self) -> str:
        """This calibration as YAML text in the documented format (yaw-only markers written with yaw_deg)."""
        ms = []
        for m in self.markers:
            R = Rotation.from_matrix(m.T_tray_marker[:3, :3])
            d: dict[str, Any] = {"id": m.id, "position_mm": [round(float(v) * 1000, 6) for v in m.T_tray_marker[:3, 3]]}
            if abs(m.T_tray_marker[2, 2] - 1) < 1e-12:
                d["yaw_deg"] = round(float(R.as_euler("xyz", degrees=True)[2]), 9)
            else:
                d["quaternion_xyzw"] = [round(float(v), 12) for v in R.as_quat()]
            d["size_mm"] = m.size_mm
            d["quiet_zone_mm"] = m.quiet_zone_mm
            ms.append(d)
        doc = {"schema": SCHEMA, "tray": {"length_mm": self.length_mm, "width_mm": self.width_mm},
               "dictionary": self.dictionary_spec, "markers": ms, "corner_refinement": self.corner_refinement,
               "max_reprojection_px": self.max_reprojection_px}
        return yaml.safe_dump(doc, sort_keys=False)


def _num(v: Any, what: str, src: str) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError) as exc:
        raise BadInput(f"{src}: {what} is not a number ({v!r})", "fix the tray calibration YAML") from exc
    if not np.isfinite(f):
        raise BadInput(f"{src}: {what} is not finite", "fix the tray calibration YAML")
    return f


def _vec(v: Any, n: int, what: str, src: str) -> list[float]:
    if not isinstance(v, list | tuple) or len(v) != n:
        raise BadInput(f"{src}: {what} must be a list of {n} numbers", "fix the tray calibration YAML")
    return [_num(x, what, src) for x in v]


def _angles(v: list[float], what: str, src: str) -> list[float]:
    if max(abs(a) for a in v) > MAX_ANGLE_DEG:
        raise BadInput(f"{src}: {what} {v} is beyond +-{MAX_ANGLE_DEG:g} degrees", "give angles in degrees")
    return v


def _marker_rotation(m: dict[str, Any], src: str) -> Rotation:
    given = [k for k in ("yaw_deg", "rpy_deg", "quaternion_xyzw") if k in m]
    if len(given) > 1:
        raise BadInput(f"{src}: marker {m.get('id')} gives both {given[0]} and {given[1]}", "give one rotation per marker")
    if "rpy_deg" in m:
        return Rotation.from_euler("xyz", _angles(_vec(m["rpy_deg"], 3, "rpy_deg", src), "rpy_deg", src), degrees=True)
    if "quaternion_xyzw" in m:
        q = np.array(_vec(m["quaternion_xyzw"], 4, "quaternion_xyzw", src))
        if abs(np.linalg.norm(q) - 1) > 1e-3:
            raise BadInput(f"{src}: marker {m.get('id')} quaternion is not unit length", "normalise it")
        return Rotation.from_quat(q)
    return Rotation.from_euler("z", _angles([_num(m.get("yaw_deg", 0.0), "yaw_deg", src)], "yaw_deg", src)[0], degrees=True)


def parse_tray_calibration(doc: Any, source: str = "tray calibration", base_dir: Path | None = None) -> TrayCalibration:
    """Build a TrayCalibration from the parsed YAML mapping ``doc`` (see the module docstring)."""
    src = source
    if not isinstance(doc, dict):
        raise BadInput(f"{src} is not a YAML mapping", "see docs/frames.md for the tray calibration format")
    if doc.get("schema", SCHEMA) != SCHEMA:
        raise BadInput(f"{src}: schema {doc.get('schema')!r} is not {SCHEMA!r}", "see docs/frames.md")
    tray = doc.get("tray")
    if not isinstance(tray, dict) or "length_mm" not in tray or "width_mm" not in tray:
        raise BadInput(f"{src} has no tray: {{length_mm, width_mm}}", "add the tray's inner size in mm")
    L, W = _num(tray["length_mm"], "tray.length_mm", src), _num(tray["width_mm"], "tray.width_mm", src)
    if not (0 < L <= MAX_TRAY_MM and 0 < W <= MAX_TRAY_MM):
        raise BadInput(f"{src}: tray size must be more than 0 and at most {MAX_TRAY_MM:g} mm", "give the inner size in mm")
    if "dictionary" not in doc:
        raise BadInput(f"{src} names no dictionary", "add e.g. dictionary: DICT_6X6_250")
    dict_spec = str(doc["dictionary"])
    default_size = doc.get("marker_size_mm")
    default_quiet = _num(doc.get("quiet_zone_mm", DEFAULT_QUIET_ZONE_MM), "quiet_zone_mm", src)
    if not 0 <= default_quiet <= 1000:
        raise BadInput(f"{src}: quiet_zone_mm must be 0..1000 mm", "give the white border around the markers in mm")
    raw = doc.get("markers")
    if not isinstance(raw, list) or not raw:
        raise BadInput(f"{src} lists no markers", "add markers: [{id, position_mm, yaw_deg}]")
    d = load_dictionary(dict_spec, base_dir)
    markers: list[MarkerSpec] = []
    for m in raw:
        if not isinstance(m, dict) or "id" not in m:
            raise BadInput(f"{src}: every marker needs an id", "fix the tray calibration YAML")
        mid = int(_num(m["id"], "id", src))
        check_marker_id(d, mid)
        if any(x.id == mid for x in markers):
            raise BadInput(f"{src}: marker id {mid} is listed twice", "give each marker once")
        size = m.get("size_mm", default_size)
        if size is None:
            raise BadInput(f"{src}: marker {mid} has no size_mm and there is no marker_size_mm", "add the side length")
        size_f = _num(size, "size_mm", src)
        if not 0 < size_f <= MAX_TRAY_MM:
            raise BadInput(f"{src}: marker {mid} size must be more than 0 and at most {MAX_TRAY_MM:g} mm",
                           "give the black square's side in mm")
        pos = np.array(_vec(m.get("position_mm", [0, 0, 0]), 3, "position_mm", src)) / 1000.0
        if np.abs(pos).max() * 1000 > 2 * MAX_TRAY_MM:
            raise BadInput(f"{src}: marker {mid} lies {np.abs(pos).max():.3g} m from the tray origin",
                           "give position_mm in millimetres, near the tray")
        quiet = _num(m.get("quiet_zone_mm", default_quiet), "quiet_zone_mm", src)
        if not 0 <= quiet <= 1000:
            raise BadInput(f"{src}: marker {mid} quiet_zone_mm must be 0..1000 mm", "give the white border in mm")
        markers.append(MarkerSpec(mid, size_f, make_T(_marker_rotation(m, src), pos), quiet))
    ref = str(doc.get("corner_refinement", "apriltag")).lower()
    if ref not in REFINEMENTS:
        raise BadInput(f"{src}: corner_refinement {ref!r} is unknown", f"use one of {', '.join(REFINEMENTS)}")
    thr = _num(doc.get("max_reprojection_px", 2.0), "max_reprojection_px", src)
    if not 0 < thr <= 1000:
        raise BadInput(f"{src}: max_reprojection_px must be more than 0 and at most 1000",
                       "give the refusal threshold in pixels, e.g. 2")
    known = {"schema", "tray", "dictionary", "marker_size_mm", "quiet_zone_mm", "markers", "corner_refinement",
             "max_reprojection_px"}
    return TrayCalibration(L, W, dict_spec, markers, ref, thr, source, base_dir,
                           {k: v for k, v in doc.items() if k not in known})


def _meets_rect(xy: np.ndarray, length: float, width: float) -> bool:
    """Whether the convex quad ``xy`` (4, 2) mm meets the rectangle [0, length] x [0, width] with some area
    (separating axes: the rectangle's two and the quad's edge normals)."""
    rect = np.array([[0.0, 0.0], [length, 0.0], [length, width], [0.0, width]])
    axes = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    for i in range(4):
        e = xy[(i + 1) % 4] - xy[i]
        if np.hypot(*e) > 1e-12:
            axes.append(np.array([-e[1], e[0]]) / np.hypot(*e))
    for a in axes:
        p, q = xy @ a, rect @ a
        if p.max() <= q.min() + 1e-9 or q.max() <= p.min() + 1e-9:
            return False
    return True


def read_tray_calibration(path: str | Path) -> TrayCalibration:
    """Read a tray calibration YAML file; a missing or malformed file is bad input."""
    p = Path(path)
    doc = read_yaml(p, "tray calibration", "write one as docs/frames.md describes", "fix the tray calibration YAML")
    return parse_tray_calibration(doc, str(p), p.parent.resolve())


def single_marker_tray(marker_id: int = 0, size_mm: float = 100.0, length_mm: float = 370.0, width_mm: float = 290.0,
                       dictionary: str = "DICT_6X6_250", gap_mm: float = 20.0) -> TrayCalibration:
    """A flat target with one marker centred in front of the tray's near long edge (y < 0), top edge towards +y."""
    pos = (length_mm / 2, -(gap_mm + size_mm / 2), 0.0)
    return TrayCalibration(length_mm, width_mm, dictionary, [MarkerSpec(marker_id, size_mm, make_T(None, np.array(pos) / 1000))])


def four_marker_tray(ids: tuple[int, int, int, int] = (0, 1, 2, 3), size_mm: float = 100.0, length_mm: float = 370.0,
                     width_mm: float = 290.0, dictionary: str = "DICT_6X6_250", gap_mm: float = 20.0) -> TrayCalibration:
    """A flat target with one marker just outside each inner corner of the tray (diagonally), all facing up."""
    o = gap_mm + size_mm / 2
    centres = [(-o, -o), (length_mm + o, -o), (length_mm + o, width_mm + o), (-o, width_mm + o)]
    ms = [MarkerSpec(i, size_mm, make_T(None, (x / 1000, y / 1000, 0.0))) for i, (x, y) in zip(ids, centres, strict=True)]
    return TrayCalibration(length_mm, width_mm, dictionary, ms)
