"""ROS messages <-> traypack values (traypack.ros.convert) with the real message classes, and the ROS package
files (setup.bash, package.xml, the launch file) as rospack / roslaunch see them."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from tests.conftest import REPO
from tests.ros_support import require_ros

pytestmark = pytest.mark.ros
require_ros()

from sensor_msgs.msg import CameraInfo, CompressedImage, Image  # noqa: E402

from traypack.errors import BadInput  # noqa: E402
from traypack.frames.transforms import make_T  # noqa: E402
from traypack.ros.convert import (  # noqa: E402
    image_array,
    intrinsics_from_camera_info,
    matrix_from_transform,
    pose_array,
    pose_msg,
    transform_stamped,
)

RNG = np.random.default_rng(0)
BGR = RNG.integers(0, 256, (7, 5, 3), dtype=np.uint8)


def _image(arr: np.ndarray, encoding: str, pad: int = 3, bigendian: bool = False) -> Image:
    """An Image message of ``arr`` (H, W[, C]) with ``pad`` bytes of row padding."""
    h, w = arr.shape[:2]
    a = arr.astype(arr.dtype.newbyteorder(">" if bigendian else "<"))
    rows = a.reshape(h, -1).view(np.uint8).reshape(h, -1)
    data = np.hstack([rows, np.full((h, pad), 0xAB, np.uint8)])
    return Image(height=h, width=w, encoding=encoding, is_bigendian=int(bigendian), step=data.shape[1],
                 data=data.tobytes())


@pytest.mark.parametrize(("encoding", "arr", "want"), [
    ("bgr8", BGR, BGR),
    ("rgb8", BGR[:, :, ::-1], BGR),
    ("bgra8", np.dstack([BGR, np.full(BGR.shape[:2], 9, np.uint8)]), BGR),
    ("rgba8", np.dstack([BGR[:, :, ::-1], np.full(BGR.shape[:2], 9, np.uint8)]), BGR),
    ("mono8", BGR[:, :, 0], BGR[:, :, 0]),
    ("8UC1", BGR[:, :, 1], BGR[:, :, 1]),
])
def test_image_encodings(encoding: str, arr: np.ndarray, want: np.ndarray) -> None:
    got = image_array(_image(np.ascontiguousarray(arr), encoding))
    assert got.dtype == np.uint8 and np.array_equal(got, want)


@pytest.mark.parametrize("bigendian", [False, True])
def test_16_bit_images_read_as_opencv_reads_the_png(tmp_path: Path, bigendian: bool) -> None:
    mono = RNG.integers(0, 65536, (6, 4), dtype=np.uint16)
    mono[0, :3] = [0x80, 0x180, 0xFFFF]  # low bytes that rounding would carry over
    cv2.imwrite(str(tmp_path / "m.png"), mono)
    want = cv2.imread(str(tmp_path / "m.png"), cv2.IMREAD_GRAYSCALE)
    assert np.array_equal(image_array(_image(mono, "mono16", bigendian=bigendian)), want)
    rgb = RNG.integers(0, 65536, (6, 4, 3), dtype=np.uint16)
    cv2.imwrite(str(tmp_path / "c.png"), rgb[:, :, ::-1])
    assert np.array_equal(image_array(_image(rgb, "rgb16", bigendian=bigendian)),
                          cv2.imread(str(tmp_path / "c.png"), cv2.IMREAD_COLOR))


@pytest.mark.parametrize("ext", [".png", ".jpg"])
def test_compressed_images_decode_as_the_file_does(ext: str) -> None:
    ok, buf = cv2.imencode(ext, cv2.resize(BGR, (50, 70), interpolation=cv2.INTER_NEAREST))
    assert ok
    msg = CompressedImage(format=ext[1:], data=buf.tobytes())
    assert np.array_equal(image_array(msg), cv2.imdecode(buf, cv2.IMREAD_COLOR))


@pytest.mark.parametrize(("msg", "words"), [
    (Image(height=2, width=2, encoding="bayer_rggb8", step=2, data=bytes(4)), "encoding 'bayer_rggb8' is not supported"),
    (Image(height=2, width=2, encoding="bgr8", step=6, data=bytes(11)), "has 11 bytes"),
    (Image(height=2, width=2, encoding="bgr8", step=5, data=bytes(10)), "step 5"),
    (CompressedImage(format="jpeg", data=b"not a jpeg"), "cannot be decoded"),
])
def test_bad_images_are_refused(msg: object, words: str) -> None:
    with pytest.raises(BadInput, match=words):
        image_array(msg, "cam")


def _info(**over: object) -> CameraInfo:
    msg = CameraInfo(width=640, height=480, distortion_model="plumb_bob", D=[0.1, -0.2, 0.001, 0.002, 0.05],
                     K=[500.0, 0, 320.5, 0, 505.0, 240.5, 0, 0, 1], R=[1.0, 0, 0, 0, 1, 0, 0, 0, 1],
                     P=[480.0, 0, 318.0, 0, 0, 482.0, 242.0, 0, 0, 0, 1, 0])
    for k, v in over.items():
        setattr(msg, k, v)
    return msg


def test_camera_info_rectified_uses_p_raw_uses_k_and_d() -> None:
    rect = intrinsics_from_camera_info(_info(), rectified=True)
    assert np.array_equal(rect.K, [[480, 0, 318], [0, 482, 242], [0, 0, 1]]) and not rect.dist.any()
    assert (rect.width, rect.height) == (640, 480)
    raw = intrinsics_from_camera_info(_info(), rectified=False)
    assert np.array_equal(raw.K, [[500, 0, 320.5], [0, 505, 240.5], [0, 0, 1]])
    assert np.array_equal(raw.dist, [0.1, -0.2, 0.001, 0.002, 0.05])


@pytest.mark.parametrize(("over", "rectified", "words"), [
    ({"P": [0.0] * 12}, True, "P is not a calibrated pinhole matrix"),
    ({"K": [0.0] * 9}, False, "K is not a calibrated pinhole matrix"),
    ({"binning_x": 2}, True, "binning"),
    ({"width": 0}, True, "no image size"),
    ({"distortion_model": "equidistant"}, False, "distortion model 'equidistant'"),
])
def test_bad_camera_info_is_refused(over: dict, rectified: bool, words: str) -> None:  # type: ignore[type-arg]
    with pytest.raises(BadInput, match=words):
        intrinsics_from_camera_info(_info(**over), rectified=rectified)


def test_transforms_and_poses_round_trip() -> None:
    import rospy

    T = make_T(Rotation.from_euler("xyz", [170, -20, 35], degrees=True), (0.3, -0.2, 1.1))
    ts = transform_stamped(T, "base_footprint", "tray", rospy.Time(5, 7))
    assert (ts.header.frame_id, ts.child_frame_id, ts.header.stamp) == ("base_footprint", "tray", rospy.Time(5, 7))
    assert np.abs(matrix_from_transform(ts) - T).max() < 1e-12
    p = pose_msg(T)
    assert p.orientation.w >= 0
    q = Rotation.from_quat([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w])
    assert np.abs(q.as_matrix() - T[:3, :3]).max() < 1e-12 and p.position.z == pytest.approx(1.1, abs=1e-15)
    pa = pose_array([T, np.eye(4)], "base_footprint", rospy.Time(1))
    assert len(pa.poses) == 2 and pa.header.frame_id == "base_footprint" and pa.poses[1].orientation.w == 1.0
    bad = transform_stamped(T, "a", "b", rospy.Time(0))
    bad.transform.rotation.w = 3.0
    with pytest.raises(BadInput, match="not a unit quaternion"):
        matrix_from_transform(bad)


def test_setup_bash_makes_the_package_findable() -> None:
    """`source traypack/ros/setup.bash` puts the package on ROS_PACKAGE_PATH (rospack finds it and its launch
    file) and activates the ROS venv when there is one."""
    script = (f"source {REPO / 'traypack' / 'ros' / 'setup.bash'} 2>/dev/null; "
              f"{sys.executable} -c \"import rospkg; print(rospkg.RosPack().get_path('traypack'))\"; "
              "echo $ROS_PACKAGE_PATH")
    r = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60,
                       env={"PATH": "/usr/bin:/bin", "HOME": str(REPO)})
    assert r.returncode == 0, r.stderr
    found, path = r.stdout.split()
    assert Path(found) == REPO / "traypack" / "ros" and path.split(":")[0] == found
    launch = Path(found) / "launch" / "traypack.launch"
    node = Path(found) / "scripts" / "traypack_node"
    assert launch.is_file() and node.is_file() and node.stat().st_mode & 0o111
