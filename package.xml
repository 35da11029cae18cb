<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rattle_sim</name>
  <version>0.1.0</version>
  <description>Driveline gear-rattle simulator (Yoon &amp; Kim 2015) for ROS 2</description>
  <maintainer email="dev@rattle-sim.invalid">rattle_sim maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <!-- Python packages with a rosdep key (rosdistro's rosdep/python.yaml) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- the pytest plugin (rattle_sim.testing) that other packages' tests use -->
  <exec_depend>python3-pytest</exec_depend>
  <!--
    mcap, dask, distributed and pyarrow have no rosdep key: install them with pip, at the
    versions pinned in requirements.txt (the recipe of docs/guides/install-ros.md
    does). The system packages rosdep installs may be older than the pinned versions the
    package is tested with; the recipe's pip line installs those over them.
  -->

  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>mcap-ros2-support</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
