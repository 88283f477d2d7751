<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fdi_monitor</name>
  <version>0.1.0</version>
  <description>Online observer-based fault detection and isolation (FDI) for ROS 2: DFIM drive
    (adaptive PI multiobserver) and satellite attitude (fuzzy descriptor PMID/PD observers).</description>
  <maintainer email="fdi-monitor@example.org">fdi_monitor developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- cvxpy, numba and mcap are used too but have no rosdep key we could verify; install
       them with `pip install cvxpy numba mcap` (README, "Under ROS 2 Jazzy"). -->

  <test_depend>python3-pytest</test_depend>
  <!-- The tests also use rosbags (pip) as an independent CDR/bag implementation. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
