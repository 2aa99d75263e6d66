"""Helpers of the ROS tests: skip where ROS 1 is absent (fail instead under `make ros-test`), and a real roscore
on 127.0.0.1 with a free port, private ROS_HOME and logs."""

from __future__ import annotations

import importlib
import os
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

ROS_MODULES = ("rospy", "tf2_ros", "sensor_msgs.msg", "geometry_msgs.msg", "visualization_msgs.msg", "std_srvs.srv")
#: where `make ros-test` sets this, a missing ROS fails the tests instead of skipping them
REQUIRE_ENV = "TRAYPACK_REQUIRE_ROS"


def require_ros(executables: tuple[str, ...] = ()) -> None:
    """Skip the calling test module when ROS 1 is not importable (or an executable is not on PATH)."""
    missing = []
    for mod in ROS_MODULES:
        try:
            importlib.import_module(mod)
        except ImportError:
            missing.append(mod.split(".")[0])
    missing += [exe for exe in executables if shutil.which(exe) is None]
    if missing:
        msg = (f"ROS 1 is absent here ({', '.join(missing)}): the ROS tests run with `make ros-test` after "
               "`make ros-deps` (docs/ros.md)")
        if os.environ.get(REQUIRE_ENV):
            pytest.fail(msg, pytrace=False)
        pytest.skip(msg, allow_module_level=True)


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class RosCore:
    """`roscore -p PORT` (master, parameter server, rosout) on 127.0.0.1 in its own process group."""

    def __init__(self, home: Path, timeout_s: float = 30.0) -> None:
        home.mkdir(parents=True, exist_ok=True)
        self.home = home
        last = ""
        for _ in range(3):  # the free port may be taken again before roscore binds it
            self.port = free_port()
            self.uri = f"http://127.0.0.1:{self.port}"
            self.env = {k: v for k, v in os.environ.items() if k not in ("ROS_HOSTNAME", "ROS_NAMESPACE")}
            self.env.update(ROS_MASTER_URI=self.uri, ROS_IP="127.0.0.1", ROS_HOME=str(home),
                            ROS_LOG_DIR=str(home / "log"), PYTHONUNBUFFERED="1")
            self.log = home / f"roscore-{self.port}.log"
            self.proc = subprocess.Popen(["roscore", "-p", str(self.port)], env=self.env, stdin=subprocess.DEVNULL,
                                         stdout=self.log.open("wb"), stderr=subprocess.STDOUT, start_new_session=True)
            if self._wait(timeout_s):
                return
            last = self.log.read_text(errors="replace")[-2000:]
            self.stop()
        raise RuntimeError(f"roscore did not come up:\n{last}")

    def _wait(self, timeout_s: float) -> bool:
        import rosgraph

        master = rosgraph.Master("/traypack_test_probe", master_uri=self.uri)
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            if self.proc.poll() is not None:
                return False
            try:
                master.getPid()
                if master.lookupNode("/rosout"):
                    return True
            except Exception:  # not up yet (connection refused, rosout not registered)
                pass
            time.sleep(0.2)
        return False

    def stop(self) -> None:
        """SIGINT to roscore's process group, then SIGKILL if it has not exited within 15 s."""
        stop_group(self.proc, 15.0)


def stop_group(proc: subprocess.Popen, timeout_s: float) -> None:  # type: ignore[type-arg]
    """Stop a process started with ``start_new_session=True`` and its children: SIGINT, then SIGKILL."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)
    except ProcessLookupError:
        pass
