"""The traypack ROS 1 node (rospy, tf2): plan, localise the tray in the head camera, publish poses (docs/ros.md).

Subscribes to an image (``sensor_msgs/Image``, or ``CompressedImage`` when the topic ends in ``/compressed``)
and its ``sensor_msgs/CameraInfo`` (defaults: the HSR head camera's, remappable) and looks up
``T_base_camera`` with tf2 at each image's stamp. Offers three ``std_srvs/Trigger`` services, each answered by
:class:`traypack.ros.session.TraySession` with the library calls of the CLI:

- ``~plan``: plan ``~objects`` with the mask DB ``~db`` on the tray of ``~tray_calibration``, localise the tray
  in the latest frame(s), publish;
- ``~localize``: localise the current plan again (after the head or the base moved), publish;
- ``~replan``: observe the tray in the latest frame, re-plan what is not on it yet, localise, publish.

Publishes (latched, all together after a request succeeded): the ``tray`` frame on tf (static), the
``geometry_msgs/PoseArray`` ``~object_poses`` and ``~hand_poses`` in ``~base_frame`` in execution order (the
objects still to place), ``std_msgs/String`` ``~plan_json`` (plan.json) and ``~poses_json`` (poses.json with
``to_place``, the names of the poses), and the ``visualization_msgs/MarkerArray`` ``~footprints``. A refused
request (what `traypack localize` / `replan` refuse, a missing image or transform, a bad parameter) logs one
ROS error line and answers ``success: false`` with that line; nothing is published and the node keeps serving.
"""

from __future__ import annotations

import json
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import rospy
import tf2_ros
from geometry_msgs.msg import PoseArray
from sensor_msgs.msg import CameraInfo, CompressedImage, Image
from std_msgs.msg import String
from std_srvs.srv import Trigger, TriggerResponse
from visualization_msgs.msg import MarkerArray

from traypack.errors import BadInput
from traypack.plan import dumps_plan
from traypack.ros.convert import (
    image_array,
    intrinsics_from_camera_info,
    matrix_from_transform,
    pose_array,
    transform_stamped,
)
from traypack.ros.params import MAX_IMAGES, NodeParams
from traypack.ros.rviz import footprint_markers
from traypack.ros.session import Frame, Outcome, TraySession

HSR_IMAGE = "/hsrb/head_rgbd_sensor/rgb/image_rect_color"
HSR_CAMERA_INFO = "/hsrb/head_rgbd_sensor/rgb/camera_info"
NODE_NAME = "traypack"

Request = Callable[[NodeParams, Sequence[Frame]], Outcome]


