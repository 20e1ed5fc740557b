<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>px4_msgs</name>
  <version>2.0.1</version>
  <description>
    The five PX4 uORB messages the planner exchanges with PX4 over the uXRCE-DDS bridge
    (VehicleOdometry, VehicleLocalPosition in; TrajectorySetpoint, OffboardControlMode,
    VehicleCommand out), for environments without px4_msgs. Fields as in PX4 v1.16's
    px4_msgs (github.com/PX4/px4_msgs, branch release/1.16, BSD-3-Clause), so the same type
    names and field layout; only the constants the planner uses are kept. Where px4_msgs of
    the autopilot's release is installed, use that instead.
  </description>
  <maintainer email="maintainers@micrl.invalid">micrl maintainers (placeholder)</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>builtin_interfaces</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
