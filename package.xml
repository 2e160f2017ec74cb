<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>diver_follow</name>
  <version>0.1.0</version>
  <description>
    Find, track and follow a scuba diver with a camera: directional Fourier detection of the
    1-2 Hz flipper kick, an Unscented Kalman Filter on the diver's image position, and a safe
    PID visual servo producing thrust commands.
  </description>
  <maintainer email="diver-follow@example.org">diver_follow maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Only keys that exist in rosdistro (test/test_package_xml.py checks them against
       test/fixtures/rosdistro_keys.txt). rosbags has no rosdep key: install it with pip
       (README, "On a ROS 2 Jazzy install"); so has mcap, used by the tests only. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-filterpy-pip</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-scipy</test_depend>
  <test_depend>ament_flake8</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
