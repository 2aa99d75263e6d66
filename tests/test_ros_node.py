"""The ROS node end to end through a real roscore: launched with roslaunch, fed a rendered tray image, its
camera_info and a static transform, driven through its services; every pose it publishes must equal what
`traypack localize` (and `pack`, `replan`) write for the same inputs, to 1e-6 m."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from tests.conftest import REPO
from tests.report_scenes import catalog_db, footprints
from tests.ros_support import RosCore, require_ros, stop_group

# rospy 1.15 calls threading.Condition.notifyAll (deprecated in Python 3.10)
pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.filterwarnings("ignore:notifyAll:DeprecationWarning")]
require_ros(("roscore", "roslaunch"))

import rosgraph  # noqa: E402
import rospy  # noqa: E402
import tf2_ros  # noqa: E402
from geometry_msgs.msg import PoseArray  # noqa: E402
from rosgraph_msgs.msg import Log  # noqa: E402
from sensor_msgs.msg import CameraInfo, CompressedImage, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from traypack.db import MaskDB  # noqa: E402
from traypack.frames.calibration import TrayCalibration  # noqa: E402
from traypack.frames.render import camera_view, markers_visible, project, render_scene  # noqa: E402
from traypack.frames.scenes import synth_camera, target  # noqa: E402
from traypack.frames.transforms import inv_T, make_T  # noqa: E402
from traypack.plan import Plan, write_plan  # noqa: E402
from traypack.ros.convert import matrix_from_transform, transform_stamped  # noqa: E402

OBJECTS = ["007_tuna_fish_can", "061_foam_brick", "010_potted_meat_can", "005_tomato_soup_can", "025_mug"]
BASE, CAMERA = "base_footprint", "head_rgbd_sensor_rgb_frame"
IMAGE_TOPIC, INFO_TOPIC = "/test_camera/rgb/image_rect_color", "/test_camera/rgb/camera_info"
TIME_BUDGET = "0.3"
#: the tray on a table in front of the robot, its long side across: T_base_tray (metres)
T_BASE_TRAY = make_T(Rotation.from_euler("z", -90, degrees=True), (0.40, 0.185, 0.72))
TRAYPACK = Path(sys.executable).with_name("traypack")


@dataclass
class World:
    folder: Path
    core: RosCore
    launch: subprocess.Popen  # type: ignore[type-arg]
    launch_log: Path
    db: Path
    tray_yml: Path
    calib: TrayCalibration
    info: CameraInfo
    tf_msg: Any
    tf_buffer: Any
    static: Any
    publisher: CameraPublisher
    errors: list[Log] = field(default_factory=list)


class CameraPublisher:
    """Publishes the current scene (BGR image, as rgb8) and the camera_info at 4 Hz, stamped now."""

    def __init__(self, info: CameraInfo) -> None:
        self.info = info
        self.pub_image = rospy.Publisher(IMAGE_TOPIC, Image, queue_size=1)
        self.pub_compressed = rospy.Publisher(IMAGE_TOPIC + "/compressed", CompressedImage, queue_size=1)
        self.compressed = False  # also publish each frame as a PNG CompressedImage
        self.pub_info = rospy.Publisher(INFO_TOPIC, CameraInfo, queue_size=1)
        self.image: np.ndarray | None = None
        self.first_stamp = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def show(self, bgr: np.ndarray) -> float:
        """Publish ``bgr`` from now on; returns once the node has had time to receive it (its first stamp)."""
        with self._lock:
            self.image, self.first_stamp = bgr, 0.0
        t_end = time.monotonic() + 20
        while not self.first_stamp and time.monotonic() < t_end:
            time.sleep(0.05)
        time.sleep(1.5)  # six frames later the node's latest frame is this scene
        return self.first_stamp

    def _run(self) -> None:
        while not self._stop.is_set() and not rospy.is_shutdown():
            with self._lock:
                img = self.image
            if img is not None:
                stamp = rospy.Time.now()
                msg = Image()
                msg.header.stamp, msg.header.frame_id = stamp, CAMERA
                msg.height, msg.width = img.shape[:2]
                msg.encoding, msg.is_bigendian, msg.step = "rgb8", 0, img.shape[1] * 3
                msg.data = cv2.cvtColor(img, cv2.COLOR_BGR2RGB).tobytes()
                self.info.header.stamp = stamp
                self.pub_info.publish(self.info)
                self.pub_image.publish(msg)
                if self.compressed:
                    ok, png = cv2.imencode(".png", img)
                    self.pub_compressed.publish(CompressedImage(header=msg.header, format="png", data=png.tobytes()))
                with self._lock:
                    if self.image is img and not self.first_stamp:
                        self.first_stamp = stamp.to_sec()
            self._stop.wait(0.25)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(5)


def _camera_info() -> CameraInfo:
    """The synthetic 1280x960 camera as a rectified camera's camera_info (K = P's 3x3, no distortion)."""
    intr = synth_camera()
    msg = CameraInfo()
    msg.header.frame_id = CAMERA
    msg.width, msg.height = intr.width, intr.height
    msg.distortion_model = "plumb_bob"
    msg.D = [0.0] * 5
    msg.K = [float(v) for v in intr.K.ravel()]
    msg.R = [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0]
    msg.P = [float(v) for v in np.hstack([intr.K, np.zeros((3, 1))]).ravel()]
    return msg


def _view() -> np.ndarray:
    """T_camera_tray: the head 0.75 m from the tray centre, 20 deg off vertical, from the robot's side."""
    calib, intr = target(4), synth_camera()
    T = camera_view((0.185, 0.145, 0.0), 0.75, 20.0, 0.0, 3.0)
    assert markers_visible({m.id: project(intr.K, T, m.corners_tray()) for m in calib.markers}, 1280, 960)
    return T


