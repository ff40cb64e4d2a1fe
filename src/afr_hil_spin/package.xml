<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>afr_hil_spin</name>
  <version>0.1.0</version>
  <description>Lean spinning of the bench nodes' per-step subscriptions (a reusable wait set beside the rclpy executor).</description>
  <maintainer email="dev@afr-hil.invalid">afr-hil developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
