<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rl_controller</name>
  <version>0.1.0</version>
  <description>The paper's plain RL controllers (DDPG, DQN, SAC policies saved by the trainer as rl_policy/1 folders) as a controller node; deploying one needs Stable-Baselines3 and torch, not the trainer.</description>
  <maintainer email="maintainers@soft-finger.invalid">Soft-finger control stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>finger_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pip key (docker/Dockerfile skips it and pins it from PyPI, with torch) -->
  <exec_depend>python3-stable-baselines3-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
