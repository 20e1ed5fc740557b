cmake_minimum_required(VERSION 3.16)
project(px4_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)

# The ROS 2 PyPI wheels export their Python typesupport targets with the include paths of
# the machine that built them (/opt/python/cp311-cp311/...); point those at this
# interpreter's headers and numpy's. A no-op on a ROS install, whose paths exist.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
get_property(imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(target IN LISTS imported)
  get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
  if(dirs AND dirs MATCHES "^/opt/python/")
    set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES
      "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/VehicleOdometry.msg"
  "msg/VehicleLocalPosition.msg"
  "msg/TrajectorySetpoint.msg"
  "msg/OffboardControlMode.msg"
  "msg/VehicleCommand.msg"
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
