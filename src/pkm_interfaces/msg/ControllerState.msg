# State of the pkm IK controller, published at its control rate (like ros2_control's
# controller state: reference, feedback and error, in joint space and in tool space).

# Modes.
uint8 MODE_DISABLED = 0
uint8 MODE_HOLD = 1
uint8 MODE_SETPOINT = 2
uint8 MODE_TRAJECTORY = 3
uint8 MODE_HALTED = 4
uint8 MODE_FAULT = 5

# Status of the last command handled (a refusal keeps its status until the next command).
uint8 STATUS_OK = 0
uint8 STATUS_REFUSED_NON_FINITE = 1
uint8 STATUS_REFUSED_FRAME = 2
uint8 STATUS_REFUSED_STALE = 3
uint8 STATUS_REFUSED_OUTSIDE_WORKSPACE = 4
uint8 STATUS_REFUSED_UNREACHABLE = 5
uint8 STATUS_REFUSED_JOINT_LIMIT = 6
uint8 STATUS_REFUSED_SINGULARITY = 7
uint8 STATUS_REFUSED_DISABLED = 8
uint8 STATUS_HALTED_BY_WATCHDOG = 9
uint8 STATUS_FAULT = 10
uint8 STATUS_REFUSED_HALTED = 11  # a latched halt: commands refused until resume; reason says why
# A trajectory with no waypoints.
uint8 STATUS_REFUSED_EMPTY = 12
# Waypoint times not strictly increasing, or negative.
uint8 STATUS_REFUSED_TIMING = 13
# More waypoints than the controller's max_trajectory_points.
uint8 STATUS_REFUSED_TOO_LARGE = 14

std_msgs/Header header

# Joint order: rho1, rho2, rho3 (metres).
string[] joint_names
float64[] reference_positions
float64[] reference_velocities
float64[] feedback_positions
float64[] error_positions

# Tool space (x, y in metres, beta in radians).
float64[3] reference_tool
float64[3] feedback_tool
float64[3] error_tool
# Where the current move goes (the last accepted setpoint or the trajectory's last point).
float64[3] goal_tool

uint8 mode
uint8 status
# Index of the refused waypoint of a trajectory (0-based), -1 when the refusal is not about one
# waypoint (or there is none).
int32 refused_index
string reason
# Stamp of the last setpoint or trajectory handled (accepted or refused), so that a client can
# match a refusal to the command it sent.
builtin_interfaces/Time last_command_stamp
# True when the reference has reached the goal and the feedback is within tolerance.
bool arrived
