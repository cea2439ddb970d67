"""What every pkm node shares: the Jazzy main() pattern with the control loop, and the one way a
node declares its parameters (its table in pkm_controller/parameters.py).

Kept out of the node classes so that each node file holds one node and nothing else.
"""

from __future__ import annotations

import faulthandler
import gc
import os
import signal
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.rcutils_logger import RcutilsLogger
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import ok, try_shutdown

from pkm_controller.errors import ConfigError
from pkm_controller.kinematics import Geometry
from pkm_controller.machine import load_machine
from pkm_controller.nodes import STACK_DUMP_SIGNAL
from pkm_controller.nodes._realtime import HELPER_PRIORITY_OFFSET, ControlLoop, prioritise_threads
from pkm_controller.parameters import ANY, MACHINE_FILE, ParameterSpec, ParameterTable

GIL_SWITCH_INTERVAL_S = 1e-4


class PkmNode(Node):
    """The base of the pkm nodes: rclpy's Node with the annotations its get_logger and
    destroy_node lack, so that the nodes type-check strictly without an ignore at each call (the
    calls below are the ones pyproject.toml's untyped_calls_exclude lets through)."""

    def get_logger(self) -> RcutilsLogger:
        logger: RcutilsLogger = Node.get_logger(self)
        return logger

    def destroy_node(self) -> None:
        Node.destroy_node(self)


def start_loop(nodes: Sequence[Node], name: str) -> ControlLoop | None:
    """One ControlLoop stepping the realtime_step of each node (in order) at the first node's
    period, or None when no node has one; the loop's statistics are attached to every node
    (loop_stats) for its diagnostics."""
    stepped: list[Any] = [n for n in nodes if hasattr(n, "realtime_step")]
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


def run_node(factory: Callable[[], Node], args: Sequence[str] | None = None) -> None:
    """rclpy.init, spin one node (its loop in its own thread), shut down cleanly on Ctrl-C,
    SIGTERM or external shutdown (the demo_nodes_py pattern of Jazzy)."""
    run_nodes([factory], args)


SIGNAL_POLL_S = 0.1
"""The executor's wait between looks at the stop request (s): how late a signal ends the spin."""

LOOP_STOP_TIMEOUT_S = 5.0
"""How long the clean-up waits for the loop thread's current period to end (s); one period is
2 ms, but a loaded 2-core host has descheduled a thread for 0.3 s."""


def record_stop_signals() -> list[int]:
    """Make SIGINT and SIGTERM only append to the returned list, which the caller's spin looks
    at (use with rclpy.init(..., signal_handler_options=SignalHandlerOptions.NO)). The handler
    takes no lock: anything that does can deadlock when the signal lands while this thread
    holds it. rclpy's own handlers shut the context down at the signal and raise
    KeyboardInterrupt at the next one. Also: STACK_DUMP_SIGNAL writes every thread's stack to
    stderr (the launcher's last look at a child that does not stop)."""
    faulthandler.register(STACK_DUMP_SIGNAL, all_threads=True)
    stop_requested: list[int] = []
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda received, _frame: stop_requested.append(received))
    return stop_requested


