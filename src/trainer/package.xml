<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>trainer</name>
  <version>0.1.0</version>
  <description>Gymnasium environments of the finger's tracking task and the training of its controllers (FMC with DDPG, DQN, SAC; LSTM; PI tuning).</description>
  <maintainer email="maintainers@soft-finger.invalid">Soft-finger control stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>finger_sim</exec_depend>
  <exec_depend>fmc_controller</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- gymnasium and stable-baselines3 come from PyPI -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
