<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vbi</name>
  <version>0.1.0</version>
  <description>
    Vehicle–bridge interaction simulator after Marchesiello, Fasana, Garibaldi and Piombo (J. Sound Vib., 1999):
    multi-span continuous plate bridge (Rayleigh–Ritz modes), seven-DOF vehicle, rough road, iterative coupling,
    as ROS 2 nodes publishing virtual mid-span sensors and recording MCAP logs.
  </description>
  <maintainer email="dev@vbi.local">VBI developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pydantic</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-threadpoolctl</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
