"""traypack on the robot: a ROS 1 node (rospy, tf2) that plans, localises the tray and publishes poses.

``traypack.ros.node`` is the only module of traypack that imports rospy; ``params`` and ``session`` hold the
node's parameters and its requests (plan, localize, replan) on the library alone, so they run and are tested
without ROS; ``convert`` and ``rviz`` turn traypack's values into ROS messages. How to run it on an HSR:
docs/ros.md.
"""

from __future__ import annotations

import sys

#: the Debian packages of ROS 1 the node needs (docs/ros.md)
APT_PACKAGES = ("ros-core python3-rospy python3-tf2-ros python3-sensor-msgs python3-geometry-msgs "
                "python3-visualization-msgs python3-std-srvs python3-venv rosbash")


def main() -> None:
    """The ``traypack-ros`` command: run the node, or say in one line why ROS is not there."""
    try:
        from traypack.ros.node import run
    except ImportError as exc:
        print(f"error: cannot import {exc.name or 'rospy'} in {sys.executable}; install ROS 1 (apt-get install "
              f"{APT_PACKAGES}) and run the node from the ROS venv, `make ros-install` (docs/ros.md)", file=sys.stderr)
        sys.exit(2)
    run()
