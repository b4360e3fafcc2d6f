cmake_minimum_required(VERSION 3.16)
project(ems_dp_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

# msg/ is a link to the repository's top-level msg/ folder: one copy of the definitions.
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/RoutePrediction.msg"
  "msg/SetPoint.msg"
  "msg/Plan.msg"
  "msg/PowertrainState.msg"
  "msg/DriverDemand.msg"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
