<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hexapod_control</name>
  <version>0.1.0</version>
  <description>Trajectory generation (Ruckig) and computed-torque control of the 6-UPS on the machine model of hexapod_kinematics; nodes trajectory, controller, foxglove (the live view over the Foxglove WebSocket protocol); the bringup (launcher and ROS launch file), which also starts the hexapod_sim plant when it is installed.</description>
  <maintainer email="hexapod@example.org">hexapod developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>hexapod_kinematics</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- From PyPI, not rosdep (pip installs them; the Dockerfile too). pip: numba ruckig foxglove-sdk -->
  <!-- The whole-graph entry points (bringup with the plant, demo) use hexapod_sim when it is
       installed; the controller itself installs and runs without the simulator. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
