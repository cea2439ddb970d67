# Singularity and performance-region margins of the pkm machine at one pose, with the
# thresholds in force and the watchdog's status (modelled on MoveIt Servo's StatusCode).

# Status codes: the values of MoveIt Servo's StatusCode in Jazzy (moveit_servo/utils/
# datatypes.hpp: INVALID -1, NO_WARNING 0, DECELERATE_FOR_APPROACHING_SINGULARITY 1,
# HALT_FOR_SINGULARITY 2, DECELERATE_FOR_LEAVING_SINGULARITY 3, JOINT_BOUND 6) where they
# exist; Servo's collision codes (4, 5) and POSE_ACHIEVED (7) are not used. STALE_INPUT is
# pkm's own, past Servo's codes. (Humble's servo had JOINT_BOUND 5, DECELERATE_LEAVING 6.)
int8 STATUS_INVALID_INPUT = -1
int8 STATUS_OK = 0
int8 STATUS_DECELERATE_APPROACHING = 1
int8 STATUS_HALT = 2
int8 STATUS_DECELERATE_LEAVING = 3
int8 STATUS_JOINT_BOUND = 6
int8 STATUS_STALE_INPUT = 8

std_msgs/Header header

# Which pose these margins belong to: "commanded" or "measured".
string source

# The pose, metres and radians.
float64 x
float64 y
float64 beta

# Translational stage: velocity amplification factors lambda_1 <= lambda_2 (dimensionless),
# det A / L^2 (parallel singularity at 0), (p - a_i).e_i / L (serial singularity at 0).
float64 lambda_1
float64 lambda_2
float64 det_a
float64 serial_1
float64 serial_2
# Rotational leg: m_a = h / L2 (serial) and m_b (parallel), dimensionless.
float64 m_a
float64 m_b

# Combined normalised margin: 1 at the isotropic point, 0 on the edge of the prescribed
# region (lambda band or the leg-3 threshold), negative outside. binding names the quantity
# that sets it.
float64 margin
string binding

# Thresholds in force.
float64 lambda_min
float64 lambda_max
float64 leg3_min
# On the combined margin: decelerate below decelerate_threshold, halt below halt_threshold;
# when leaving a halt the threshold is multiplied by leaving_multiplier (hysteresis).
float64 decelerate_threshold
float64 halt_threshold
float64 leaving_multiplier

# Velocity scale the watchdog allows, 0 (halt) to 1 (full speed).
float64 velocity_scale

int8 status
string reason
