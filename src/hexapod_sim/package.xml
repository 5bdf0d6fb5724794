<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hexapod_sim</name>
  <version>0.1.0</version>
  <description>The simulated 6-UPS plant (integrators, friction, saturation, end stops, sensors) on the machine model of hexapod_kinematics, the machine as built and a pose tracker, MCAP recorder, replay, report, recover and kinematic calibration; nodes plant, replay.</description>
  <maintainer email="hexapod@example.org">hexapod developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hexapod_kinematics</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- From PyPI, not rosdep (pip installs them; the Dockerfile too). pip: numba mcap mcap-ros2-support -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
