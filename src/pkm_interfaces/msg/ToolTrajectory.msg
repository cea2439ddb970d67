# A streamed tool trajectory: timed waypoints in the machine's base frame ("pkm_base").
# A new trajectory replaces the one being executed, starting from the current reference.
std_msgs/Header header
ToolWaypoint[] points
