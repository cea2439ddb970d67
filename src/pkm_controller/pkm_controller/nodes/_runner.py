# mypy: disable-error-code="no-untyped-call,attr-defined"
"""What every pkm node shares: the Jazzy main() pattern, parameter helpers, a look-ahead pose.

Kept out of the node classes so that each node file holds one node and nothing else.
"""

from __future__ import annotations

import math
import signal
from collections.abc import Callable, Sequence
from typing import Any

Pose = tuple[float, float, float]


def run_node(factory: Callable[[], Any], args: Sequence[str] | None = None) -> None:
    """rclpy.init, spin one node, shut down cleanly on Ctrl-C, SIGTERM or external shutdown
    (the demo_nodes_py pattern of Jazzy)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    # rclpy's default signal handlers (SignalHandlerOptions.ALL) turn SIGINT and SIGTERM into a
    # context shutdown, which ends the spin with ExternalShutdownException.
    rclpy.init(args=list(args) if args is not None else None)
    node = None
    try:
        node = factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # A second Ctrl-C (a terminal and a process manager both signal) must not cut the
        # clean-up short.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()


def declare(node: Any, name: str, default: Any, description: str, *, read_only: bool = False,
            kind: int | None = None) -> Any:
    """Declare a parameter with a description (read_only: not settable while running; kind: a
    ParameterType for defaults whose type rclpy cannot infer, such as string arrays); return its
    value (from YAML or -p overrides)."""
    from rcl_interfaces.msg import ParameterDescriptor

    descriptor = ParameterDescriptor(description=description, read_only=read_only)
    if kind is not None:
        descriptor.type = kind
    node.declare_parameter(name, default, descriptor)
    return node.get_parameter(name).value


def declare_watchdog_config(node: Any, stale_timeout_s: float) -> Any:
    """Declare the three hysteresis thresholds (on the combined margin) that the controller and
    the watchdog both apply, and return the safety.WatchdogConfig they make (validated there)."""
    from pkm_controller import safety

    defaults = safety.WatchdogConfig()
    decelerate = declare(node, "decelerate_threshold", defaults.decelerate_threshold,
                         "combined margin below which approaching motion slows, dimensionless")
    halt = declare(node, "halt_threshold", defaults.halt_threshold,
                   "combined margin at which approaching motion halts, dimensionless")
    leaving = declare(node, "leaving_multiplier", defaults.leaving_multiplier,
                      "decelerate_threshold factor when leaving (hysteresis), >= 1")
    return safety.WatchdogConfig(decelerate_threshold=decelerate, halt_threshold=halt,
                                 leaving_multiplier=leaving, stale_timeout_s=stale_timeout_s)


def load_geometry(machine_file: str) -> Any:
    """The machine's Geometry from a machine file ("" = the default file)."""
    from pkm_controller.machine import load_machine

    return load_machine(machine_file or None)


def lookahead_pose(reference: Pose, velocity: Pose, goal: Pose | None, horizon_s: float,
                   min_step: float = 1e-3) -> Pose:
    """The pose the reference moves to next, to tell approaching from leaving a singularity:
    reference + velocity * horizon when moving, else a small step (min_step, m or rad) toward
    the goal, else the reference itself."""
    speed = math.sqrt(sum(v * v for v in velocity))
    if speed * horizon_s > 1e-9:
        return (reference[0] + velocity[0] * horizon_s, reference[1] + velocity[1] * horizon_s,
                reference[2] + velocity[2] * horizon_s)
    if goal is None:
        return reference
    delta = [g - r for g, r in zip(goal, reference, strict=True)]
    distance = math.sqrt(sum(d * d for d in delta))
    if distance < 1e-9:
        return reference
    step = min(min_step, distance) / distance
    return (reference[0] + delta[0] * step, reference[1] + delta[1] * step, reference[2] + delta[2] * step)
