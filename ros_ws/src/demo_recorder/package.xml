<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>demo_recorder</name>
  <version>0.2.0</version>
  <description>Records demonstrations to rosbag2/MCAP, generates expert datasets, loads bags and replays them in Rerun.</description>
  <!-- Placeholder: set the name and e-mail of whoever releases this package (bloom and the
       build farm write to it); .invalid (RFC 2606) delivers nowhere. -->
  <maintainer email="dev@micrl.invalid">micrl developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key is a ROS package of Jazzy or a key of rosdistro's rosdep/python.yaml
       (tests/test_package_xml.py lists them with the rosdistro commit they were read from).
       No rosdep key exists for `mcap` or `rerun-sdk`: pip installs them from
       requirements.txt (mcap also comes with mcap-ros2-support's pip package, below). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- message types recorded by default (imported by name) and written by generate -->
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- launch/record.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>drone_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the chunk bounds of mcap_read.py unpack zstd and lz4 themselves -->
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <!-- pip key: rosdep installs the rosbags wheel -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- pip key; its wheel depends on mcap (the reader and writer bag.py and loader.py use) -->
  <exec_depend>mcap-ros2-support</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
