<?xml version="1.0"?>
<!-- The traypack node for an HSR (docs/ros.md):
       source traypack/ros/setup.bash
       roslaunch traypack traypack.launch db:=/path/traypack.sqlite tray:=/path/tray.yml objects:="025_mug 007_tuna_fish_can"
     then: rosservice call /traypack/plan; /traypack/object_poses and /traypack/hand_poses hold the poses. -->
<launch>
  <arg name="db" doc="mask DB file (traypack db / collect)"/>
  <arg name="tray" doc="tray calibration YAML: which markers sit where on the tray (docs/frames.md)"/>
  <arg name="objects" default="" doc="object names for ~plan, separated by spaces or commas"/>
  <arg name="objects_file" default="" doc="or an objects file (one name per line)"/>
  <arg name="plan_file" default="" doc="a plan.json to start with (made offline with traypack pack)"/>
  <arg name="image" default="/hsrb/head_rgbd_sensor/rgb/image_rect_color" doc="image topic (.../compressed: CompressedImage)"/>
  <arg name="camera_info" default="/hsrb/head_rgbd_sensor/rgb/camera_info" doc="its camera_info topic"/>
  <arg name="rectified" default="true" doc="the image is rectified: intrinsics from camera_info P, no distortion"/>
  <arg name="base_frame" default="base_footprint" doc="frame of the published poses"/>
  <arg name="tray_parent_frame" default="" doc="parent of the tray frame on tf (default base_frame; odom or map on a moving base)"/>
  <arg name="images" default="1" doc="latest frames of a still head to combine"/>
  <arg name="time_budget" default="1.0" doc="planner search budget, s (0: constructive plan only)"/>
  <arg name="params" default="" doc="optional YAML file of further node parameters (rosparam), loaded last"/>
  <arg name="node_name" default="traypack"/>
  <arg name="python" default="" doc="interpreter to run the node with, e.g. the ROS venv's python (default: the script's)"/>

  <node pkg="traypack" type="traypack_node" name="$(arg node_name)" output="screen" required="false"
        launch-prefix="$(arg python)">
    <remap from="/hsrb/head_rgbd_sensor/rgb/image_rect_color" to="$(arg image)"/>
    <remap from="/hsrb/head_rgbd_sensor/rgb/camera_info" to="$(arg camera_info)"/>
    <param name="db" type="str" value="$(arg db)"/>
    <param name="tray_calibration" type="str" value="$(arg tray)"/>
    <param name="objects" type="str" value="$(arg objects)"/>
    <param name="objects_file" type="str" value="$(arg objects_file)"/>
    <param name="plan_file" type="str" value="$(arg plan_file)"/>
    <param name="rectified" type="bool" value="$(arg rectified)"/>
    <param name="base_frame" type="str" value="$(arg base_frame)"/>
    <param name="tray_parent_frame" type="str" value="$(arg tray_parent_frame)"/>
    <param name="images" type="int" value="$(arg images)"/>
    <param name="time_budget" type="double" value="$(arg time_budget)"/>
    <rosparam if="$(eval arg('params') != '')" command="load" file="$(arg params)"/>
  </node>
</launch>
