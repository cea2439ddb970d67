"""The pkm nodes, each a thin shell around a ROS-free core (one node per module).

What a node process and the launcher that supervises it agree on lives here, where both can
import it without rclpy."""

import signal

STACK_DUMP_SIGNAL = signal.SIGUSR1
"""On this signal a node process writes the stack of every thread to stderr (faulthandler) and
runs on. The launcher sends it to a child that has outlived SIGINT and SIGTERM, just before
SIGKILL, so that the log says where the child was stuck."""
