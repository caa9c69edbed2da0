cmake_minimum_required(VERSION 3.5)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

# The PyPI wheels' exported Python targets name the include directory of the machine that built them
# (/opt/python/...): point them at this interpreter's, which CMake rejects a missing path without.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
foreach(dependency builtin_interfaces geometry_msgs std_msgs service_msgs)
  set(target ${dependency}::${dependency}__rosidl_generator_py)
  if(TARGET ${target})
    get_target_property(directories ${target} INTERFACE_INCLUDE_DIRECTORIES)
    list(FILTER directories EXCLUDE REGEX "^/opt/python/")
    list(APPEND directories ${Python3_INCLUDE_DIRS})
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${directories}")
  endif()
endforeach()

# Only TFMessage: the type hash depends on its own definition and its dependencies', not on the
# package's other interfaces, so it equals Jazzy's tf2_msgs/msg/TFMessage.
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES builtin_interfaces geometry_msgs
)

ament_package()
