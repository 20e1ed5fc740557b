<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>micrl_planner</name>
  <version>0.2.0</version>
  <description>M-ICRL planner: learns reward and constraints from one demonstration with meta-priors.</description>
  <!-- Placeholder: set the name and e-mail of whoever releases this package (bloom and the
       build farm write to it); .invalid (RFC 2606) delivers nowhere. -->
  <maintainer email="dev@micrl.invalid">micrl developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a ROS package of Jazzy or a key of rosdistro's rosdep/python.yaml
       (tests/test_package_xml.py lists them with the rosdistro commit they were read from). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- the ComputePathToPose action (make builds it where ROS is from PyPI); px4_msgs, for
       the px4 option only, is not declared: no distribution releases it (a PX4 workspace has it,
       make builds it from interfaces/px4_msgs) -->
  <exec_depend>nav2_msgs</exec_depend>
  <!-- launch/adapt_sim.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>drone_sim</exec_depend>
  <exec_depend>demo_recorder</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- Ubuntu's python3-torch; the venv pins torch 2.13.0 (CPU build) in requirements.lock -->
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- pip key: rosdep installs the pymavlink wheel -->
  <exec_depend>python3-pymavlink-pip</exec_depend>
  <!-- serial MAVLink links (pyserial) -->
  <exec_depend>python3-serial</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
