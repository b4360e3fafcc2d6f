<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ems_dp</name>
  <version>0.1.0</version>
  <description>Predictive energy management for plug-in hybrids with lookup-table-based dynamic programming:
    planner, simulated powertrain, route provider and MCAP recorder nodes.</description>
  <maintainer email="ems-dp@users.noreply.github.com">ems_dp developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS client library and interfaces the nodes use -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ems_dp_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- the launch files in share/ems_dp/launch -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- numerical core, configuration, bags (MCAP with zstd/lz4 chunks) and reports -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <!-- PyPI only (pinned in requirements.txt): rosdep's pip keys -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-mcap-ros2-support-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>ruff-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
