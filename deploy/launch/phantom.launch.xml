<?xml version="1.0"?>
<!--
  Phantom on the robot: one navigation node and the recorder.

    ros2 launch phantom phantom.launch.xml                        under_canopy + record
    ros2 launch phantom phantom.launch.xml mode:=row_change       row_change + record
    ros2 launch phantom phantom.launch.xml mode:=field            field (whole field) + record
    ros2 launch phantom phantom.launch.xml mode:=waypoint record:=false
    ros2 launch phantom phantom.launch.xml lidar_topic:=/livox/points imu_topic:=/imu/data

  Params come from the installed package (share/phantom/params/<mode>.yaml, record.yaml);
  point params_file at your own copy to change them without reinstalling. The sensor remaps
  apply to both nodes, so the bag holds the topics the robot actually drove on. systemd runs
  this file at boot (deploy/systemd/phantom.service).
-->
<launch>
  <arg name="mode" default="under_canopy"
       description="navigation node: a task's (under_canopy | row_change | waypoint) or field"/>
  <arg name="params_file" default="$(find-pkg-share phantom)/params/$(var mode).yaml"
       description="params of the navigation node (ROS 2 params-file layout)"/>
  <arg name="record" default="true" description="also run the recorder"/>
  <arg name="record_params_file" default="$(find-pkg-share phantom)/params/record.yaml"
       description="params of the recorder (topics, output, splitting)"/>
  <arg name="lidar_topic" default="/livox/lidar" description="Livox PointCloud2 (xfer_format 0)"/>
  <arg name="imu_topic" default="/bno055/imu" description="sensor_msgs/Imu"/>
  <arg name="odom_topic" default="/dlio/odom_node/odom" description="nav_msgs/Odometry"/>
  <arg name="cmd_vel_topic" default="/cmd_vel" description="where the base listens for commands"/>

  <!-- respawn: a crashed navigation node comes back in 2 s (it publishes zero until its
       inputs are fresh again); the base's own cmd_vel timeout covers the gap. -->
  <node pkg="phantom" exec="$(var mode)" name="$(var mode)" output="screen"
        respawn="true" respawn_delay="2.0">
    <param from="$(var params_file)"/>
    <remap from="/livox/lidar" to="$(var lidar_topic)"/>
    <remap from="/bno055/imu" to="$(var imu_topic)"/>
    <remap from="/dlio/odom_node/odom" to="$(var odom_topic)"/>
    <remap from="/cmd_vel" to="$(var cmd_vel_topic)"/>
  </node>

  <node pkg="phantom" exec="record" name="record" output="screen" if="$(var record)">
    <param from="$(var record_params_file)"/>
    <remap from="/livox/lidar" to="$(var lidar_topic)"/>
    <remap from="/bno055/imu" to="$(var imu_topic)"/>
    <remap from="/dlio/odom_node/odom" to="$(var odom_topic)"/>
    <remap from="/cmd_vel" to="$(var cmd_vel_topic)"/>
  </node>
</launch>
