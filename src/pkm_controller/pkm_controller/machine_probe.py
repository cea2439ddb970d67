"""What the ROS graph says about a machine on this DDS domain: the launcher's probe node.

`./pkm up` and `./pkm replay` cannot see another machine's processes (it may run on another host
of the domain), only its DDS participants. `MachineProbe` is one rclpy node in its own context
(`pkm_launcher`), without rclpy's signal handlers (Ctrl-C stays the CLI's business), used:
- before anything starts: `roles_up()` watches the graph for `discovery_wait_s` (discovery on one
  host takes ~0.1-1 s) and names every machine role present, by its node name or by a
  publisher on that role's output topic (a renamed node, a player publishing /joint_states);
- while starting: `seen` collects the node names of the /diagnostics statuses ("<node>: <task>");
- while running: `silent(bound_s)` names the nodes whose diagnostics (their 1 Hz heartbeat) have
  not been seen for bound_s; `report_silent` publishes the finding on /diagnostics.

A SIGSTOPped or hung process keeps its DDS participant in the graph until its lease runs out
(Fast DDS: 20 s), but it publishes no diagnostics: silence is the signal, not the graph.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping

import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import try_shutdown

from pkm_controller import parameters, topics
from pkm_controller.conversions import qos_profile
from pkm_controller.nodes._runner import declare_parameters

PROBE_NODE = parameters.LAUNCHER.node
"""Node name of the probe (the launcher's own node on the graph)."""

ROLE_NODES: Mapping[str, str] = {
    "controller": topics.CONTROLLER_NODE, "watchdog": topics.WATCHDOG_NODE,
    "plant": topics.PLANT_NODE, "aggregator": topics.AGGREGATOR_NODE,
}
"""The roles of which a domain holds one: a second controller or plant fights the first (issue 9:
two controllers drove both plants into faults). A second recorder only writes a second bag, so
it is not one of them."""

ROLE_TOPICS: Mapping[str, str] = {
    "controller": topics.JOINT_COMMANDS.name, "plant": topics.JOINT_STATES.name,
    "watchdog": topics.MARGINS_MEASURED.name, "aggregator": topics.DIAGNOSTICS_AGG.name,
}
"""The output topic of each role: any publisher there, whatever its node name, holds the role."""


CONFIRM_S = 0.3
"""Before a node is called silent, the probe takes its queued samples for this long (s)."""

UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
"""rmw's node name of an endpoint whose participant is not fully discovered yet."""


class MachineProbe:
    """The launcher's node on the graph. Use as a context manager, or call close()."""

    def __init__(self, discovery_wait_s: float | None = None, silence_timeout_s: float | None = None) -> None:
        # As -p arguments, so that declare_parameters checks them by the table's rules.
        overrides = [f"{name}:={float(value)!r}" for name, value in
                     (("discovery_wait_s", discovery_wait_s), ("silence_timeout_s", silence_timeout_s))
                     if value is not None]
        self.context = Context()
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        try:
            cli_args = ["--ros-args", *(a for override in overrides for a in ("-p", override))]
            self.node = rclpy.create_node(PROBE_NODE, context=self.context, cli_args=cli_args)
            values = declare_parameters(self.node, parameters.LAUNCHER)
            self.discovery_wait_s = float(values["discovery_wait_s"])
            self.silence_timeout_s = float(values["silence_timeout_s"])
            self._started = time.time()
            self.last_seen: dict[str, float] = {}
            self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                          qos_profile(topics.DIAGNOSTICS.qos))
            self._diagnostics = self.node.create_publisher(
                DiagnosticArray, topics.DIAGNOSTICS.name, qos_profile(topics.DIAGNOSTIC_UPDATER_QOS))
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except BaseException:
            try_shutdown(context=self.context)
            raise

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        # The array's stamp (the publisher's clock, this host's for the launcher's children), not
        # the time this callback runs: a probe starved by a loaded host must not take its own lateness
        # for the nodes' silence.
        now = time.time()
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        heard = stamp if 0.0 < stamp <= now + 1.0 else now
        for status in msg.status:
            name = status.name.split(":")[0]
            self.last_seen[name] = max(self.last_seen.get(name, 0.0), heard)

    @property
    def seen(self) -> set[str]:
        """The nodes whose diagnostics were seen so far."""
        return set(self.last_seen)

    def spin_for(self, seconds: float) -> None:
        """Let the probe's callbacks run for about `seconds` (at least one wait)."""
        deadline = time.monotonic() + seconds
        while True:
            self.executor.spin_once(timeout_sec=max(0.0, min(0.1, deadline - time.monotonic())))
            if time.monotonic() >= deadline:
                return

    # --- a machine already up -----------------------------------------------------------------

    def holders(self, roles: Iterable[str]) -> dict[str, str]:
        """{role: evidence} for each of `roles` (of ROLE_NODES) that the graph shows now: a node
        with the role's name, or a publisher on the role's output topic."""
        names = {name for name, _namespace in self.node.get_node_names_and_namespaces()}
        found: dict[str, str] = {}
        for role in roles:
            if role not in ROLE_NODES:
                continue
            if ROLE_NODES[role] in names:
                found[role] = f"node {ROLE_NODES[role]} is up"
                continue
            publishers = [info.node_name if info.node_name != UNKNOWN_NODE else "a node"
                          for info in self.node.get_publishers_info_by_topic(ROLE_TOPICS[role])
                          if info.node_name != PROBE_NODE]
            if publishers:
                found[role] = f"{', '.join(sorted(set(publishers)))} publishes {ROLE_TOPICS[role]}"
        return found

    def roles_up(self, roles: Iterable[str] = tuple(ROLE_NODES)) -> dict[str, str]:
        """Watch the graph for discovery_wait_s (less once every role has shown up) and give
        holders(roles). Endpoints and node names arrive piecemeal: the whole wait lets the
        message name every role that is up, not only the first one discovered."""
        wanted = tuple(role for role in roles if role in ROLE_NODES)
        deadline = time.monotonic() + self.discovery_wait_s
        while True:
            found = self.holders(wanted)
            if len(found) == len(wanted) or time.monotonic() >= deadline:
                return found
            self.spin_for(0.1)

    # --- supervision ------------------------------------------------------------------------

    def silent(self, nodes: Iterable[str], bound_s: float | None = None) -> dict[str, float]:
        """{node: seconds since its last diagnostics (by their stamps)} for each of `nodes` silent
        longer than bound_s (default silence_timeout_s); a node never seen counts from the probe's
        start."""
        bound = self.silence_timeout_s if bound_s is None else bound_s
        watched = tuple(nodes)

        def ages() -> dict[str, float]:
            now = time.time()
            return {name: now - self.last_seen.get(name, self._started) for name in watched}

        if not any(age > bound for age in ages().values()):
            return {}
        # Take what is already queued before calling a node silent.
        self.spin_for(CONFIRM_S)
        return {name: age for name, age in ages().items() if age > bound}

    def report_silent(self, silent: Mapping[str, float]) -> None:
        """One ERROR status on /diagnostics naming the silent nodes."""
        status = DiagnosticStatus(
            level=DiagnosticStatus.ERROR, name=f"{PROBE_NODE}: supervision", hardware_id="pkm/launcher",
            message="not responding: " + ", ".join(
                f"{name} (no diagnostics for {age:.1f} s)" for name, age in sorted(silent.items()))
            + "; stopping the machine",
            values=[KeyValue(key=f"{name} silent [s]", value=f"{age:.2f}")
                    for name, age in sorted(silent.items())]
            + [KeyValue(key="silence_timeout [s]", value=f"{self.silence_timeout_s:g}")])
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self._diagnostics.publish(msg)
        self.spin_for(0.2)  # let the reliable sample go out before the launcher moves on

    def close(self) -> None:
        try:
            self.node.destroy_node()
        finally:
            try_shutdown(context=self.context)

    def __enter__(self) -> MachineProbe:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

