# Source this file (bash) to run the traypack node with rosrun / roslaunch (docs/ros.md): it puts the traypack
# ROS package (this folder) on ROS_PACKAGE_PATH and activates the ROS venv that `make ros-install` made.
_traypack_ros="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
case ":${ROS_PACKAGE_PATH:-}:" in
  *":${_traypack_ros}:"*) ;;
  *) export ROS_PACKAGE_PATH="${_traypack_ros}${ROS_PACKAGE_PATH:+:${ROS_PACKAGE_PATH}}" ;;
esac
if [ -f "${_traypack_ros}/../../.venv-ros/bin/activate" ]; then
  . "${_traypack_ros}/../../.venv-ros/bin/activate"
else
  echo "traypack: no ROS venv at ${_traypack_ros}/../../.venv-ros; run 'make ros-install' in the repository" >&2
fi
unset _traypack_ros
