<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pam_control</name>
  <version>0.1.0</version>
  <description>
    Adaptive fuzzy sliding mode control (AFSMC) of an antagonistic pneumatic-artificial-muscle
    joint: valve and angle-sensor drivers over CAN, reference generation, the AFSMC/SMC/PID
    controller and a fake rig that emulates the plant and its CAN devices.
  </description>
  <maintainer email="pam-control@example.org">pam_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <!-- CANopen stack (SDO, EDS/DCF) on python-can: rosdistro's rosdep/python.yaml has no
       python3-canopen key, only canopen-pip (rosdep installs the PyPI package with pip). -->
  <exec_depend>canopen-pip</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- launch/pam_control.launch.py (ros2 launch) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Every key must resolve with rosdep: test/test_package.py checks them against a
       documented allow-list. ruff (the lint test) has no rosdep key: it comes from
       requirements/*.txt, and the lint test skips where it is not installed. -->
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
