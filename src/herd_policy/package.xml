<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>herd_policy</name>
  <version>0.1.0</version>
  <description>Local-view renderer, reward, double DQN with prioritized replay, trainer, evaluation, shipped models and the policy node.</description>
  <maintainer email="herd-dev@example.com">herd developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>herd_sim</exec_depend>
  <exec_depend>herd_planner</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-torch</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
