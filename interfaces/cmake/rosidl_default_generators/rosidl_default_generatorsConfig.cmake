# rosidl_default_generators for the interface packages of interfaces/, as
# interfaces/build_into_venv.sh builds them (it points rosidl_default_generators_DIR here):
# only what rclpy uses on the pip path. The C messages (rosidl_generator_c, with the type
# descriptions it needs), the Fast DDS C typesupport (rmw_fastrtps_cpp serialises rclpy's
# messages through it), the C introspection typesupport, the C typesupport that dispatches
# between the two, and the Python package. No C++ message headers and no C++ typesupports:
# nothing on this path includes or loads them.
#
# The dependencies' CMake configs find the C++ generators too (action_msgs' exports name
# rosidl_generator_cpp), and each generator registers itself when found, so the list of
# registered generators is cut to these when rosidl_generate_interfaces() runs; the order
# stays the registration's (each generator after the ones it consumes).
find_package(ament_cmake_core REQUIRED)
find_package(rosidl_cmake REQUIRED)
set(TCP_ROSIDL_GENERATORS
  rosidl_generator_type_description
  rosidl_generator_c
  rosidl_typesupport_fastrtps_c
  rosidl_typesupport_introspection_c
  rosidl_typesupport_c
  rosidl_generator_py)
foreach(_pkg ${TCP_ROSIDL_GENERATORS})
  find_package(${_pkg} REQUIRED)
endforeach()

# rosidl_cmake's macro stays callable as _rosidl_generate_interfaces (CMake keeps the
# previous definition of a redefined command under that name).
macro(rosidl_generate_interfaces)
  set(_tcp_kept)
  foreach(_tcp_ext ${AMENT_EXTENSIONS_rosidl_generate_idl_interfaces})
    string(REPLACE ":" ";" _tcp_ext_parts "${_tcp_ext}")
    list(GET _tcp_ext_parts 0 _tcp_ext_pkg)
    if(_tcp_ext_pkg IN_LIST TCP_ROSIDL_GENERATORS)
      list(APPEND _tcp_kept "${_tcp_ext}")
    endif()
  endforeach()
  set(AMENT_EXTENSIONS_rosidl_generate_idl_interfaces ${_tcp_kept})
  _rosidl_generate_interfaces(${ARGV})
endmacro()
set(rosidl_default_generators_FOUND TRUE)