def _scene(calib: TrayCalibration, plan: Plan | None = None, fps: list | None = None, seed: int = 1) -> np.ndarray:  # type: ignore[type-arg]
    """A rendered BGR view (a colour cast, so RGB and BGR differ) of the tray with ``calib``'s markers."""
    g = render_scene(calib, synth_camera(), _view(), plan, fps, blur_sigma_px=0.7, noise_sigma=2.0, seed=seed).image
    return np.dstack([g, np.round(g * 0.93), np.round(g * 0.85)]).astype(np.uint8)


def _launch(world_env: dict[str, str], folder: Path, db: Path, tray_yml: Path, name: str = "traypack",
            args: tuple[str, ...] = (f"objects:={' '.join(OBJECTS)}", f"image:={IMAGE_TOPIC}"),
            extra_params: str = "") -> tuple[subprocess.Popen, Path]:  # type: ignore[type-arg]
    """`roslaunch traypack traypack.launch` as a user types it (the package found on ROS_PACKAGE_PATH, the node
    run by the `python3` first on PATH: this venv's)."""
    params = folder / f"{name}_params.yaml"
    params.write_text("wall_cap: .inf\nseed: 0\nmax_image_age: 10.0\nimage_timeout: 10.0\ntf_timeout: 5.0\n" + extra_params, encoding="utf-8")
    env = dict(world_env, ROS_PACKAGE_PATH=str(REPO / "traypack" / "ros"),
               PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    log = folder / f"{name}_roslaunch.log"
    cmd = ["roslaunch", "--wait", "traypack", "traypack.launch", f"node_name:={name}", f"db:={db}", f"tray:={tray_yml}",
           *args, f"camera_info:={INFO_TOPIC}", f"time_budget:={TIME_BUDGET}", f"params:={params}"]
    proc = subprocess.Popen(cmd, env=env, cwd=folder, stdin=subprocess.DEVNULL, stdout=log.open("wb"),
                            stderr=subprocess.STDOUT, start_new_session=True)
    return proc, log


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    folder = tmp_path_factory.mktemp("ros")
    core = RosCore(folder / "ros_home")
    os.environ.update({k: core.env[k] for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME", "ROS_LOG_DIR")})
    os.environ.pop("ROS_HOSTNAME", None)
    launch = None
    publisher = None
    try:
        rospy.init_node("traypack_test", anonymous=True, disable_signals=True)
        db = catalog_db(folder)
        calib = target(4)
        tray_yml = folder / "tray.yml"
        tray_yml.write_text(calib.to_yaml(), encoding="utf-8")
        T_base_camera = T_BASE_TRAY @ inv_T(_view())
        tf_msg = transform_stamped(T_base_camera, BASE, CAMERA, rospy.Time.now())
        static = tf2_ros.StaticTransformBroadcaster()
        static.sendTransform(tf_msg)
        tf_buffer = tf2_ros.Buffer()
        tf2_ros.TransformListener(tf_buffer)
        info = _camera_info()
        publisher = CameraPublisher(info)
        errors: list[Log] = []
        rospy.Subscriber("/rosout", Log, lambda m: errors.append(m) if m.level >= Log.ERROR else None)
        launch, log = _launch(core.env, folder, db, tray_yml)
        w = World(folder, core, launch, log, db, tray_yml, calib, info, tf_msg, tf_buffer, static, publisher, errors)
        for srv in ("plan", "localize", "replan"):
            try:
                rospy.wait_for_service(f"/traypack/{srv}", timeout=90)
            except rospy.ROSException:
                pytest.fail(f"the node offers no /traypack/{srv}:\n{log.read_text(errors='replace')[-3000:]}")
        publisher.show(_scene(calib))
        yield w
    finally:
        if publisher is not None:
            publisher.stop()
        if launch is not None:
            stop_group(launch, 20.0)
        rospy.signal_shutdown("tests done")
        core.stop()


def _call(w: World, service: str) -> Any:
    return rospy.ServiceProxy(f"/traypack/{service}", Trigger)()


def _latched(topic: str, kind: type) -> Any:
    return rospy.wait_for_message(f"/traypack/{topic}", kind, timeout=20)


def _cli(*args: str, ok: tuple[int, ...] = (0,)) -> subprocess.CompletedProcess:  # type: ignore[type-arg]
    r = subprocess.run([str(TRAYPACK), *args], capture_output=True, text=True, timeout=300)
    assert r.returncode in ok, (args, r.stdout, r.stderr)
    return r


def _cli_inputs(w: World, image: np.ndarray, plan_json: str, name: str) -> dict[str, Path]:
    """What a user would save from the robot for `traypack localize`: the image, `rostopic echo` of the
    camera_info and of the camera's transform, and the plan the node published."""
    d = w.folder / name
    d.mkdir()
    cv2.imwrite(str(d / "image.png"), image)
    (d / "camera_info.yaml").write_text(str(w.info), encoding="utf-8")
    (d / "T_base_camera.yaml").write_text(str(w.tf_msg), encoding="utf-8")
    (d / "plan.json").write_text(plan_json, encoding="utf-8")
    return {"image": d / "image.png", "camera": d / "camera_info.yaml", "extrinsics": d / "T_base_camera.yaml",
            "plan": d / "plan.json", "dir": d}


def _cli_localize(w: World, files: dict[str, Path]) -> dict[str, Any]:
    out = files["dir"] / "poses.json"
    _cli("localize", "--image", str(files["image"]), "--camera", str(files["camera"]), "--tray", str(w.tray_yml),
         "--plan", str(files["plan"]), "--extrinsics", str(files["extrinsics"]), "--out", str(out))
    return json.loads(out.read_text())


def _assert_poses_equal(got: PoseArray, want: list[dict[str, Any]], tol: float = 1e-6) -> None:
    assert got.header.frame_id == BASE
    assert len(got.poses) == len(want) > 0
    for p, q in zip(got.poses, want, strict=True):
        pos, ori = q["pose"]["position"], q["pose"]["orientation"]
        assert q["header"]["frame_id"] == BASE
        for k in "xyz":
            assert abs(getattr(p.position, k) - pos[k]) <= tol, (k, p.position, pos)
        for k in "xyzw":
            assert abs(getattr(p.orientation, k) - ori[k]) <= tol, (k, p.orientation, ori)


def _T(p: Any) -> np.ndarray:
    return make_T(Rotation.from_quat([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]),
                  (p.position.x, p.position.y, p.position.z))


def test_plan_publishes_the_cli_poses(world: World) -> None:
    w = world
    image = _scene(w.calib)
    stamp = w.publisher.show(image)
    r = _call(w, "plan")
    assert r.success, r.message
    assert f"planned {len(OBJECTS)}/{len(OBJECTS)}" in r.message and "verdict good" in r.message
    plan_json = _latched("plan_json", String).data
    poses = json.loads(_latched("poses_json", String).data)
    objects, hands = _latched("object_poses", PoseArray), _latched("hand_poses", PoseArray)
    assert float(poses["localization"]["images"][0]["image"].rsplit("@", 1)[1]) >= stamp - 1e-3

    # the CLI on the same inputs: the same poses, in execution order
    files = _cli_inputs(w, image, plan_json, "plan")
    want = _cli_localize(w, files)
    assert [o["name"] for o in want["objects"]] == poses["to_place"] == [o["name"] for o in poses["objects"]]
    _assert_poses_equal(objects, [o["object_pose"] for o in want["objects"]])
    _assert_poses_equal(hands, [o["hand_pose"] for o in want["objects"]])
    assert [o["step"] for o in want["objects"]] == list(range(len(OBJECTS)))

    # the tray frame on tf is the CLI's T_base_tray, and the true one (the transform chained the right way)
    ts = w.tf_buffer.lookup_transform(BASE, "tray", rospy.Time(0), rospy.Duration(10))
    T = matrix_from_transform(ts)
    assert np.abs(T - np.array(want["T_base_tray"]["matrix"])).max() <= 1e-6
    assert np.linalg.norm(T[:3, 3] - T_BASE_TRAY[:3, 3]) < 2e-3
    assert np.degrees(Rotation.from_matrix(T[:3, :3].T @ T_BASE_TRAY[:3, :3]).magnitude()) < 0.5

    # the plan is `traypack pack`'s with the same DB, tray and options
    cli_plan = w.folder / "cli_plan.json"
    _cli("pack", "--db", str(w.db), "--tray", "370x290", *OBJECTS, "--time-budget", TIME_BUDGET, "--wall-cap", "inf",
         "--seed", "0", "--out", str(cli_plan))
    key = [(p["name"], p["step"], p["x_mm"], p["y_mm"], p["yaw_deg"]) for p in json.loads(cli_plan.read_text())["placements"]]
    assert [(p["name"], p["step"], p["x_mm"], p["y_mm"], p["yaw_deg"]) for p in json.loads(plan_json)["placements"]] == key

    # RViz: the tray outline and every footprint in the tray frame, labelled in execution order
    ma = _latched("footprints", MarkerArray)
    assert ma.markers[0].action == Marker.DELETEALL
    assert all(m.header.frame_id == "tray" for m in ma.markers)
    labels = [m.text for m in ma.markers if m.ns == "labels"]
    assert labels == [f"{i}: {o['name']}" for i, o in enumerate(want["objects"])]
    assert len([m for m in ma.markers if m.ns == "footprints"]) >= len(OBJECTS)


def test_no_marker_is_refused_and_the_node_keeps_serving(world: World) -> None:
    w = world
    before = _latched("poses_json", String).data
    no_markers = TrayCalibration(w.calib.length_mm, w.calib.width_mm, w.calib.dictionary_spec, [])
    n_errors = len(w.errors)
    w.publisher.show(_scene(no_markers))
    for service in ("localize", "replan"):
        r = _call(w, service)
        assert not r.success and "no marker" in r.message, r.message
    time.sleep(1.0)
    lines = [m.msg for m in w.errors[n_errors:] if m.name == "/traypack"]
    assert len(lines) == 2 and all("refused" in ln and "no marker" in ln for ln in lines), lines
    assert w.launch.poll() is None
    assert rosgraph.Master("/traypack_test").lookupNode("/traypack")
    assert _latched("poses_json", String).data == before  # nothing published by a refused request

    w.publisher.show(_scene(w.calib, seed=2))
    r = _call(w, "localize")
    assert r.success, r.message
    assert _latched("poses_json", String).data != before


def test_refuses_a_plan_of_another_db_and_a_bad_parameter(world: World) -> None:
    w = world
    other = w.folder / "other.sqlite"
    with MaskDB.open(w.db) as src, MaskDB.create(other) as dst:
        fps = src.footprints(OBJECTS)
        mask = fps[0].mask.copy()
        mask[mask.shape[0] // 2, :] = False  # one object's mask differs
        dst.add_many([replace(fps[0], mask=mask), *fps[1:]])
    try:
        rospy.set_param("/traypack/db", str(other))
        r = _call(w, "localize")
        assert not r.success and "not the one the plan was made with" in r.message, r.message
    finally:
        rospy.set_param("/traypack/db", str(w.db))
    try:
        rospy.set_param("/traypack/workers", "two")
        r = _call(w, "plan")
        assert not r.success and "~workers" in r.message, r.message
    finally:
        rospy.set_param("/traypack/workers", 1)
    assert _call(w, "localize").success


def test_replan_from_the_latest_image(world: World) -> None:
    w = world
    plan = Plan.from_json(json.loads(_latched("plan_json", String).data))
    fps = footprints(w.db, OBJECTS)
    # the robot placed the first three objects, the second 20 mm off towards the next one
    lay = Plan.from_json(plan.to_json())
    lay.placements = [p for p in lay.placed[:3]]
    q, nxt = lay.placements[1], plan.placed[3]
    d = np.array([nxt.x_mm - q.x_mm, nxt.y_mm - q.y_mm])
    q.x_mm, q.y_mm = (np.array([q.x_mm, q.y_mm]) + 20.0 * d / np.linalg.norm(d)).tolist()
    image = _scene(w.calib, lay, fps, seed=3)
    w.publisher.show(image)
    files = _cli_inputs(w, image, json.dumps(plan.to_json()), "replan")
    r = _call(w, "replan")
    assert r.success, r.message
    new_json = _latched("plan_json", String).data
    poses = json.loads(_latched("poses_json", String).data)
    objects, hands = _latched("object_poses", PoseArray), _latched("hand_poses", PoseArray)

    # `traypack replan --observed` on the same photo gives the same new plan ...
    cli_new = files["dir"] / "new.json"
    _cli("replan", "--plan", str(files["plan"]), "--observed", str(files["image"]), "--camera", str(files["camera"]),
         "--tray", str(w.tray_yml), "--db", str(w.db), "--out", str(cli_new), ok=(0, 1))
    assert json.loads(new_json)["placements"] == json.loads(cli_new.read_text())["placements"]
    new = Plan.from_json(json.loads(new_json))
    on_tray = {p.name for p in new.placements if p.extra.get("status") == "on-tray"}
    assert on_tray == {p.name for p in lay.placements}

    # ... and `traypack localize` of it the same poses for what is still to place, in execution order
    files["plan"].write_text(new_json, encoding="utf-8")
    want = [o for o in _cli_localize(w, files)["objects"] if o["name"] not in on_tray]
    assert poses["to_place"] == [o["name"] for o in want] and len(want) == len(OBJECTS) - 3
    _assert_poses_equal(objects, [o["object_pose"] for o in want])
    _assert_poses_equal(hands, [o["hand_pose"] for o in want])
    # the hand is above its object, pointing down, in the base frame (z up)
    for po, ph in zip(objects.poses, hands.poses, strict=True):
        To, Th = _T(po), _T(ph)
        assert Th[2, 3] > To[2, 3] and Th[:3, 2] @ np.array([0, 0, 1.0]) < -0.99
    ma = _latched("footprints", MarkerArray)
    grey = {m.text.split(": ", 1)[1] for m in ma.markers if m.ns == "labels" and m.color.r == m.color.g == m.color.b}
    assert grey == on_tray


def test_the_tray_frame_under_a_fixed_frame(world: World) -> None:
    """~tray_parent_frame odom: the tray hangs under odom on tf (it stays put when the base drives on), the poses
    stay in the base frame."""
    w = world
    T_odom_base = make_T(Rotation.from_euler("z", 30, degrees=True), (1.5, -0.5, 0.0))
    w.static.sendTransform([w.tf_msg, transform_stamped(T_odom_base, "odom", BASE, rospy.Time.now())])
    w.tf_buffer.lookup_transform("odom", BASE, rospy.Time(0), rospy.Duration(10))
    rospy.set_param("/traypack/tray_parent_frame", "odom")
    try:
        r = _call(w, "localize")
        assert r.success, r.message
    finally:
        rospy.set_param("/traypack/tray_parent_frame", "")
    poses = json.loads(_latched("poses_json", String).data)
    assert poses["frame_id"] == BASE
    t_end = time.monotonic() + 10
    while yaml.safe_load(w.tf_buffer.all_frames_as_yaml())["tray"]["parent"] != "odom":
        assert time.monotonic() < t_end, w.tf_buffer.all_frames_as_yaml()
        time.sleep(0.1)
    ts = w.tf_buffer.lookup_transform("odom", "tray", rospy.Time(0), rospy.Duration(10))
    want = T_odom_base @ np.array(poses["T_base_tray"]["matrix"])
    assert np.abs(matrix_from_transform(ts) - want).max() <= 1e-6


def test_a_plan_made_offline_and_compressed_images(world: World) -> None:
    """A second node started with ~plan_file (a plan made before) and a .../compressed image topic localises it
    at once, without ~plan: the same poses as `traypack localize` on the decoded image."""
    w = world
    plan_json = _latched("plan_json", String).data
    plan_file = w.folder / "offline_plan.json"
    plan_file.write_text(plan_json, encoding="utf-8")
    image = _scene(w.calib, seed=5)
    w.publisher.compressed = True
    proc = None
    try:
        w.publisher.show(image)
        proc, log = _launch(w.core.env, w.folder, w.db, w.tray_yml, "traypack_offline",
                            (f"plan_file:={plan_file}", f"image:={IMAGE_TOPIC}/compressed"), "tray_frame: tray_offline\n")
        try:
            rospy.wait_for_service("/traypack_offline/localize", timeout=90)
        except rospy.ROSException:
            pytest.fail(f"no /traypack_offline/localize:\n{log.read_text(errors='replace')[-3000:]}")
        r = rospy.ServiceProxy("/traypack_offline/localize", Trigger)()
        assert r.success, r.message
        got = rospy.wait_for_message("/traypack_offline/object_poses", PoseArray, timeout=20)
        names = json.loads(rospy.wait_for_message("/traypack_offline/poses_json", String, timeout=20).data)["to_place"]
    finally:
        w.publisher.compressed = False
        if proc is not None:
            stop_group(proc, 20.0)
    files = _cli_inputs(w, image, plan_json, "offline")
    on_tray = {p.name for p in Plan.from_json(json.loads(plan_json)).placements if p.extra.get("status") == "on-tray"}
    want = [o for o in _cli_localize(w, files)["objects"] if o["name"] not in on_tray]
    assert names == [o["name"] for o in want]
    _assert_poses_equal(got, [o["object_pose"] for o in want])
