cmake_minimum_required(VERSION 3.5)
project(rosbag2_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(service_msgs REQUIRED)  # services depend on it: its target is patched below too

include(${CMAKE_CURRENT_SOURCE_DIR}/../wheel_python_targets.cmake)
use_this_python_for_wheel_targets(builtin_interfaces service_msgs)

# The player's control services under rosbag2's names and definitions, so `ros2 service call
# /rosbag2_player/resume rosbag2_interfaces/srv/Resume` works against snake-bag play as against
# ros2 bag play. Each type hash depends on its own definition only, so they equal Jazzy's.
rosidl_generate_interfaces(${PROJECT_NAME}
  "srv/GetRate.srv"
  "srv/IsPaused.srv"
  "srv/Pause.srv"
  "srv/PlayNext.srv"
  "srv/Resume.srv"
  "srv/SetRate.srv"
  "srv/TogglePaused.srv"
  DEPENDENCIES builtin_interfaces
)

ament_package()
