<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ecu_bridge_node</name>
  <version>0.1.0</version>
  <description>The bench's controllers and a CAN bus: ECU bridge in both directions (DBC with E2E-protected frames, supervision, reconnect, BLF/ASC logs), a CAN-only virtual ECU and a CAN link between processes for machines without SocketCAN.</description>
  <maintainer email="dev@afr-hil.invalid">afr-hil developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>afr_hil_common</exec_depend>
  <exec_depend>afr_hil_spin</exec_depend>
  <exec_depend>afr_hil_msgs</exec_depend>
  <exec_depend>afr_controller_node</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-cantools-pip</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-crccheck-pip</exec_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
