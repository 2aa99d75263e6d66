"""Rigid transforms as 4x4 numpy matrices (float64), named ``T_a_b``: maps points in frame b into frame a.

Rotations go through :class:`scipy.spatial.transform.Rotation`; quaternions are (x, y, z, w) as in ROS.
Translations are in metres unless a name says ``_mm``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from traypack.errors import BadInput


def make_T(rotation: Rotation | np.ndarray | None = None, translation: Sequence[float] | np.ndarray = (0, 0, 0)) -> np.ndarray:
    """A 4x4 float64 transform from a Rotation (or a 3x3 matrix) and a translation (3,)."""
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation.as_matrix() if isinstance(rotation, Rotation) else np.asarray(rotation, float)
    T[:3, 3] = np.asarray(translation, float).reshape(3)
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform: ``inv_T(T_a_b) == T_b_a``."""
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def apply_T(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points (N, 3) float from frame b into frame a with ``T_a_b``; returns (N, 3) float64."""
    p = np.asarray(points, float).reshape(-1, 3)
    return p @ T[:3, :3].T + T[:3, 3]


def T_from_rvec_tvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """OpenCV (rvec, tvec) of a solvePnP result (object -> camera) as ``T_camera_object``."""
    return make_T(Rotation.from_rotvec(np.asarray(rvec, float).reshape(3)), np.asarray(tvec, float).reshape(3))


def rvec_tvec_from_T(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T_camera_object`` as OpenCV (rvec (3, 1), tvec (3, 1)) float64."""
    rvec = Rotation.from_matrix(T[:3, :3]).as_rotvec().reshape(3, 1)
    return rvec, T[:3, 3].reshape(3, 1).astype(float)


def T_from_position_quaternion(position: Sequence[float], quaternion_xyzw: Sequence[float]) -> np.ndarray:
    """Transform from a position (3,) in metres and a unit quaternion (x, y, z, w)."""
    q = np.asarray(quaternion_xyzw, float).reshape(4)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or abs(n - 1.0) > 1e-3:
        raise BadInput(f"quaternion {q.tolist()} is not a unit quaternion (norm {n:.4f})",
                       "give the rotation as a unit quaternion x, y, z, w")
    return make_T(Rotation.from_quat(q / n), position)


def position_quaternion(T: np.ndarray) -> tuple[list[float], list[float]]:
    """(position [x, y, z] metres, quaternion [x, y, z, w] with w >= 0) of a transform."""
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    if q[3] < 0:
        q = -q
    return [float(v) for v in T[:3, 3]], [float(v) for v in q]


def check_rigid(T: np.ndarray, what: str = "transform") -> np.ndarray:
    """Return T as a float64 4x4 if it is a rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)."""
    try:
        M = np.asarray(T, float).reshape(4, 4)
    except (ValueError, TypeError) as exc:
        raise BadInput(f"{what} is not a 4x4 matrix", "give 16 numbers, row by row") from exc
    R = M[:3, :3]
    if (not np.all(np.isfinite(M)) or not np.allclose(M[3], [0, 0, 0, 1], atol=1e-6)
            or not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0):
        raise BadInput(f"{what} is not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)",
                       "give a proper rotation and translation")
    out = M.copy()
    out[:3, :3] = Rotation.from_matrix(R).as_matrix()  # re-orthonormalise the last digits
    return out


def T_tray_planar(x_m: float, y_m: float, yaw_deg: float, z_m: float = 0.0) -> np.ndarray:
    """Transform of a frame at (x, y, z) metres in the tray frame, rotated yaw_deg about the tray's z."""
    return make_T(Rotation.from_euler("z", yaw_deg, degrees=True), (x_m, y_m, z_m))


def rotation_angle_deg(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Angle in degrees of the relative rotation between two transforms."""
    return float(np.degrees(Rotation.from_matrix(T_a[:3, :3].T @ T_b[:3, :3]).magnitude()))


def look_at(eye: Sequence[float] | np.ndarray, target: Sequence[float] | np.ndarray,
            up: Sequence[float] | np.ndarray = (0, 1, 0)) -> np.ndarray:
    """``T_world_camera`` of an OpenCV camera (x right, y down, z forward) at ``eye`` looking at ``target``.

    ``up`` is the world direction that appears towards the top of the image (need not be orthogonal).
    """
    eye_v = np.asarray(eye, float)
    z = np.asarray(target, float) - eye_v
    z /= np.linalg.norm(z)
    down = -np.asarray(up, float)
    x = np.cross(down, z)
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("up is parallel to the viewing direction")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_T(np.column_stack([x, y, z]), eye_v)
