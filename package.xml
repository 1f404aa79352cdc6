<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gait_support</name>
  <version>0.1.0</version>
  <description>
    ROS 2 nodes that decompose the vertical ground-reaction force of walking into the contributions
    of each muscle, gravity, velocity forces, ligaments and other actuators (Anderson and Pandy 2003),
    with MCAP recording and replay.
  </description>
  <maintainer email="gait-support@example.org">gait_support developers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_python</buildtool_depend>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>gait_support_msgs</exec_depend>
  <exec_depend>rmw_fastrtps_cpp</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <!-- PyPI only (no rosdep keys): mcap, mcap-ros2-support, zstandard, rerun-sdk; see requirements.in -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
