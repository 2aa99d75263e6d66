"""Camera extrinsics ``T_base_camera`` from YAML/JSON or from the text `tf2_echo` prints.

Accepted forms (translation in metres, quaternion x, y, z, w):

- ``{translation: [x, y, z], rotation: [x, y, z, w]}`` (lists or ``{x: .., y: .., z: .., w: ..}`` mappings;
  ``quaternion`` / ``orientation`` also name the rotation, ``position`` the translation);
- geometry_msgs/TransformStamped: ``{header: {frame_id}, child_frame_id, transform: {translation, rotation}}``;
- ``{matrix: [[...4x4...]]}`` (or 16 numbers row by row);
- the output of ``tf2_echo base_footprint head_rgbd_sensor_rgb_frame`` saved to a file (the last
  ``Translation: [..]`` / ``Quaternion [..]`` pair is taken).

Optional ``frame_id`` (default ``base_footprint``) and ``child_frame_id`` name the two frames.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from traypack.errors import BadInput
from traypack.inputs.documents import parse_json, parse_yaml
from traypack.inputs.text import read_text
from traypack.frames.transforms import T_from_position_quaternion, check_rigid

DEFAULT_BASE_FRAME = "base_footprint"
FIX = "give translation [x, y, z] m and rotation [x, y, z, w], a 4x4 matrix, or tf2_echo output (docs/frames.md)"


@dataclass(frozen=True)
class Extrinsics:
    """``T_base_camera`` (4, 4) float64 metres: maps camera-frame points into ``frame_id``."""

    T_base_camera: np.ndarray
    frame_id: str = DEFAULT_BASE_FRAME
    child_frame_id: str = "camera"
    source: str = ""


def _xyz(v: Any, keys: str, what: str, src: str) -> list[float]:
    if isinstance(v, dict):
        try:
            return [float(v[k]) for k in keys]
        except (KeyError, TypeError, ValueError) as exc:
            raise BadInput(f"{src}: {what} needs {', '.join(keys)}", FIX) from exc
    try:
        out = [float(x) for x in v]
    except (TypeError, ValueError) as exc:
        raise BadInput(f"{src}: {what} is not a list of numbers", FIX) from exc
    if len(out) != len(keys):
        raise BadInput(f"{src}: {what} has {len(out)} numbers, expected {len(keys)}", FIX)
    return out


def parse_extrinsics(doc: Any, src: str = "extrinsics") -> Extrinsics:
    """Extrinsics from a parsed YAML/JSON mapping (see the module docstring)."""
    if not isinstance(doc, dict):
        raise BadInput(f"{src} is not a mapping", FIX)
    frame = str(doc.get("frame_id") or (doc.get("header") or {}).get("frame_id") or doc.get("parent_frame") or DEFAULT_BASE_FRAME)
    child = str(doc.get("child_frame_id") or doc.get("child_frame") or "camera")
    body = doc.get("transform", doc.get("pose", doc))
    if not isinstance(body, dict):
        raise BadInput(f"{src}: transform is not a mapping", FIX)
    if "matrix" in body or "T" in body:
        try:
            M = np.asarray(body.get("matrix", body.get("T")), float)
        except (TypeError, ValueError) as exc:
            raise BadInput(f"{src}: matrix is not a 4x4 list of numbers", FIX) from exc
        T = check_rigid(M, f"{src}: matrix")
        return Extrinsics(T, frame, child, src)
    t = next((body[k] for k in ("translation", "position") if k in body), None)
    q = next((body[k] for k in ("rotation", "quaternion", "orientation") if k in body), None)
    if t is None or q is None:
        raise BadInput(f"{src} has no translation and rotation", FIX)
    try:
        T = T_from_position_quaternion(_xyz(t, "xyz", "translation", src), _xyz(q, "xyzw", "rotation", src))
    except BadInput as exc:
        raise BadInput(f"{src}: {exc.problem}", FIX) from exc
    return Extrinsics(T, frame, child, src)


_TF_T = re.compile(r"Translation:\s*\[([^\]]+)\]")
_TF_Q = re.compile(r"Quaternion[^\[\n]*\[([^\]]+)\]")


def read_extrinsics(path: str | Path) -> Extrinsics:
    """Read ``T_base_camera`` from a YAML/JSON file or saved tf2_echo output; bad input when unreadable."""
    p = Path(path)
    src = str(p)
    text = read_text(p, f"extrinsics file {p}", FIX)
    ts, qs = _TF_T.findall(text), _TF_Q.findall(text)
    if ts and qs:
        try:
            t = [float(x) for x in ts[-1].split(",")]
            q = [float(x) for x in qs[-1].split(",")]
        except ValueError as exc:
            raise BadInput(f"{src}: tf2_echo numbers are unreadable", FIX) from exc
        return Extrinsics(T_from_position_quaternion(_xyz(t, "xyz", "translation", src), _xyz(q, "xyzw", "rotation", src)),
                          DEFAULT_BASE_FRAME, "camera", src)
    doc = parse_json(text, src, FIX) if p.suffix.lower() == ".json" else parse_yaml(text, src, FIX)
    return parse_extrinsics(doc, src)
