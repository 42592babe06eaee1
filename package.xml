<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>active_sfm_lines</name>
  <version>0.1.0</version>
  <description>
    Active structure-from-motion for 3D straight lines (Mateus, Tahri, Miraldo, IROS 2018):
    observer of binormalized Pluecker coordinates and eigenvalue-regulating control law for an
    omnidirectional base.
  </description>
  <maintainer email="maintainers@active-sfm-lines.invalid">active_sfm_lines maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every ROS package and Python module the code imports (active_sfm_lines/, launch/);
       test/test_package_xml.py checks this list against the imports. -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <!-- not imported: `ros2 launch active_sfm_lines active_sfm_lines.launch.py` needs it -->
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- rosbags (bags/: record, replay, play) has no rosdep key: it is pip-only,
       `pip install rosbags` (setup.py install_requires names it: rosbags>=0.11). -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>launch_testing</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
