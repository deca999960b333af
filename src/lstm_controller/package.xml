<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>lstm_controller</name>
  <version>0.1.0</version>
  <description>LSTM inverse-model controllers for the soft finger (the paper's section 3): an LSTM maps (theta_t, theta_t+1) to the pressure u_t; open loop feeds the reference pair, closed loop the measured angle and the next reference. Includes the model files and a shipped default model; the data collection and training are the trainer package's (trainer lstm).</description>
  <maintainer email="maintainers@soft-finger.invalid">Soft-finger control stack maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>finger_common</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- torch (CPU build) comes from PyPI (pip install torch); there is no rosdep key for the pip wheel. -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
