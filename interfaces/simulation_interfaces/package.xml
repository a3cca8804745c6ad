<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>simulation_interfaces</name>
  <!-- The definitions are those of ros-simulation/simulation_interfaces 1.5.1 (branch jazzy,
       commit a3c60ff2715dbe5e9d5cddce410d9a7ffe771960), unchanged; only a subset of them. -->
  <version>1.5.1</version>
  <description>
    The subset of the simulation_interfaces standard that flapper_sim serves, with the Jazzy
    release's definitions, for machines without ROS (pip); a ROS workspace uses the released
    package instead (COLCON_IGNORE).
  </description>
  <maintainer email="maintainers@flapper-ros.org">flapper_ros maintainers</maintainer>
  <license>Apache-2.0</license>
  <author email="adam.dabrowski@robotec.ai">Adam Dabrowski</author>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>action_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
