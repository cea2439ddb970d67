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
EXIT_MACHINE_UP = 8
"""A machine is already up on the DDS domain: nothing was started (`up`), nothing played (`replay`)."""
EXIT_NODE_SILENT = 9
"""`./pkm up` stopped the machine because a node stopped responding (named on stderr)."""
EXIT_INTERRUPTED = 130
