"""ROS messages <-> traypack values: images, camera_info, transforms, poses.

Needs the ROS message packages (sensor_msgs, geometry_msgs) but not rospy. Conventions: transforms are 4x4
float64 ``T_a_b`` in metres (../shared/DESIGN.md), quaternions (x, y, z, w) with w >= 0 (REP 103), images
as traypack takes them: (H, W) grey or (H, W, 3) BGR uint8.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
from geometry_msgs.msg import Pose, PoseArray, TransformStamped

from traypack.errors import BadInput
from traypack.frames.intrinsics import CameraIntrinsics
from traypack.frames.transforms import T_from_position_quaternion, position_quaternion

#: sensor_msgs/Image encodings read: name -> (channels, numpy dtype, channel order)
ENCODINGS: dict[str, tuple[int, str, str]] = {
    "mono8": (1, "u1", "gray"), "8uc1": (1, "u1", "gray"), "mono16": (1, "u2", "gray"), "16uc1": (1, "u2", "gray"),
    "bgr8": (3, "u1", "bgr"), "8uc3": (3, "u1", "bgr"), "rgb8": (3, "u1", "rgb"),
    "bgra8": (4, "u1", "bgra"), "8uc4": (4, "u1", "bgra"), "rgba8": (4, "u1", "rgba"),
    "bgr16": (3, "u2", "bgr"), "16uc3": (3, "u2", "bgr"), "rgb16": (3, "u2", "rgb"),
    "bgra16": (4, "u2", "bgra"), "rgba16": (4, "u2", "rgba"),
}
_TO_BGR = {"rgb": cv2.COLOR_RGB2BGR, "bgra": cv2.COLOR_BGRA2BGR, "rgba": cv2.COLOR_RGBA2BGR}


def image_array(msg: Any, name: str = "image") -> np.ndarray:
    """A sensor_msgs/Image or sensor_msgs/CompressedImage as (H, W) grey or (H, W, 3) BGR uint8.

    16-bit images keep their high byte (as OpenCV reads a 16-bit PNG into 8 bits); row padding (``step``) and
    byte order (``is_bigendian``) are honoured. A compressed image is decoded as OpenCV reads the same file
    (``IMREAD_COLOR``). Unknown encodings and short data are bad input.
    """
    if hasattr(msg, "format") and not hasattr(msg, "encoding"):  # CompressedImage
        buf = np.frombuffer(bytes(msg.data), np.uint8)
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
        if img is None:
            raise BadInput(f"{name}: the compressed image ({msg.format or 'no format'}) cannot be decoded",
                           "publish JPEG or PNG compressed images (image_transport compressed)")
        return img
    enc = str(msg.encoding).lower()
    if enc not in ENCODINGS:
        raise BadInput(f"{name}: image encoding {msg.encoding!r} is not supported",
                       f"publish one of {', '.join(sorted(ENCODINGS))} (e.g. the camera's image_rect_color)")
    ch, dt, order = ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    itemsize = np.dtype(dt).itemsize
    data = bytes(msg.data)
    if h <= 0 or w <= 0 or step < w * ch * itemsize or len(data) < h * step:
        raise BadInput(f"{name}: {w}x{h} {enc} image with step {step} has {len(data)} bytes",
                       "publish a well-formed sensor_msgs/Image")
    rows = np.frombuffer(data, np.uint8, count=h * step).reshape(h, step)[:, : w * ch * itemsize]
    arr = np.ascontiguousarray(rows).view(np.dtype(dt).newbyteorder(">" if msg.is_bigendian else "<"))
    arr = arr.reshape(h, w, ch) if ch > 1 else arr.reshape(h, w)
    if itemsize == 2:
        arr = (arr.astype(np.uint16) >> 8).astype(np.uint8)
    else:
        arr = arr.astype(np.uint8, copy=False)
    if order in _TO_BGR:
        arr = cv2.cvtColor(arr, _TO_BGR[order])
    return np.ascontiguousarray(arr)


def intrinsics_from_camera_info(msg: Any, rectified: bool = True, source: str = "camera_info") -> CameraIntrinsics:
    """Intrinsics of the images a sensor_msgs/CameraInfo describes.

    ``rectified``: the images are rectified (``image_rect``, ``image_rect_color``), so their camera is the
    projection matrix P's left 3x3 with no distortion; otherwise the raw camera K with distortion D. Binning and
    a region of interest are refused (the image would not be the one calibrated).
    """
    w, h = int(msg.width), int(msg.height)
    if w <= 0 or h <= 0:
        raise BadInput(f"{source} has no image size ({w}x{h})", "publish the calibrated camera_info of the camera")
    if int(msg.binning_x) > 1 or int(msg.binning_y) > 1:
        raise BadInput(f"{source} has binning {msg.binning_x}x{msg.binning_y}", "use the camera without binning")
    roi = msg.roi
    if int(roi.width) not in (0, w) or int(roi.height) not in (0, h) or int(roi.x_offset) or int(roi.y_offset):
        raise BadInput(f"{source} has a region of interest", "use full-frame images")
    if rectified:
        P = np.asarray(msg.P, np.float64).reshape(3, 4)
        K = P[:, :3].copy()
        dist = np.zeros(5)
    else:
        K = np.asarray(msg.K, np.float64).reshape(3, 3)
        dist = np.asarray(msg.D, np.float64).reshape(-1)
        model = str(msg.distortion_model)
        if dist.size and model not in ("plumb_bob", "rational_polynomial"):
            raise BadInput(f"{source}: distortion model {model!r} is not supported", "use plumb_bob or rational_polynomial")
    if K[0, 0] <= 0 or K[1, 1] <= 0 or abs(K[2, 2] - 1) > 1e-9 or not np.all(np.isfinite(K)):
        which = "P" if rectified else "K"
        raise BadInput(f"{source}: {which} is not a calibrated pinhole matrix",
                       "calibrate the camera (camera_calibration) or set ~rectified to match the image topic")
    if dist.size not in (0, 4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
        raise BadInput(f"{source}: {dist.size} distortion coefficients", "publish plumb_bob or rational_polynomial D")
    return CameraIntrinsics(K, dist, w, h, source)


def matrix_from_transform(t: Any) -> np.ndarray:
    """A geometry_msgs/Transform (or TransformStamped) as a 4x4 float64 matrix (metres)."""
    t = getattr(t, "transform", t)
    tr, q = t.translation, t.rotation
    return T_from_position_quaternion((tr.x, tr.y, tr.z), (q.x, q.y, q.z, q.w))


def pose_msg(T: np.ndarray) -> Pose:
    """A 4x4 transform as a geometry_msgs/Pose (position m, orientation x, y, z, w with w >= 0)."""
    (x, y, z), (qx, qy, qz, qw) = position_quaternion(T)
    p = Pose()
    p.position.x, p.position.y, p.position.z = x, y, z
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = qx, qy, qz, qw
    return p


def pose_array(Ts: Sequence[np.ndarray], frame_id: str, stamp: Any) -> PoseArray:
    """A geometry_msgs/PoseArray of 4x4 transforms in ``frame_id``, in the given order."""
    msg = PoseArray()
    msg.header.frame_id = frame_id
    msg.header.stamp = stamp
    msg.poses = [pose_msg(T) for T in Ts]
    return msg


def transform_stamped(T: np.ndarray, parent: str, child: str, stamp: Any) -> TransformStamped:
    """``T_parent_child`` as a geometry_msgs/TransformStamped for tf."""
    (x, y, z), (qx, qy, qz, qw) = position_quaternion(T)
    ts = TransformStamped()
    ts.header.frame_id, ts.header.stamp, ts.child_frame_id = parent, stamp, child
    ts.transform.translation.x, ts.transform.translation.y, ts.transform.translation.z = x, y, z
    r = ts.transform.rotation
    r.x, r.y, r.z, r.w = qx, qy, qz, qw
    return ts
