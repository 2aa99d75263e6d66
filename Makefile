# The two commands of the README. Both do all the set-up on a fresh clone.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test install install-base ros-deps ros-install ros-test

$(BIN)/python:
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip

$(VENV)/.base-installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[test]'
	touch $@

$(VENV)/.all-installed: pyproject.toml | $(BIN)/python
	$(BIN)/pip install -q -e '.[test,ml,sparrow]'
	touch $(VENV)/.base-installed $@

install-base: $(VENV)/.base-installed
install: $(VENV)/.all-installed

# Main job on shipped data (no camera, no weights, no ../shared needed).
demo: install-base
	$(BIN)/traypack demo --out out/demo

test: install
	$(BIN)/pytest -q

# ROS 1 (docs/ros.md): Debian's ROS packages for Debian's python3, and a venv of that python3 that sees them.
ROS_PY ?= /usr/bin/python3
ROS_VENV := .venv-ros
ROS_APT := ros-core python3-rospy python3-tf2-ros python3-sensor-msgs python3-geometry-msgs \
	python3-visualization-msgs python3-std-srvs python3-venv rosbash

ros-deps:
	$(if $(filter 0,$(shell id -u)),,sudo) env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(ROS_APT)

$(ROS_VENV)/.installed: pyproject.toml
	@$(ROS_PY) -c "import rospy, tf2_ros" 2>/dev/null || { echo "error: $(ROS_PY) cannot import rospy and tf2_ros; install ROS 1 with 'make ros-deps' (apt-get install $(ROS_APT))" >&2; exit 2; }
	$(ROS_PY) -m venv --system-site-packages $(ROS_VENV)
	$(ROS_VENV)/bin/pip install -q -e '.[test]'
	touch $@

ros-install: $(ROS_VENV)/.installed

# The ROS tests (a real roscore on 127.0.0.1); here they must run, not skip.
ros-test: ros-install
	TRAYPACK_REQUIRE_ROS=1 $(ROS_VENV)/bin/pytest -q tests/test_ros_*.py
