<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>finger_common</name>
  <version>0.1.0</version>
  <description>The ground of the soft-finger stack: topic names and QoS shared by all nodes, message conversion, the controller contract and node wrapper, MCAP bags as rosbag2 writes them, run descriptions and the process launcher. It depends on none of the stack's other packages.</description>
  <maintainer email="maintainers@soft-finger.invalid">Soft-finger control stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <!-- a pip key (mcap-ros2-support brings mcap, lz4, zstandard); docker/Dockerfile skips it and
       pins them from PyPI -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
