cmake_minimum_required(VERSION 3.8)
project(pkm_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

# Services are the standard ones (std_srvs Trigger and SetBool), as ros2_control and most drivers
# use: no custom service types.
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ToolSetpoint.msg"
  "msg/ToolWaypoint.msg"
  "msg/ToolTrajectory.msg"
  "msg/SingularityMargins.msg"
  "msg/ControllerState.msg"
  "msg/PlantState.msg"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
