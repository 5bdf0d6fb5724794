<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hexapod_kinematics</name>
  <version>0.1.0</version>
  <description>The model of a 6-UPS Gough-Stewart platform and the base of the other packages: geometry, inverse kinematics, Jacobians, certified quasi-Newton direct kinematics, singularity and workspace guard, the dynamic model (Pinocchio closed chain, Merlet 9.3), compiled primitives; the shared ROS plumbing (ros/); nodes ik, dk_observer, guard.</description>
  <maintainer email="hexapod@example.org">hexapod developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- From PyPI, not rosdep (pip installs them; the Dockerfile too). pip: numba -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
