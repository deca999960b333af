<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>finger_sim</name>
  <version>0.1.0</version>
  <description>FEM simulation of a pneumatic soft finger (plane strain; quadratic triangles, Neo-Hookean and corotational laws, follower pressure, wall contact, SDIRK2 stepping, and its reduced-order model) whose output is the tip angle.</description>
  <maintainer email="maintainers@soft-finger.invalid">Soft-finger control stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>finger_common</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosdep installs this one with pip (unpinned); docker/Dockerfile skips it and pins it from PyPI -->
  <exec_depend>python3-triangle-pip</exec_depend>
  <!-- numba (rosdep's python3-numba is Ubuntu's older numba) and qdldl (no rosdep key) come from
       PyPI at the versions in constraints.txt: docker/requirements.txt -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