def ignore_stop_signals() -> None:
    """From here on SIGINT and SIGTERM are ignored: a second Ctrl-C (a terminal and a process
    manager, or `timeout`, both signal) must not cut the clean-up short."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def run_nodes(factories: Sequence[Callable[[], Node]], args: Sequence[str] | None = None) -> None:
    """Run nodes in this process: one executor for their rare work (services, parameters,
    diagnostics), one ControlLoop stepping each node's period in the order given.

    SIGINT and SIGTERM only end the spin; then, in this order, the loop thread is stopped and
    joined, the nodes are closed and destroyed, the context is shut down. rclpy's own handlers
    (SignalHandlerOptions.ALL) shut the context down at the signal, while the loop thread may be
    inside take_message or publish on it: 2 of 33 clean stops of `./pkm up` ended with a node
    exiting 1 and a traceback from take_message (issue 9)."""
    rclpy.init(args=list(args) if args is not None else None,
               signal_handler_options=SignalHandlerOptions.NO)
    stop_requested = record_stop_signals()  # the spin below looks at it every SIGNAL_POLL_S
    nodes: list[Node] = []
    loop = None
    try:
        executor = SingleThreadedExecutor()
        for factory in factories:
            node = factory()
            nodes.append(node)
            executor.add_node(node)
        if not stop_requested:
            loop = start_loop(nodes, name="+".join(n.get_name() for n in nodes))
        while not stop_requested and ok():
            executor.spin_once(timeout_sec=SIGNAL_POLL_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        ignore_stop_signals()
        if loop is not None and not loop.stop(LOOP_STOP_TIMEOUT_S):
            # Destroying what the thread still takes from is the race this order avoids: leave
            # without the clean-up rather than crash in it.
            sys.stderr.write(f"{loop.name}: control loop did not stop within {LOOP_STOP_TIMEOUT_S:g} s\n")
            sys.stderr.flush()
            os._exit(1)
        for node in reversed(nodes):
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        try_shutdown()


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Declared:
    """What a node starts with: its parameters' values (arrays as rclpy gives them) and, when its
    table has machine_file, the machine."""

    values: Mapping[str, Any]
    geometry: Geometry | None

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    @property
    def machine(self) -> Geometry:
        """The machine (for a table with machine_file)."""
        if self.geometry is None:
            raise ConfigError("this node's parameter table has no machine_file")
        return self.geometry


def declare_parameters(node: Any, table: ParameterTable,
                       on_change: Callable[[dict[str, Any]], None] | None = None) -> Declared:
    """Declare every parameter of `table` on `node` and install the node's one on-set-parameters
    callback; return the values the node starts with (and its machine, when the table has
    machine_file).

    Each parameter is declared with its description, its rule as the constraint and read_only
    unless it is settable; each value the node starts with (its YAML file, -p) is checked by its
    rule (ConfigError naming the node, the parameter and the value). A parameter that shows a value
    of the machine file (spec.machine_field) is declared with the machine file's value, and a
    different value given at start is a ConfigError: that value has one place, the machine file.
    Then the callback: a change is refused when `table.refusal` gives a reason (not in the table,
    read-only, or against the rule); accepted changes of settable parameters go to on_change
    ({name: value}) before rclpy stores them. (rclpy runs the callback for declarations too, so
    it is installed last: nothing is declared on the node past its table.)
    """
    values: dict[str, Any] = {}
    geometry: Geometry | None = None
    for spec in table:
        if spec.machine_field:
            if geometry is None:  # ParameterTable checks the order; a guard for the type checker
                raise ConfigError(f"{table.node}: {spec.name} comes before machine_file")
            machine = machine_value(geometry, spec.machine_field)
            value = declare_spec(node, spec, machine)
            if value != machine:
                source = values[MACHINE_FILE.name] or "the default machine file"
                raise ConfigError(
                    f"{node.get_name()}: {spec.name} = {value!r} differs from {spec.machine_field} = "
                    f"{machine!r} of the machine file ({source}): that value has one place, the "
                    "machine file; change it there or pass another machine_file")
        else:
            value = declare_spec(node, spec)
        values[spec.name] = value
        if spec.name == MACHINE_FILE.name:
            geometry = load_geometry(value)

    def on_set_parameters(params: list[Parameter]) -> SetParametersResult:
        for param in params:
            reason = table.refusal(param.name, param.value)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        if on_change is not None:
            on_change({param.name: param.value for param in params})
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set_parameters)
    return Declared(values, geometry)


def declare_spec(node: Any, spec: ParameterSpec, default: Any = None) -> Any:
    """Declare one parameter (default: spec.default) and return the value the node starts with,
    checked by its rule (ConfigError otherwise). declare_parameters declares a table with it;
    diagnostics.Updater declares diagnostic_updater.period with it on a node whose table does not."""
    value = spec.default if default is None else default
    descriptor = ParameterDescriptor(
        description=spec.description, read_only=not spec.settable,
        additional_constraints="" if spec.rule is ANY else f"must be {spec.rule.text}")
    try:
        node.declare_parameter(spec.name, list(value) if isinstance(value, tuple) else value, descriptor)
    except InvalidParameterTypeException:
        raise ConfigError(f"{node.get_name()}: {spec.name} must have the type of its default, "
                          f"{value!r} ({spec.description})") from None
    actual = node.get_parameter(spec.name).value
    problem = spec.problem(actual)
    if problem:
        raise ConfigError(f"{node.get_name()}: {problem}")
    return actual


def machine_value(geometry: Geometry, field: str) -> Any:
    """The value at a dotted path of a Geometry ("thresholds.halt_threshold")."""
    value: Any = geometry
    for part in field.split("."):
        value = getattr(value, part)
    return value


def load_geometry(machine_file: str) -> Geometry:
    """The machine's Geometry from a machine file ("" = the default file)."""
    return load_machine(machine_file or None)
