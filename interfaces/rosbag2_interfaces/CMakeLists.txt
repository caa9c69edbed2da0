cmake_minimum_required(VERSION 3.5)
project(rosbag2_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(service_msgs REQUIRED)  # services depend on it: its target is patched below too

# The PyPI wheels' exported Python targets name the include directory of the machine that built them
# (/opt/python/...): point them at this interpreter's, which CMake rejects a missing path without.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
foreach(dependency builtin_interfaces service_msgs)
  set(target ${dependency}::${dependency}__rosidl_generator_py)
  if(TARGET ${target})
    get_target_property(directories ${target} INTERFACE_INCLUDE_DIRECTORIES)
    list(FILTER directories EXCLUDE REGEX "^/opt/python/")
    list(APPEND directories ${Python3_INCLUDE_DIRS})
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${directories}")
  endif()
endforeach()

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
