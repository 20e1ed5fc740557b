<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>drone_sim</name>
  <version>0.2.0</version>
  <description>PyBullet replica of the M-ICRL drone arena, the AR.Drone 2.0 model, an expert pilot and the sim node.</description>
  <!-- Placeholder: set the name and e-mail of whoever releases this package (bloom and the
       build farm write to it); .invalid (RFC 2606) delivers nowhere. -->
  <maintainer email="dev@micrl.invalid">micrl developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a ROS package of Jazzy or a key of rosdistro's rosdep/python.yaml
       (tests/test_package_xml.py lists them with the rosdistro commit they were read from). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <!-- /tf; no pip wheel (make builds interfaces/tf2_msgs): without it the sim publishes no /tf -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- launch/sim.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip key: rosdep installs the pybullet wheel (no Debian/Ubuntu package) -->
  <exec_depend>python3-pybullet-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
