<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>trainer</name>
  <version>0.1.0</version>
  <description>Gymnasium environments of the finger's tracking task and the training of its controllers (FMC with DDPG, DQN, SAC; the plain RL baselines; LSTM; PI tuning; the direct FMC).</description>
  <maintainer email="maintainers@soft-finger.invalid">Soft-finger control stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>finger_common</exec_depend>
  <exec_depend>finger_sim</exec_depend>
  <exec_depend>fmc_controller</exec_depend>
  <exec_depend>lstm_controller</exec_depend>
  <exec_depend>rl_controller</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip keys (docker/Dockerfile skips them and pins them from PyPI, with torch, tqdm, rich, tensorboard) -->
  <exec_depend>python3-gymnasium-pip</exec_depend>
  <exec_depend>python3-stable-baselines3-pip</exec_depend>
  <!-- cma (CMA-ES, `trainer direct`) has no rosdep key: it comes from PyPI (docker/requirements.txt) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
