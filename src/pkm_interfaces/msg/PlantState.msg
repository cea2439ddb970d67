# State of the pkm simulated plant (pkm_plant), published at 10 Hz and at once on every change
# of state, fault, controller or foreign publishers. The controller faults on STATE_FAULT (this
# message, not text on /diagnostics, is how a plant fault reaches it).

# Whole-plant state.
# Tracking the commands of its controller.
uint8 STATE_OK = 0
# Not a fault: no fresh command (command timeout) or the controller is in fault; the plant drops
# its queued commands, decelerates every axis to rest at its acceleration limit and holds.
uint8 STATE_STOPPING = 1
# A latched fault (fault_code, reason, faulted_axes): axes decelerated to rest and held until
# /pkm_plant/reset_faults clears it.
uint8 STATE_FAULT = 2

# What faulted (STATE_FAULT), or FAULT_NONE.
uint8 FAULT_NONE = 0
uint8 FAULT_FOLLOWING_ERROR = 1
uint8 FAULT_BEYOND_TRAVEL = 2
# The encoders give no valid position (fault injection lost_feedback).
uint8 FAULT_FEEDBACK_LOST = 3

std_msgs/Header header

uint8 state
uint8 fault_code
string reason
# Names of the axes with a latched fault (rho1..rho3).
string[] faulted_axes

# Fully qualified name of the node whose joint commands the plant executes ("" = none seen yet).
string controller
# Other nodes publishing on the joint command topic (fully qualified names); their samples are
# refused, not executed.
string[] foreign_publishers
# Joint command samples refused since start because they came from another publisher.
uint32 foreign_commands_refused

# Seconds of plant time since the command in force was due (inf: none yet).
float64 command_age
