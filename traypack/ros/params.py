"""The node's parameters (its private ``~name`` parameters), read again at every request.

Every field below is one ROS parameter of the same name. :meth:`NodeParams.read` takes a getter
``get(name, default)`` (``rospy.get_param("~" + name, default)`` in the node) and checks every value, so a
``rosparam set`` between two service calls takes effect at the next call and a bad value is refused with one
line naming the parameter. Sizes in mm, angles in degrees, times in seconds (as in the CLI).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from traypack.errors import BadInput
from traypack.frames.calibration import TrayCalibration, read_tray_calibration
from traypack.frames.localize import LocalizeSettings
from traypack.objects_file import read_objects_file
from traypack.pack import Hand, PackSettings, Tray
from traypack.pack.risk import PlacementError
from traypack.pack.request import PlanRequest
from traypack.pack.robot import RobotProfile, resolve_robot
from traypack.pack.safe import RiskSettings
from traypack.pack.optimise import DEFAULT_TIME_BUDGET_S
from traypack.pack.settings import DEFAULT_GAP_MM
from traypack.pack.portfolio import MAX_WORKERS

#: the most camera frames one request may combine (``~images``)
MAX_IMAGES = 16

Getter = Callable[[str, Any], Any]


@dataclass(frozen=True)
class NodeParams:
    """The node's parameters; see docs/ros.md for each one."""

    # inputs
    db: str = ""  #: mask DB file (required for plan and replan)
    tray_calibration: str = ""  #: tray calibration YAML, the file `traypack localize --tray` reads (required)
    objects: list[str] = field(default_factory=list)  #: object names for ~plan (a list, or one string of names)
    objects_file: str = ""  #: or an objects file (one name per line, `NAME x2`), used when ~objects is empty
    plan_file: str = ""  #: a plan.json to start with (read at start-up; ~localize then works without ~plan)
    # frames and topics
    base_frame: str = "base_footprint"  #: the frame of every published pose
    camera_frame: str = ""  #: the camera's tf frame; "" = the image's header.frame_id
    tray_frame: str = "tray"  #: the tray frame published on tf
    tray_parent_frame: str = ""  #: parent of the tray frame on tf; "" = base_frame (e.g. odom or map when moving)
    rectified: bool = True  #: the image is rectified: intrinsics from camera_info P (no distortion), else K and D
    images: int = 1  #: how many of the latest frames of a static camera to combine
    max_image_age: float = 2.0  #: refuse when the latest frame arrived longer ago than this, s (0 = no limit)
    image_timeout: float = 2.0  #: how long a request waits for its first frame(s) and camera_info, s
    tf_timeout: float = 1.0  #: how long to wait for the camera's transform, s
    # planning (`traypack pack`'s options)
    resolution: float = 1.0
    search_resolution: float = 0.0  #: 0 = the planning grid itself
    margin_mm: float = 0.0
    strategy: str = "compact"
    order: str = "height"
    gap_mm: float = DEFAULT_GAP_MM
    rotations: int = 24
    hand: str = ""  #: "" = the ~robot profile's hand, else hsr; or none, or WIDTH,THICKNESS,OPENING (mm)
    robot: str = ""  #: a robot profile (hand and placement error): a shipped name (hsr) or a YAML file; "" = none
    placement_sigma_mm: float = -1.0  #: the robot's placement error, 1-sigma per axis, mm; -1 = the ~robot's, else 0
    placement_yaw_sigma_deg: float = -1.0  #: its yaw error, 1-sigma, degrees; -1 = the ~robot's, else 0
    max_risk: float = 0.05  #: with a placement error: the plan's P(some collision or overhang) at most this
    time_budget: float = DEFAULT_TIME_BUDGET_S
    seed: int = 0
    workers: int = 1
    wall_cap: float = 0.0  #: 0 = the planner's default cap; inf = none
    # localisation (`traypack localize`'s options)
    clearance_mm: float = 20.0
    corner_refinement: str = ""  #: "" = the tray calibration's
    max_reprojection_px: float = 0.0  #: 0 = the tray calibration's
    # feedback (`traypack replan`'s options)
    observed_margin_mm: float = 1.0
    observed_res_mm: float = 0.5

    @classmethod
    def read(cls, get: Getter) -> NodeParams:
        """All parameters through ``get(name, default)``, type-checked; bad values raise :class:`BadInput`."""
        values: dict[str, Any] = {}
        defaults = cls()
        for f in fields(cls):
            default = getattr(defaults, f.name)
            values[f.name] = _typed(f.name, get(f.name, default), default)
        p = cls(**values)
        p._check()
        return p

    def _check(self) -> None:
        for name in ("resolution", "tf_timeout", "observed_res_mm"):
            if not getattr(self, name) > 0 or not math.isfinite(getattr(self, name)):
                raise BadInput(f"parameter ~{name} must be a positive number, got {getattr(self, name)}",
                               f"set ~{name} to a value > 0")
        for name in ("margin_mm", "clearance_mm", "observed_margin_mm", "max_image_age", "image_timeout",
                     "max_reprojection_px", "search_resolution"):
            if not getattr(self, name) >= 0 or not math.isfinite(getattr(self, name)):
                raise BadInput(f"parameter ~{name} must be 0 or more, got {getattr(self, name)}", f"set ~{name} to a value >= 0")
        if not 1 <= self.images <= MAX_IMAGES:
            raise BadInput(f"parameter ~images must be 1..{MAX_IMAGES}, got {self.images}", "set ~images to 1 (one frame) or a few")
        if not 1 <= self.workers <= MAX_WORKERS:
            raise BadInput(f"parameter ~workers must be 1..{MAX_WORKERS}, got {self.workers}", "set ~workers to 1 or the idle cores")
        if self.wall_cap < 0 or math.isnan(self.wall_cap):
            raise BadInput(f"parameter ~wall_cap must be 0 (default), a positive number of seconds or inf, got {self.wall_cap}",
                           "set ~wall_cap 0")
        for name in ("base_frame", "tray_frame"):
            if not getattr(self, name).strip("/"):
                raise BadInput(f"parameter ~{name} is empty", f"set ~{name} to a tf frame name")

    # -- what the library takes -----------------------------------------------------------------------------
    def calibration(self) -> TrayCalibration:
        """The tray calibration file, read now (so an edited file takes effect at the next request)."""
        if not self.tray_calibration:
            raise BadInput("parameter ~tray_calibration is not set", "set it to the tray calibration YAML (docs/frames.md)")
        return read_tray_calibration(self.tray_calibration)

    def db_path(self) -> Path:
        """The mask DB's path (it must exist)."""
        if not self.db:
            raise BadInput("parameter ~db is not set", "set it to the mask DB file made with `traypack db` / `collect`")
        return Path(self.db)

    def object_names(self) -> list[str]:
        """The objects ~plan plans: ~objects, else the names in ~objects_file."""
        if self.objects:
            return list(self.objects)
        if self.objects_file:
            return read_objects_file(self.objects_file)
        raise BadInput("no objects to plan: ~objects and ~objects_file are empty",
                       "set ~objects to a list of names from the DB, e.g. rosparam set /traypack/objects '[025_mug]'")

    def robot_model(self) -> tuple[Hand | None, PlacementError, RobotProfile | None]:
        """(hand, placement error, profile) of ~robot with ~hand, ~placement_sigma_mm and ~placement_yaw_sigma_deg
        overriding it (as `traypack pack --robot --hand --placement-sigma-mm --placement-yaw-sigma-deg`)."""
        sigma = None if self.placement_sigma_mm == -1 else self.placement_sigma_mm
        yaw = None if self.placement_yaw_sigma_deg == -1 else self.placement_yaw_sigma_deg
        return resolve_robot(self.robot or None, self.hand or None, sigma, yaw)

    def plan_request(self) -> PlanRequest:
        """The planning request of ~plan (`traypack pack`'s, with this node's parameters)."""
        hand, error, profile = self.robot_model()
        settings = PackSettings(strategy=self.strategy, order=self.order, gap_mm=self.gap_mm, rotations=self.rotations,
                                hand=hand, search_res_mm=self.search_resolution or None)
        return PlanRequest(settings, RiskSettings(error, self.max_risk), "native", self.time_budget, self.seed,
                           self.workers, self.wall_cap_s(), profile)

    def pack_settings(self) -> PackSettings:
        """The planner settings (the same defaults as `traypack pack`)."""
        return self.plan_request().settings

    def tray(self, calib: TrayCalibration) -> Tray:
        """The tray to plan on: the calibration's inner size at ~resolution with ~margin_mm, its markers on the
        floor kept free (`traypack pack --tray tray.yml`)."""
        return Tray.from_calibration(calib, self.resolution, self.margin_mm)

    def wall_cap_s(self) -> float | None:
        """The planner's wall-clock cap: None for its default."""
        return self.wall_cap or None

    def localize_settings(self) -> LocalizeSettings:
        """The localisation settings (None: the tray calibration's)."""
        return LocalizeSettings(corner_refinement=self.corner_refinement or None,
                                max_reprojection_px=self.max_reprojection_px or None, clearance_mm=self.clearance_mm)


def _typed(name: str, value: Any, default: Any) -> Any:
    """``value`` as the type of ``default``; anything else is bad input naming ``~name``."""
    def bad(kind: str) -> BadInput:
        return BadInput(f"parameter ~{name} is {value!r}, not {kind}", f"set ~{name} to {kind} (docs/ros.md)")

    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.strip().lower() in ("true", "false"):
            return value.strip().lower() == "true"
        raise bad("true or false")
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int | float) or not float(value).is_integer():
            raise bad("a whole number")
        return int(value)
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, int | float):
            if isinstance(value, str):
                try:
                    return float(value)
                except ValueError:
                    pass
            raise bad("a number")
        return float(value)
    if isinstance(default, list):
        items = re.split(r"[\s,]+", value.strip()) if isinstance(value, str) else value
        if not isinstance(items, list | tuple) or not all(isinstance(v, str) for v in items):
            raise bad("a list of object names (quote names YAML reads as numbers)")
        return [v.strip() for v in items if v.strip()]
    if not isinstance(value, str):
        raise bad("a string")
    return value.strip()
