# The PyPI wheels' CMake exports name the Python and numpy include directories of the
# machine that built them; point every imported Python typesupport target of the given
# packages at this build's (TCP_PYTHON_INCLUDE_DIRS, set by build_into_venv.sh).
#
#   tcp_point_python_includes(builtin_interfaces std_msgs ...)
function(tcp_point_python_includes)
  if(DEFINED TCP_PYTHON_INCLUDE_DIRS)
    foreach(_dep ${ARGN})
      if(TARGET ${_dep}::${_dep}__rosidl_generator_py)
        set_target_properties(${_dep}::${_dep}__rosidl_generator_py PROPERTIES
          INTERFACE_INCLUDE_DIRECTORIES "${TCP_PYTHON_INCLUDE_DIRS}")
      endif()
    endforeach()
  endif()
endfunction()
