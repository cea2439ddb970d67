# mypy: disable-error-code="no-untyped-call,attr-defined"
"""A client of the running machine over DDS: send setpoints and trajectories, follow the state.

Used by `./pkm move/run/watch/demo` and by the integration tests. It owns its own rclpy Context
and spins it in a background thread, so that it can be created and closed several times in one
process and never interferes with another node of the process.
"""

from __future__ import annotations

import collections
import contextlib
import dataclasses
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from pkm_controller import conversions, errors, topics
from pkm_controller.controller_core import PLANT_NOT_SERVING, ControllerMode
from pkm_controller.safety import CommandStatus

SERVICE_TIMEOUT_S = 10.0
"""How long a service call waits for the service, then as long again for its answer (s): 5 s was
too short three times in a row for a CI run's `./pkm reset` on a loaded host (the netns machine,
its controller's executor starved); a machine that answers answers at once."""


@dataclass(frozen=True)
class MoveResult:
    """Outcome of one command: outcome is "arrived", "refused", "halted" (a latched halt, or the
    watchdog's halt near the band), "fault", "superseded" (a later command, from this or another
    client, replaced it), "taken" (the controller took it and follows it: what
    `wait_result(until_taken=True)` waits for) or "timeout". reason is never empty."""

    outcome: str
    status: int
    reason: str
    state: Any  # the ControllerState that decided it (None on timeout without any state)
    elapsed_s: float

    @property
    def ok(self) -> bool:
        return self.outcome == "arrived"


