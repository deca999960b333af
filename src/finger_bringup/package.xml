<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>finger_bringup</name>
  <version>0.1.0</version>
  <description>The top of the soft-finger stack: the `finger` CLI (run, evaluate, play, repair, animate, reproduce), the recorder, player and monitor nodes, evaluation and the reproduction's report, launch files and YAML configs.</description>
  <maintainer email="maintainers@soft-finger.invalid">Soft-finger control stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- a pip key (mcap-ros2-support brings mcap, lz4, zstandard); docker/Dockerfile skips it and
       pins them from PyPI -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- the ground, and every package whose nodes `finger run` and the launch file start or whose
       trainings `finger reproduce` runs -->
  <exec_depend>finger_common</exec_depend>
  <exec_depend>finger_sim</exec_depend>
  <exec_depend>fmc_controller</exec_depend>
  <exec_depend>lstm_controller</exec_depend>
  <exec_depend>rl_controller</exec_depend>
  <exec_depend>trainer</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- the bootstrap intervals of `finger reproduce` (scipy.stats.bootstrap) -->
  <exec_depend>python3-scipy</exec_depend>
  <!-- ray (the seeds of `finger reproduce` side by side) has no rosdep key: it comes from PyPI
       (docker/requirements.txt) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
