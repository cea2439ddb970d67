"""Exit codes of `./pkm`, in one place (`cli/main.py` maps the errors of `pkm_controller.errors`
to them). 1 means "the command ran and the outcome is not ok" (an unreachable pose, a refused
move); the others mean the command itself could not do its job."""

EXIT_OK = 0
EXIT_NOT_OK = 1
EXIT_USAGE = 2
EXIT_CONFIG = 3
EXIT_INPUT = 4
EXIT_BAG = 5
EXIT_ROS = 6
EXIT_TIMEOUT = 7
EXIT_HALTED = 8
"""The machine stopped the command: a latched halt (`./pkm halt`, an interrupted client, a stale
input; `./pkm resume` goes on) or a fault (`./pkm reset`), during the command or before it."""
EXIT_MACHINE_UP = 9
"""A machine is already up on the DDS domain: nothing was started (`up`), nothing played (`replay`)."""
EXIT_NODE_SILENT = 10
"""`./pkm up` stopped the machine because a node stopped responding (named on stderr)."""
EXIT_INTERRUPTED = 130
"""SIGINT (Ctrl-C) or SIGTERM; `move` and `run` first halt the motion they started."""
