<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>phantom</name>
  <version>0.1.0</version>
  <description>Phantom: under-canopy navigation for small agricultural rovers (Rust, ROS 2 Jazzy).</description>
  <maintainer email="phantom@example.invalid">Phantom developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <export>
    <build_type>ament_cargo</build_type>
  </export>
</package>
