<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>
    tf2_msgs/msg/TFMessage alone, for environments that install ROS 2 from the PyPI wheels,
    which do not ship tf2_msgs. Same definition, so the same type hash, as ROS 2 Jazzy's
    tf2_msgs: a node publishing it is heard by RViz and tf2 on a full ROS install. Where
    ros-jazzy-tf2-msgs is installed, use that instead (micrl's packages only depend on it).
  </description>
  <maintainer email="maintainers@micrl.invalid">micrl maintainers (placeholder)</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
