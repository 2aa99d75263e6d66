<?xml version="1.0"?>
<package format="2">
  <name>traypack</name>
  <version>0.1.0</version>
  <description>traypack's ROS 1 node: plans where a home-service robot (HSR) puts objects on a tray, localises the
    tray by its ArUco markers in the head camera and publishes the object poses and hand targets.</description>
  <maintainer email="traypack@example.org">traypack</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>catkin</buildtool_depend>
  <exec_depend>rospy</exec_depend>
  <exec_depend>tf2_ros</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
</package>
