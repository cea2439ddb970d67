# A streamed tool trajectory: timed waypoints in the machine's base frame ("pkm_base").
# A new trajectory replaces the one being executed, starting from the current reference,
# unless its first waypoint is the last waypoint of the one being executed: then it continues
# it (its waypoints are appended; the motion blends on through that waypoint).
std_msgs/Header header
ToolWaypoint[] points
