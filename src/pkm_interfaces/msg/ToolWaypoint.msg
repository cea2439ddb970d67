# One timed waypoint of a streamed tool trajectory. Metres and radians.
# Time of this waypoint measured from the trajectory's header.stamp (or from receipt when the
# stamp is zero), like trajectory_msgs/JointTrajectoryPoint.
builtin_interfaces/Duration time_from_start
float64 x
float64 y
float64 beta
# Feed rate toward this waypoint, m/s; 0 means the controller's default feed.
float64 feed_rate
