<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>nav2_msgs</name>
  <version>1.3.0</version>
  <description>
    nav2_msgs/action/ComputePathToPose alone, for environments that install ROS 2 from the
    PyPI wheels, which do not ship nav2_msgs. Same definition as ROS 2 Jazzy's nav2_msgs
    (Nav2 1.3, Apache-2.0), so a Nav2 client or the nav2 command line talks to the planner's
    action server unchanged. Where ros-jazzy-nav2-msgs is installed, use that instead.
  </description>
  <maintainer email="maintainers@micrl.invalid">micrl maintainers (placeholder)</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>action_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
