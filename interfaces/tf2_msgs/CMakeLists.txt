cmake_minimum_required(VERSION 3.5)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

include(${CMAKE_CURRENT_SOURCE_DIR}/../wheel_python_targets.cmake)
use_this_python_for_wheel_targets(builtin_interfaces geometry_msgs std_msgs service_msgs)

# Only TFMessage: the type hash depends on its own definition and its dependencies', not on the
# package's other interfaces, so it equals Jazzy's tf2_msgs/msg/TFMessage.
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_package()
