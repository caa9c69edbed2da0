# The PyPI wheels' exported Python targets name the include directory of the machine that built them
# (/opt/python/...): point them at this interpreter's, which CMake rejects a missing path without.
# Included by each message package here (scripts/bootstrap.sh builds them against .venv).
find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module)
function(use_this_python_for_wheel_targets)
  foreach(dependency ${ARGN})
    set(target ${dependency}::${dependency}__rosidl_generator_py)
    if(TARGET ${target})
      get_target_property(directories ${target} INTERFACE_INCLUDE_DIRECTORIES)
      list(FILTER directories EXCLUDE REGEX "^/opt/python/")
      list(APPEND directories ${Python3_INCLUDE_DIRS})
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${directories}")
    endif()
  endforeach()
endfunction()