class MachineClient:
    """Talks to pkm_controller, pkm_watchdog and pkm_plant; every callback stores the newest
    message (and a bounded history) under a lock."""

    ALL_STREAMS = ("state", "commanded", "measured", "joints", "command", "pose", "plant")
    MATCH_CHECK_PERIOD_S = 0.1
    """How long an "every subscriber matched" answer is trusted before the graph is asked again (s)."""

    def __init__(self, name: str = "pkm_client", history: int = 20000,
                 streams: Sequence[str] = ALL_STREAMS, aggregated: bool = False) -> None:
        """streams: which of ALL_STREAMS to subscribe to. Each is a 500 Hz stream whose Python
        callbacks cost CPU that the machine's own nodes need on a small host, so a command-line
        client subscribes only to what it reads (the controller state). aggregated: also follow
        /diagnostics_agg (1 Hz; the newest array's statuses by name in `aggregated`)."""
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from pkm_interfaces.msg import ToolSetpoint, ToolTrajectory
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        self._rclpy = rclpy
        self.context = rclpy.Context()
        # Signals stay Python's (KeyboardInterrupt; the CLI's halt_on_interrupt during motion), as
        # in the nodes (_runner): rclpy's handler would take SIGINT at the C level and shut the
        # context down under a client that may be about to send, and under load a Ctrl-C before
        # the first move was once seen not to stop `./pkm run` (an earlier version).
        # A Ctrl-C (KeyboardInterrupt) can land anywhere in here, before the caller holds the
        # client to close it: close it here then. A spin thread left in rclpy's wait is ended by
        # the interpreter's exit inside C++ frames, which aborts the process ("terminate called
        # without an active exception", exit -6 instead of 130).
        try:
            rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node(name, context=self.context)
            self._lock = threading.Lock()
            self.latest: dict[str, Any] = {}
            self.history: dict[str, collections.deque[tuple[float, Any]]] = {
                key: collections.deque(maxlen=history)
                for key in self.ALL_STREAMS}
            self.diagnostics: dict[str, Any] = {}
            self._diagnostic_stamps: dict[str, Any] = {}  # status name -> its array's header stamp
            # command topic -> its subscribers in the controller's view (None until it has said)
            self._controller_subscribers: dict[str, int | None] = {
                topics.TOOL_SETPOINT.name: None, topics.TOOL_TRAJECTORY.name: None}
            self.aggregated: dict[str, Any] = {}  # the newest /diagnostics_agg array, by status name
            self._listeners: list[Callable[[str, Any], None]] = []
            self._service_clients: dict[str, Any] = {}  # prepared service clients, kept until close
            self.commands_sent = 0  # setpoints and trajectories published (or about to be)
            self._matched_at: dict[str, float] = {}  # topic -> monotonic time of the last full match
            command = conversions.qos_profile(topics.COMMAND_QOS)
            self.setpoint_pub = self.node.create_publisher(ToolSetpoint, topics.TOOL_SETPOINT.name, command)
            self.trajectory_pub = self.node.create_publisher(ToolTrajectory, topics.TOOL_TRAJECTORY.name,
                                                             command)
            self._followed: set[str] = set()
            self.follow(streams)
            self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                          conversions.qos_profile(topics.DIAGNOSTICS.qos))
            if aggregated:
                self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS_AGG.name,
                                              self._on_aggregated,
                                              conversions.qos_profile(topics.DIAGNOSTICS.qos))
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
            self._thread = threading.Thread(target=self._spin, daemon=True)
            self._thread.start()
        except BaseException:
            self.close()
            raise

    def follow(self, streams: Sequence[str]) -> None:
        """Subscribe to these of ALL_STREAMS too (those already followed are kept). A client
        that has CPU work to do before it needs a stream (`./pkm run` parsing and checking a
        program) follows it afterwards: the node, and so the discovery of the machine, exists
        from the start, while the 500 Hz callbacks begin only when they are read."""
        from geometry_msgs.msg import PoseStamped
        from pkm_interfaces.msg import ControllerState, PlantState, SingularityMargins
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        unknown = [key for key in streams if key not in self.ALL_STREAMS]
        if unknown:
            raise errors.ConfigError(f"unknown stream(s) {', '.join(unknown)} "
                                     f"(streams: {', '.join(self.ALL_STREAMS)})")
        stream = conversions.qos_profile(topics.STREAM_QOS)
        for key, msg_type, topic, qos in (
                ("state", ControllerState, topics.CONTROLLER_STATE.name, stream),
                ("commanded", SingularityMargins, topics.MARGINS_COMMANDED.name, stream),
                ("measured", SingularityMargins, topics.MARGINS_MEASURED.name, stream),
                ("joints", JointState, topics.JOINT_STATES.name, stream),
                ("command", JointTrajectory, topics.JOINT_COMMANDS.name, stream),
                ("pose", PoseStamped, topics.TOOL_POSE.name, stream),
                ("plant", PlantState, topics.PLANT_STATE.name,  # 10 Hz (PlantState.msg)
                 conversions.qos_profile(topics.PLANT_STATE.qos))):
            if key in streams and key not in self._followed:
                self.node.create_subscription(msg_type, topic, self._store(key), qos)
                self._followed.add(key)

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # shutdown races end the thread; close() is the normal path
            pass

    def _store(self, key: str) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            now = time.monotonic()
            with self._lock:
                self.latest[key] = msg
                self.history[key].append((now, msg))
            for listener in self._listeners:
                listener(key, msg)
        return callback

    def _on_diagnostics(self, msg: Any) -> None:
        with self._lock:
            for status in msg.status:
                self.diagnostics[status.name] = status
                self._diagnostic_stamps[status.name] = msg.header.stamp
                if status.name == topics.CONTROLLER_COMMAND_STATUS:
                    values = {kv.key: kv.value for kv in status.values}
                    for topic in self._controller_subscribers:
                        count = values.get(topics.COMMAND_SUBSCRIBERS_KEY.format(topic=topic), "")
                        if count.isdigit():
                            self._controller_subscribers[topic] = int(count)

    def _on_aggregated(self, msg: Any) -> None:
        with self._lock:  # each array is the whole tree: replace, so that removed items go
            self.aggregated = {status.name: status for status in msg.status}

    def add_listener(self, listener: Callable[[str, Any], None]) -> None:
        """Call listener(key, msg) on every stored message (from the spin thread)."""
        self._listeners.append(listener)

    def close(self) -> None:
        """Shut the context down, wait for the spin thread, destroy the node. Also the path of a
        constructor that was interrupted, with any of them not made yet: a spin thread still in
        rclpy's wait when the interpreter exits aborts it at exit."""
        self._rclpy.try_shutdown(context=self.context)
        thread = getattr(self, "_thread", None)
        if thread is not None and thread.ident is not None:
            thread.join(2.0)
        node = getattr(self, "node", None)
        if node is not None:
            with contextlib.suppress(Exception):  # already gone with the context
                node.destroy_node()

    def __enter__(self) -> MachineClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- queries -----------------------------------------------------------------------------

    def get(self, key: str) -> Any:
        with self._lock:
            return self.latest.get(key)

    def since(self, key: str, t0: float) -> list[Any]:
        """Messages of `key` received at or after monotonic time t0."""
        with self._lock:
            return [m for t, m in self.history[key] if t >= t0]

    def diagnostic(self, name: str) -> Any:
        with self._lock:
            return self.diagnostics.get(name)

    def diagnostic_with_stamp(self, name: str) -> tuple[Any, Any]:
        """The newest status of this name and the header stamp of the DiagnosticArray that
        carried it (when its node made it); (None, None) before any."""
        with self._lock:
            return self.diagnostics.get(name), self._diagnostic_stamps.get(name)

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, interval_s: float = 0.02) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(interval_s)
        return bool(predicate())

    def wait_ready(self, timeout_s: float = 15.0, keys: Sequence[str] = ("state", "joints")) -> bool:
        """True once a message of every key has arrived and the publishers are matched."""
        return self.wait_for(lambda: all(self.get(k) is not None for k in keys)
                             and self._all_matched(self.setpoint_pub, topics.TOOL_SETPOINT.name,
                                                   controller_view_required=False), timeout_s)

    def _all_matched(self, publisher: Any, topic: str, *, controller_view_required: bool = True) -> bool:
        """True when the publisher has matched every subscriber of the topic (the controller and,
        when one runs, the recorder), and at least one: a command published before a subscriber
        matched is never delivered to it. "Every" is the larger of this client's view of the
        graph and the controller's (its diagnostics, 1 Hz): a new client often finds the
        controller before the recorder, and then 6 of 20 `./pkm move` setpoints were not in the
        bag. Until the controller has said, the answer is no, unless controller_view_required is
        false (`wait_ready`: a controller that never says, renamed or older, is still found;
        each command then waits up to MATCH_TIMEOUT_S for its word)."""
        matched = publisher.get_subscription_count()
        with self._lock:
            controller_view = self._controller_subscribers.get(topic)
        if controller_view is None and controller_view_required:
            return False
        return bool(matched > 0 and matched >= max(controller_view or 0, self.node.count_subscribers(topic)))

    MATCH_TIMEOUT_S = 3.0
    """How long (s) a command waits for every subscriber to match before it is published anyway
    (the controller's count is 1 Hz, later from a busy node; a subscriber that left is still in
    it until its next update)."""

    def _wait_matched(self, publisher: Any, topic: str, timeout_s: float = MATCH_TIMEOUT_S) -> None:
        # A graph query per command costs ~1 ms on a loaded host, which made a burst of 10 000
        # setpoints take 27 s: a positive answer holds for MATCH_CHECK_PERIOD_S.
        now = time.monotonic()
        if now - self._matched_at.get(topic, -math.inf) < self.MATCH_CHECK_PERIOD_S:
            return
        if self.wait_for(lambda: self._all_matched(publisher, topic), timeout_s, interval_s=0.005):
            self._matched_at[topic] = time.monotonic()

    def now(self) -> Any:
        return self.node.get_clock().now().to_msg()

    # --- commands ----------------------------------------------------------------------------

    def send_setpoint(self, x: float, y: float, beta: float, *, feed: float = 0.0,
                      frame_id: str = topics.BASE_FRAME, stamp: Any = None) -> Any:
        """Publish one ToolSetpoint (m, m, rad, m/s); returns the stamp it carries."""
        self._wait_matched(self.setpoint_pub, topics.TOOL_SETPOINT.name)
        stamp = self.now() if stamp is None else stamp
        self.commands_sent += 1  # before the publish: an interrupt from here on must halt
        self.setpoint_pub.publish(conversions.make_setpoint(x, y, beta, feed=feed, stamp=stamp,
                                                            frame_id=frame_id))
        return stamp

    def send_trajectory(self, waypoints: Sequence[tuple[float, float, float, float, float]], *,
                        frame_id: str = topics.BASE_FRAME) -> Any:
        """Publish one ToolTrajectory of (t s, x m, y m, beta rad, feed m/s); returns its stamp."""
        self._wait_matched(self.trajectory_pub, topics.TOOL_TRAJECTORY.name)
        stamp = self.now()
        self.commands_sent += 1
        self.trajectory_pub.publish(conversions.make_trajectory(waypoints, stamp=stamp, frame_id=frame_id))
        return stamp

    def stopped(self, after_ns: int = 0) -> MoveResult | None:
        """The machine stopped for every command, as the newest ControllerState stamped at or after
        after_ns (ns, ROS time) shows: a fault ("fault") or a latched halt ("halted": mode HALTED,
        status REFUSED_HALTED, until resume); None otherwise (or without such a state)."""
        state = self.get("state")
        if state is None or conversions.time_to_ns(state.header.stamp) < after_ns:
            return None
        if state.mode == ControllerMode.FAULT or state.status == CommandStatus.FAULT:
            return MoveResult("fault", CommandStatus.FAULT, state.reason, state, 0.0)
        if state.mode == ControllerMode.HALTED and state.status == CommandStatus.REFUSED_HALTED:
            return MoveResult("halted", state.status, state.reason, state, 0.0)
        return None

    def wait_result(self, stamp: Any, timeout_s: float, halt_grace_s: float = 1.5, *,
                    until_taken: bool = False) -> MoveResult:
        """Follow ControllerState until the command with `stamp` arrives or is refused, or the
        machine faults or latches a halt (at once, in states stamped after the command), or it
        stays halted by the watchdog near the margin band for halt_grace_s (s): the watchdog's
        halt lets a motion away from the band go on, so a moment of it is not the end (the hold
        of a machine whose plant does not take the controller's commands yet is waited out).
        until_taken: end as "taken" as soon as the controller follows the command (every point
        checked and accepted), without waiting for its arrival."""
        t0 = time.monotonic()
        sent_ns = conversions.time_to_ns(stamp)
        halted_since: float | None = None
        state = None
        seen = False  # a state has named this command
        while time.monotonic() - t0 < timeout_s:
            state = self.get("state")
            elapsed = time.monotonic() - t0
            stopped = self.stopped(sent_ns)
            if stopped is not None:
                return dataclasses.replace(stopped, elapsed_s=elapsed)
            if seen and state is not None and not conversions.same_stamp(state.last_command_stamp, stamp):
                # The controller took this command, then another: it replaced this one.
                other_s = conversions.time_to_ns(state.last_command_stamp) * 1e-9
                return MoveResult("superseded", state.status,
                                  f"superseded by another command (stamped {other_s:.3f} s, from this or "
                                  "another client) before it arrived", state, elapsed)
            if state is not None and conversions.same_stamp(state.last_command_stamp, stamp):
                seen = True
                if state.status == CommandStatus.FAULT:
                    return MoveResult("fault", state.status, state.reason, state, elapsed)
                if state.status == CommandStatus.REFUSED_HALTED:
                    return MoveResult("halted", state.status, state.reason, state, elapsed)
                if CommandStatus.is_refusal(state.status):
                    return MoveResult("refused", state.status, state.reason, state, elapsed)
                if until_taken:
                    return MoveResult("taken", state.status, state.reason or "taken", state, elapsed)
                if state.status == CommandStatus.HALTED_BY_WATCHDOG and state.reason == PLANT_NOT_SERVING:
                    halted_since = None  # a machine coming up: the move starts once the plant takes it
                elif state.status == CommandStatus.HALTED_BY_WATCHDOG:
                    halted_since = halted_since or time.monotonic()
                    if time.monotonic() - halted_since > halt_grace_s:
                        return MoveResult("halted", state.status, state.reason, state, elapsed)
                else:
                    halted_since = None
                    if state.arrived:
                        return MoveResult("arrived", state.status, state.reason, state, elapsed)
            time.sleep(0.005)
        if state is None:
            reason = "no answer from the controller (no controller state)"
        elif not seen:
            reason = ("the controller never reported this command (its state names the command "
                      f"stamped {conversions.time_to_ns(state.last_command_stamp) * 1e-9:.3f} s)")
        else:
            reason = state.reason or (f"not arrived: mode {ControllerMode.label_of(state.mode)}, "
                                      f"status {CommandStatus.label_of(state.status)}")
        return MoveResult("timeout", -1 if state is None else state.status, reason, state,
                          time.monotonic() - t0)

    def move(self, x: float, y: float, beta: float, *, feed: float = 0.0,
             timeout_s: float = 30.0) -> MoveResult:
        """Send one setpoint and wait for its outcome."""
        return self.wait_result(self.send_setpoint(x, y, beta, feed=feed), timeout_s)

    # --- services and parameters -------------------------------------------------------------

    def call(self, service: str, srv_type: Any, request: Any, timeout_s: float = SERVICE_TIMEOUT_S) -> Any:
        """Call a service; None when it is not available or does not answer in time."""
        with self._lock:
            prepared = self._service_clients.get(service)
        client = prepared if prepared is not None else self.node.create_client(srv_type, service)
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                return None
            future = client.call_async(request)
            deadline = time.monotonic() + timeout_s
            while not future.done() and time.monotonic() < deadline:
                time.sleep(0.01)
            return future.result() if future.done() else None
        finally:
            if prepared is None:
                self.node.destroy_client(client)

    def set_parameters(self, node_name: str, values: dict[str, Any],
                       timeout_s: float = 5.0) -> list[Any] | None:
        """Set parameters of a remote node (rcl_interfaces/srv/SetParameters); the results or None."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request()
        request.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        response = self.call(f"/{node_name}/set_parameters", SetParameters, request, timeout_s)
        return None if response is None else list(response.results)

    def enable(self, enable: bool = True) -> Any:
        """The controller's enable service (std_srvs/SetBool); its response or None."""
        from std_srvs.srv import SetBool
        return self.call(topics.CONTROLLER_ENABLE[0], SetBool, SetBool.Request(data=enable))

    def halt(self) -> Any:
        """Halt and latch (std_srvs/Trigger): commands are refused until resume."""
        return self._trigger(topics.CONTROLLER_HALT[0])

    def interrupt(self, timeout_s: float = 5.0) -> Any:
        """Halt and latch with the reason "interrupted by the client" (std_srvs/Trigger)."""
        return self._trigger(topics.CONTROLLER_INTERRUPT[0], timeout_s)

    def resume(self) -> Any:
        """Clear a latched halt (std_srvs/Trigger); refused while faulted."""
        return self._trigger(topics.CONTROLLER_RESUME[0])

    def reset_faults(self) -> tuple[Any, Any]:
        """Reset the plant first (its latch), then the controller; both responses."""
        return self._trigger(topics.PLANT_RESET_FAULTS[0]), self._trigger(topics.CONTROLLER_RESET_FAULTS[0])

    def prepare_service(self, service: str) -> None:
        """Create the client of a Trigger service now, so that a later call (the halt on Ctrl-C)
        does not wait for the service's discovery."""
        from std_srvs.srv import Trigger
        with self._lock:
            if service not in self._service_clients:
                self._service_clients[service] = self.node.create_client(Trigger, service)

    def _trigger(self, service: str, timeout_s: float = SERVICE_TIMEOUT_S) -> Any:
        """Call a Trigger service; its client is kept, so that a second call (a halt after a
        reset, on a loaded host) does not wait for discovery again."""
        from std_srvs.srv import Trigger
        self.prepare_service(service)
        return self.call(service, Trigger, Trigger.Request(), timeout_s)


def tool_error(state: Any) -> float:
    """Euclidean (x, y) tool error of a ControllerState, m (NaN when unknown)."""
    ex, ey = float(state.error_tool[0]), float(state.error_tool[1])
    return math.hypot(ex, ey)
