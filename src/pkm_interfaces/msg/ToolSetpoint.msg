# A Cartesian tool setpoint for the pkm machine.
# Units: metres and radians (REP 103). Frame: header.frame_id must be the machine's base frame
# ("pkm_base"); its origin is the isotropic point S, x along actuator 1, y along actuator 2.
# header.stamp is checked against a command timeout: a stale setpoint is refused.
std_msgs/Header header

# Tool centre point in the plane z = 0, metres.
float64 x
float64 y
# Tool rotation about the axis j through the tool centre point, radians.
float64 beta

# Feed rate along the Cartesian path, m/s. 0 selects the controller's default feed;
# a value above the controller's maximum feed is clamped to it.
float64 feed_rate
