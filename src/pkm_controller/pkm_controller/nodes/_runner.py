# mypy: disable-error-code="no-untyped-call,attr-defined"
"""What every pkm node shares: the Jazzy main() pattern with the control loop, parameter helpers.

Kept out of the node classes so that each node file holds one node and nothing else.
"""

from __future__ import annotations

import gc
import signal
import sys
from collections.abc import Callable, Sequence
from typing import Any

GIL_SWITCH_INTERVAL_S = 1e-4


def start_loop(nodes: Sequence[Any], name: str) -> Any:
    """One ControlLoop stepping the realtime_step of each node (in order) at the first node's
    period, or None when no node has one; the loop's statistics are attached to every node
    (loop_stats) for its diagnostics."""
    from pkm_controller.nodes._realtime import HELPER_PRIORITY_OFFSET, ControlLoop, prioritise_threads

    stepped = [n for n in nodes if hasattr(n, "realtime_step")]
    if not stepped:
        return None
    priority = max(int(getattr(n, "realtime_priority", 0)) for n in stepped)
    loop = ControlLoop(stepped[0].period_s, [n.realtime_step for n in stepped], name=name,
                       logger=stepped[0].get_logger(), realtime_priority=priority)
    for node in stepped:
        node.loop_stats = loop.stats
    # Everything built so far (modules, rclpy, the nodes) lives as long as the process: moved out
    # of the collector's generations, so that a full collection in the loop stays short.
    gc.collect()
    gc.freeze()
    # A woken loop waits for the GIL at most this long (s) while the executor thread runs Python
    # (diagnostics, services); CPython's default is 5 ms, longer than a period at 500 Hz.
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    prioritise_threads(max(1, priority - HELPER_PRIORITY_OFFSET) if priority > 0 else 0,
                       stepped[0].get_logger())
    loop.start()
    return loop


def run_node(factory: Callable[[], Any], args: Sequence[str] | None = None) -> None:
    """rclpy.init, spin one node (its loop in its own thread), shut down cleanly on Ctrl-C,
    SIGTERM or external shutdown (the demo_nodes_py pattern of Jazzy)."""
    run_nodes([factory], args)


def run_nodes(factories: Sequence[Callable[[], Any]], args: Sequence[str] | None = None) -> None:
    """Run nodes in this process: one executor for their rare work (services, parameters,
    diagnostics), one ControlLoop stepping each node's period in the order given."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    # rclpy's default signal handlers (SignalHandlerOptions.ALL) turn SIGINT and SIGTERM into a
    # context shutdown, which ends the spin with ExternalShutdownException.
    rclpy.init(args=list(args) if args is not None else None)
    nodes: list[Any] = []
    loop = None
    try:
        executor = SingleThreadedExecutor()
        for factory in factories:
            node = factory()
            nodes.append(node)
            executor.add_node(node)
        loop = start_loop(nodes, name="+".join(n.get_name() for n in nodes))
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        # A second Ctrl-C (a terminal and a process manager both signal) must not cut the
        # clean-up short.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        if loop is not None:
            loop.stop()  # before the entities it takes from are destroyed
        for node in reversed(nodes):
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


def declare_realtime_priority(node: Any) -> int:
    """Declare realtime_priority (the SCHED_FIFO priority of the node's loop) and return it."""
    from pkm_controller.nodes._realtime import DEFAULT_REALTIME_PRIORITY

    value = declare(node, "realtime_priority", DEFAULT_REALTIME_PRIORITY,
                    "SCHED_FIFO priority (1-99) of the loop thread; 0 = normal scheduling", read_only=True)
    if not (isinstance(value, int) and 0 <= value <= 99):
        from pkm_controller.errors import ConfigError
        raise ConfigError(f"realtime_priority = {value!r}: must be an integer in [0, 99]")
    return value


def load_geometry(machine_file: str) -> Any:
    """The machine's Geometry from a machine file ("" = the default file)."""
    from pkm_controller.machine import load_machine

    return load_machine(machine_file or None)