class TraypackNode:
    """The node: subscriptions, the three services and the latched outputs (see the module docstring)."""

    def __init__(self) -> None:
        self.session = TraySession()
        self._request_lock = threading.Lock()
        self._frames_lock = threading.Condition()
        self._images: deque[tuple[Any, float]] = deque(maxlen=MAX_IMAGES)
        self._camera_info: Any = None
        self.image_topic = rospy.resolve_name(HSR_IMAGE)
        self.info_topic = rospy.resolve_name(HSR_CAMERA_INFO)
        self.tf_buffer = tf2_ros.Buffer(cache_time=rospy.Duration(30.0))
        self.tf_listener = tf2_ros.TransformListener(self.tf_buffer)
        self.tf_static = tf2_ros.StaticTransformBroadcaster()
        self.pub_objects = rospy.Publisher("~object_poses", PoseArray, queue_size=1, latch=True)
        self.pub_hands = rospy.Publisher("~hand_poses", PoseArray, queue_size=1, latch=True)
        self.pub_plan = rospy.Publisher("~plan_json", String, queue_size=1, latch=True)
        self.pub_poses = rospy.Publisher("~poses_json", String, queue_size=1, latch=True)
        self.pub_markers = rospy.Publisher("~footprints", MarkerArray, queue_size=1, latch=True)
        compressed = self.image_topic.rstrip("/").endswith("/compressed")
        rospy.Subscriber(HSR_IMAGE, CompressedImage if compressed else Image, self._on_image, queue_size=2,
                         buff_size=1 << 25)
        rospy.Subscriber(HSR_CAMERA_INFO, CameraInfo, self._on_camera_info, queue_size=1)
        self._startup()
        rospy.Service("~plan", Trigger, lambda _req: self._serve("plan", self.session.make_plan, needs_plan=False))
        rospy.Service("~localize", Trigger, lambda _req: self._serve("localize", self.session.relocate, needs_plan=True))
        rospy.Service("~replan", Trigger, lambda _req: self._serve("replan", self.session.replan, needs_plan=True))
        rospy.loginfo("traypack: images from %s, camera_info from %s; services %s, %s, %s", self.image_topic,
                      self.info_topic, rospy.resolve_name("~plan"), rospy.resolve_name("~localize"),
                      rospy.resolve_name("~replan"))

    # -- inputs ---------------------------------------------------------------------------------------------------
    def _on_image(self, msg: Any) -> None:
        with self._frames_lock:
            self._images.append((msg, rospy.get_rostime().to_sec()))
            self._frames_lock.notify_all()

    def _on_camera_info(self, msg: CameraInfo) -> None:
        with self._frames_lock:
            self._camera_info = msg
            self._frames_lock.notify_all()

    @staticmethod
    def _param(name: str, default: Any) -> Any:
        return rospy.get_param("~" + name, default)

    def _startup(self) -> None:
        """Check the parameters once and load ~plan_file; problems are logged, the node serves anyway (a request
        reads the parameters again and says what is still wrong)."""
        try:
            params = NodeParams.read(self._param)
            params.calibration()
            if not params.db_path().is_file():
                raise BadInput(f"no mask DB at {params.db}", "set ~db to the DB made with `traypack db` / `collect`")
            if params.plan_file:
                plan = self.session.load_plan(params, params.plan_file)
                rospy.loginfo("traypack: plan %s loaded (%d objects placed)", params.plan_file, len(plan.placed))
        except BadInput as exc:
            rospy.logerr("traypack: %s", exc.line())

    def _lookup(self, target: str, source: str, stamp: Any, timeout_s: float) -> np.ndarray:
        """``T_target_source`` (4, 4) at ``stamp`` from tf2; bad input when tf cannot give it in time."""
        try:
            ts = self.tf_buffer.lookup_transform(target, source, stamp, rospy.Duration(timeout_s))
        except tf2_ros.TransformException as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise BadInput(f"no transform {target} <- {source} at t = {stamp.to_sec():.3f} s ({first})",
                           f"check that tf publishes both frames (rosrun tf tf_echo {target} {source})") from exc
        return matrix_from_transform(ts)

    def _frames(self, params: NodeParams) -> tuple[list[Frame], Any]:
        """The latest ``~images`` frames (oldest first) and the newest one's stamp; waits up to ``~image_timeout``
        for the first ones (a request right after start-up)."""
        with self._frames_lock:
            self._frames_lock.wait_for(lambda: len(self._images) >= params.images and self._camera_info is not None,
                                       params.image_timeout)
            got = list(self._images)[-params.images:]
            info = self._camera_info
        if not got:
            raise BadInput(f"no image received on {self.image_topic} yet",
                           f"check that the camera publishes (rostopic hz {self.image_topic}) or remap the image topic")
        if len(got) < params.images:
            raise BadInput(f"~images is {params.images} but {len(got)} frame(s) arrived on {self.image_topic}",
                           "wait for more frames or lower ~images")
        if info is None:
            raise BadInput(f"no camera_info received on {self.info_topic} yet",
                           "check that the camera publishes its camera_info or remap camera_info")
        age = rospy.get_rostime().to_sec() - got[-1][1]
        if params.max_image_age > 0 and age > params.max_image_age:
            raise BadInput(f"the latest image on {self.image_topic} arrived {age:.1f} s ago (~max_image_age "
                           f"{params.max_image_age:g} s)", "check that the camera is running, or raise ~max_image_age (0: no limit)")
        intr = intrinsics_from_camera_info(info, params.rectified, self.info_topic)
        frames = []
        for msg, _ in got:
            camera = params.camera_frame or msg.header.frame_id.lstrip("/")
            if not camera:
                raise BadInput(f"the images on {self.image_topic} have no header.frame_id",
                               "set ~camera_frame to the camera's tf frame")
            name = f"{self.image_topic}@{msg.header.stamp.to_sec():.3f}"
            T = self._lookup(params.base_frame, camera, msg.header.stamp, params.tf_timeout)
            frames.append(Frame(name, image_array(msg, name), intr, T, params.base_frame, camera,
                                msg.header.stamp.to_sec()))
        return frames, got[-1][0].header.stamp

    # -- requests -------------------------------------------------------------------------------------------------
    def _serve(self, request: str, run: Request, needs_plan: bool) -> TriggerResponse:
        with self._request_lock:
            t0 = time.monotonic()
            try:
                params = NodeParams.read(self._param)
                if needs_plan and self.session.plan is None:
                    raise BadInput("there is no plan yet", f"call {rospy.resolve_name('~plan')} first (or set ~plan_file)")
                frames, stamp = self._frames(params)
                before = (self.session.plan, self.session.footprints)
                outcome = run(params, frames)
                try:
                    messages = self._messages(params, outcome, frames[-1], stamp)
                except BaseException:
                    self.session.plan, self.session.footprints = before
                    raise
            except BadInput as exc:
                rospy.logerr("traypack %s refused: %s", request, exc.line())
                return TriggerResponse(success=False, message=exc.line())
            except Exception as exc:  # a bug must cost one request, not the node
                rospy.logerr("traypack %s failed: %s: %s\n%s", request, type(exc).__name__, exc, traceback.format_exc())
                return TriggerResponse(success=False, message=f"internal error ({type(exc).__name__}: {exc}); see the node's log")
            self._publish(messages)
            summary = f"{outcome.summary} ({time.monotonic() - t0:.2f} s)"
        for w in outcome.warnings:
            rospy.logwarn("traypack %s: %s", request, w)
        rospy.loginfo("traypack %s: %s", request, summary)
        return TriggerResponse(success=True, message=summary)

    def _messages(self, params: NodeParams, outcome: Outcome, last: Frame, stamp: Any) -> dict[str, Any]:
        """Every message of an outcome, built before anything is published."""
        loc = outcome.localization
        parent = params.tray_parent_frame or params.base_frame
        if parent == params.base_frame:
            T_parent_tray = loc.T_frame_tray
        else:
            T_parent_tray = self._lookup(parent, last.camera_frame, stamp, params.tf_timeout) @ loc.T_camera_tray
        on_tray = [p.name for p in outcome.plan.placed if p.extra.get("status") == "on-tray"]
        return {
            "tf": transform_stamped(T_parent_tray, parent, params.tray_frame, stamp),
            "objects": pose_array([op.T_frame_object for op in outcome.to_place], params.base_frame, stamp),
            "hands": pose_array([op.T_frame_hand for op in outcome.to_place], params.base_frame, stamp),
            "plan": String(dumps_plan(outcome.plan)),
            "poses": String(json.dumps(outcome.poses_json(), indent=1)),
            "markers": footprint_markers(outcome.plan, outcome.footprints, params.tray_frame, rospy.Time(0), on_tray),
        }

    def _publish(self, m: dict[str, Any]) -> None:
        self.tf_static.sendTransform(m["tf"])
        self.pub_plan.publish(m["plan"])
        self.pub_poses.publish(m["poses"])
        self.pub_markers.publish(m["markers"])
        self.pub_hands.publish(m["hands"])
        self.pub_objects.publish(m["objects"])


USAGE = """usage: traypack-ros [ROS remappings and _param:=value ...]   (or: roslaunch traypack traypack.launch ...)

The traypack ROS 1 node (docs/ros.md). Parameters (private, ~name): db, tray_calibration, objects,
objects_file, plan_file, base_frame, camera_frame, tray_frame, tray_parent_frame, rectified, images,
max_image_age, image_timeout, tf_timeout, and the planning / localisation / feedback options of
`traypack pack`, `localize` and `replan`. Services: ~plan, ~localize, ~replan (std_srvs/Trigger).
Image topics: %s and %s (remap them).""" % (HSR_IMAGE, HSR_CAMERA_INFO)


def run(argv: Sequence[str] | None = None) -> None:
    """Start the node and spin until ROS shuts down."""
    args = rospy.myargv(list(argv) if argv is not None else sys.argv)
    if any(a in ("-h", "--help") for a in args[1:]):
        print(USAGE)
        return
    if len(args) > 1:
        print(f"error: unexpected arguments {' '.join(args[1:])}; pass parameters as _name:=value (docs/ros.md)",
              file=sys.stderr)
        sys.exit(2)
    rospy.init_node(NODE_NAME)
    TraypackNode()
    rospy.spin()
