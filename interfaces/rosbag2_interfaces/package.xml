<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rosbag2_interfaces</name>
  <version>0.26.5</version>
  <description>
    rosbag2_interfaces: the player control services of ROS 2 Jazzy's rosbag2 that snake-bag play
    serves, built here from their definitions because the package is not on PyPI. In a ROS install
    the system's rosbag2_interfaces is used instead (interfaces/ has a COLCON_IGNORE).
  </description>
  <maintainer email="dev@underwater-snake.local">underwater_snake maintainers</maintainer>
  <license>Apache License 2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>builtin_interfaces</depend>
  <depend>service_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
