"""Plan -> robot poses: each placed object's pose and the hand's release pose, in the robot (or camera) frame.

- Object frame: origin at the footprint's mask centroid on the tray floor, z along the tray's z (up), x rotated
  ``yaw_deg`` from the tray's x about z; ``T_tray_object`` from the plan's (x_mm, y_mm, yaw_deg).
- Hand target (HSR ``hand_palm_link`` convention: the hand approaches along its own z): above the object origin
  at ``height_mm + clearance_mm``, hand z pointing down onto the tray (-tray z), hand x along the object's x,
  hand y = z cross x (i.e. along the object's -y): ``T_object_hand = Trans(0, 0, h) @ Rot_x(180 deg)``.
- Output poses are geometry_msgs/PoseStamped-shaped: position in metres, orientation as quaternion (x, y, z, w)
  with w >= 0 (REP 103).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from traypack.frames.transforms import T_tray_planar, make_T, position_quaternion
from traypack.plan import Placement, Plan

T_OBJECT_HAND_ROT = make_T(Rotation.from_euler("x", 180, degrees=True))


@dataclass(frozen=True)
class ObjectPose:
    """One placed object: ``T_frame_object`` and ``T_frame_hand`` (4, 4) float64 metres in ``frame_id``."""

    placement: Placement
    T_frame_object: np.ndarray
    T_frame_hand: np.ndarray
    frame_id: str


def T_tray_object(p: Placement) -> np.ndarray:
    """``T_tray_object`` (4, 4) metres of a placed placement (mm and degrees in the plan)."""
    assert p.x_mm is not None and p.y_mm is not None and p.yaw_deg is not None, "only placed objects have a pose"
    return T_tray_planar(p.x_mm / 1000.0, p.y_mm / 1000.0, p.yaw_deg)


def T_object_hand(height_mm: float, clearance_mm: float) -> np.ndarray:
    """Hand release pose in the object frame: ``height_mm + clearance_mm`` up, z pointing down (see above)."""
    return make_T(None, (0.0, 0.0, (height_mm + clearance_mm) / 1000.0)) @ T_OBJECT_HAND_ROT


def plan_poses(plan: Plan, T_frame_tray: np.ndarray, frame_id: str, clearance_mm: float = 20.0) -> list[ObjectPose]:
    """Poses of every placed object of ``plan`` in execution order, given the tray's pose in ``frame_id``."""
    out = []
    for p in plan.placed:
        T_fo = T_frame_tray @ T_tray_object(p)
        out.append(ObjectPose(p, T_fo, T_fo @ T_object_hand(p.height_mm, clearance_mm), frame_id))
    return out


def _r(v: float, nd: int) -> float:
    return float(round(float(v), nd)) + 0.0  # + 0.0 turns -0.0 into 0.0


def pose_stamped(T: np.ndarray, frame_id: str) -> dict[str, Any]:
    """A geometry_msgs/PoseStamped-shaped dict: header.frame_id, pose.position (m), pose.orientation (x, y, z, w)."""
    pos, q = position_quaternion(T)
    return {"header": {"frame_id": frame_id},
            "pose": {"position": dict(zip("xyz", (_r(v, 6) for v in pos), strict=True)),
                     "orientation": dict(zip("xyzw", (_r(v, 8) for v in q), strict=True))}}


def transform_json(T: np.ndarray) -> dict[str, Any]:
    """A transform as JSON: position (m), orientation_xyzw and the 4x4 matrix, rounded to 1e-8."""
    pos, q = position_quaternion(T)
    return {"position": [_r(v, 6) for v in pos], "orientation_xyzw": [_r(v, 8) for v in q],
            "matrix": [[_r(v, 8) for v in row] for row in T]}
