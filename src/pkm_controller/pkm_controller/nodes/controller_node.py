"""IK controller node (pkm_controller): tool setpoints and trajectories -> joint commands.

The decisions are in controller_core.ControllerCore; this node keeps the parameters, converts
messages and publishes. Every control period (control_rate_hz, default 500 Hz) the loop thread
(nodes/_realtime.ControlLoop) reads what arrived (setpoints and trajectories in order, the newest
joint state, the newest commanded-margin verdict of the watchdog, the newest plant state; raw
CDR, taken by the loop),
steps the core, and publishes one trajectory_msgs/JointTrajectory point (positions m, velocities
m/s) plus a pkm_interfaces/ControllerState, both as CDR bytes. A refused command leaves the
machine holding; its status and reason go to ControllerState, /diagnostics and the log.

Services (std_srvs: enable SetBool; halt, interrupt, resume, reset_faults Trigger) run in the
executor thread and reach the core under a lock, between two periods. A halt latches in the core
until resume (or reset_faults).

A plant fault reaches the core through the plant's typed state (/pkm_plant/state, PlantState.msg
STATE_FAULT), taken only from the plant's own publisher (plant_core.PublisherGate, fed from the
graph every 0.5 s); text on /diagnostics faults nothing (issue 9: anyone can publish there).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from typing import Any

from pkm_interfaces.msg import ControllerState, PlantState, SingularityMargins, ToolSetpoint, ToolTrajectory
from sensor_msgs.msg import JointState
from std_srvs.srv import SetBool, Trigger
from trajectory_msgs.msg import JointTrajectory

from pkm_controller import (
    controller_core,
    conversions,
    diagnostics,
    machine,
    parameters,
    plant_core,
    topics,
    trajectory,
)
from pkm_controller.nodes._realtime import (
    BackgroundTake,
    PublisherTake,
    TakenByLoop,
    graph_endpoints,
    never_called,
    take_all,
    take_newest,
)
from pkm_controller.nodes._runner import PkmNode, declare_parameters, run_node

# At most this many commands are handled per period (the rest wait for the next period), so that a
# burst cannot stretch one period.
_MAX_COMMANDS_PER_PERIOD = 50
# The publishers of the plant state are looked up in the graph this often (s).
_GRAPH_CHECK_PERIOD_S = 0.5


class ControllerNode(PkmNode):
    """The IK controller. Units: m, rad, s; see the module docstring. Parameters:
    parameters.CONTROLLER (the thresholds of the combined margin are the machine file's)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(topics.CONTROLLER_NODE, **kwargs)
        self.lock = threading.Lock()  # the core between the loop and the executor's callbacks
        declared = declare_parameters(self, parameters.CONTROLLER, on_change=self._apply_parameters)
        value = declared.values
        rate = value["control_rate_hz"]
        self.period_s = 1.0 / rate
        self.realtime_priority: int = value["realtime_priority"]
        self.geometry = declared.machine
        limiter = trajectory.LimiterConfig(
            period_s=self.period_s, max_feed=value["max_feed"], default_feed=value["default_feed"],
            max_accel=value["max_accel"], max_beta_rate=value["max_beta_rate"],
            max_beta_accel=value["max_beta_accel"], arrival_tolerance=value["arrival_tolerance"],
            blend_tolerance=value["blend_tolerance"])
        self.config = controller_core.ControllerConfig(
            period_s=self.period_s,
            command_timeout_s=value["command_timeout_s"],
            require_watchdog=value["require_watchdog"],
            watchdog_timeout_s=value["watchdog_timeout_s"],
            following_error_limit=value["following_error_limit"],
            arrival_feedback_tolerance=value["arrival_feedback_tolerance"],
            feedback_timeout_s=value["feedback_timeout_s"],
            start_enabled=value["start_enabled"],
            lookahead_s=value["lookahead_s"],
            max_trajectory_points=value["max_trajectory_points"],
            intake_points_per_period=value["intake_points_per_period"],
            limiter=limiter,
            # The machine's thresholds, with the watchdog's silence as the input timeout.
            watchdog=machine.watchdog_config(self.geometry.thresholds, value["watchdog_timeout_s"]))
        self.core = controller_core.ControllerCore(self.config, self.geometry, base_frame=topics.BASE_FRAME)
        self.last_state: controller_core.ControllerState | None = None
        self.last_now_ns = 0
        self.rate_check = diagnostics.FrequencyStatus(rate, rate)

        stream = conversions.qos_profile(topics.STREAM_QOS)  # lossless at the control rate
        command = conversions.qos_profile(topics.COMMAND_QOS)  # no command lost, none replayed
        latest = conversions.qos_profile(conversions.CONTROL_INPUT_QOS)  # newest sample only
        loop = TakenByLoop()
        self.command_pub = self.create_publisher(JointTrajectory, topics.JOINT_COMMANDS.name, stream)
        self.state_pub = self.create_publisher(ControllerState, topics.CONTROLLER_STATE.name, stream)
        self.setpoint_sub = self.create_subscription(ToolSetpoint, topics.TOOL_SETPOINT.name, never_called,
                                                     command, raw=True, callback_group=loop)
        self.trajectory_sub = self.create_subscription(ToolTrajectory, topics.TOOL_TRAJECTORY.name,
                                                       never_called, command, raw=True, callback_group=loop)
        # Taken in a thread of its own: a big trajectory takes longer to take than a period.
        self.trajectory_take = BackgroundTake(self.trajectory_sub, "pkm_controller trajectory take",
                                              context=self.context)
        self.trajectory_take.start()
        self.joint_state_sub = self.create_subscription(JointState, topics.JOINT_STATES.name, never_called,
                                                        latest, raw=True, callback_group=loop)
        # Only the commanded margins: the watchdog folds a stale measured state into them.
        self.margins_sub = self.create_subscription(SingularityMargins, topics.MARGINS_COMMANDED.name,
                                                    never_called, latest, raw=True, callback_group=loop)
        # Reliable: the plant sends a fault on change (and then at its state rate).
        self.plant_state_sub = self.create_subscription(PlantState, topics.PLANT_STATE.name, never_called,
                                                        conversions.qos_profile(topics.STATE_QOS), raw=True,
                                                        callback_group=loop)
        self.plant_state_take = PublisherTake(self.plant_state_sub)
        self.plant_serving = False  # no PlantState naming this controller seen yet
        self.plant_gate = plant_core.PublisherGate(f"{self.get_namespace().rstrip('/')}/{topics.PLANT_NODE}")
        self._check_publishers()
        self.create_timer(_GRAPH_CHECK_PERIOD_S, self._check_publishers)
        self.create_service(SetBool, topics.CONTROLLER_ENABLE[0], self._on_enable)
        self.create_service(Trigger, topics.CONTROLLER_HALT[0], self._on_halt)
        self.create_service(Trigger, topics.CONTROLLER_INTERRUPT[0], self._on_interrupt)
        self.create_service(Trigger, topics.CONTROLLER_RESUME[0], self._on_resume)
        self.create_service(Trigger, topics.CONTROLLER_RESET_FAULTS[0], self._on_reset)
        self.updater = diagnostics.Updater(self, hardware_id=f"pkm/{self.geometry.name}")
        self.updater.add("control loop", self._diag_loop)
        self.updater.add("command", self._diag_command)
        self.get_logger().info(f"control rate {rate:g} Hz, machine '{self.geometry.name}'")

    # --- the control period (loop thread) ----------------------------------------------------

    def realtime_step(self, now_ns: int) -> None:
        """Read, update, write: one control period (called by the ControlLoop)."""
        self.rate_check.tick()
        commands = [conversions.setpoint_command_from_cdr(data)
                    for data in take_all(self.setpoint_sub, _MAX_COMMANDS_PER_PERIOD)]
        commands += [conversions.trajectory_command_from_cdr(data)
                     for data in self.trajectory_take.drain(_MAX_COMMANDS_PER_PERIOD)]
        joint_state = take_newest(self.joint_state_sub)
        margins = take_newest(self.margins_sub)
        inputs = controller_core.ControllerInputs(
            commands=commands,
            feedback=conversions.feedback_from_cdr(joint_state) if joint_state is not None else None,
            watchdog=conversions.watchdog_verdict_from_cdr(margins) if margins is not None else None,
            **self._take_plant_fault())
        with self.lock:
            outputs = self.core.update(now_ns, inputs)
        self.last_now_ns = now_ns
        state = outputs.state
        if state is not None:
            if outputs.command_joints:
                self.command_pub.publish(conversions.joint_command_cdr(
                    state.stamp_ns, state.reference_joints, state.joint_velocities, self.period_s))
            self.state_pub.publish(conversions.controller_state_cdr(state))
            self.last_state = state
        for event in outputs.events:
            self._log(event)

    def _take_plant_fault(self) -> dict[str, Any]:
        """The ControllerInputs fields of the newest PlantState of the plant's own publisher: its
        fault reason ("" when none came or it is not in fault) and its stamp. Each sample in
        fault faults the core unless it already is, or the sample precedes the core's last reset:
        after a reset, a plant still in fault faults the controller again with its next state.
        And whether the plant serves this controller (the newest state seen names it; not before
        the first one): until then the core holds."""
        newest = None
        for data, gid in self.plant_state_take.take_all(_MAX_COMMANDS_PER_PERIOD):
            if self.plant_gate.admit(gid):
                newest = data
        report = conversions.plant_report_from_cdr(newest) if newest is not None else None
        if report is None:
            return {"plant_serving": self.plant_serving}
        self.plant_serving = report[2] == self.get_fully_qualified_name()
        return {"plant_fault": report[0], "plant_fault_stamp_ns": report[1],
                "plant_serving": self.plant_serving}

    def _check_publishers(self) -> None:
        """Who publishes the plant state (executor thread, 2 Hz)."""
        if self.plant_gate.update_graph(graph_endpoints(self, topics.PLANT_STATE.name)) and \
                self.plant_gate.foreign:
            self.get_logger().warning(f"foreign publisher(s) on {topics.PLANT_STATE.name} ignored: "
                                      f"{', '.join(self.plant_gate.foreign)}")

    def close(self) -> None:
        """Stop the trajectory take and free the take buffers (the loop has stopped; called
        before destroy_node)."""
        if not self.trajectory_take.stop():
            self.get_logger().error("the trajectory take thread did not stop")
        self.plant_state_take.close()

    def _log(self, event: controller_core.Event) -> None:
        # rclpy fixes the severity per call site: one call per severity.
        if event.severity == "error":
            self.get_logger().error(event.text)
        elif event.severity == "warning":
            self.get_logger().warning(event.text)
        else:
            self.get_logger().info(event.text)
        if event.severity != "info":
            self.updater.force_update()

    # --- parameters, services, diagnostics input (executor thread) ----------------------------

    def _apply_parameters(self, changes: dict[str, Any]) -> None:
        """Settable parameters (checked by their table) take effect between two periods."""
        with self.lock:
            self.config = dataclasses.replace(self.config, **changes)
            self.core.config = self.config

    def _on_enable(self, request: Any, response: Any) -> Any:
        with self.lock:
            response.message = self.core.set_enabled(bool(request.data))
        response.success = True
        return response

    def _on_halt(self, request: Any, response: Any) -> Any:
        return self._halt(response, controller_core.HALT_BY_SERVICE)

    def _on_interrupt(self, request: Any, response: Any) -> Any:
        return self._halt(response, controller_core.HALT_BY_CLIENT_INTERRUPT)

    def _halt(self, response: Any, reason: str) -> Any:
        with self.lock:
            response.message = self.core.halt(reason)
        response.success = True
        self.updater.force_update()
        return response

    def _on_resume(self, request: Any, response: Any) -> Any:
        with self.lock:
            response.success, response.message = self.core.resume()
        return response

    def _on_reset(self, request: Any, response: Any) -> Any:
        with self.lock:
            response.success, response.message = self.core.reset_faults(time.time_ns())
        return response

    def _diag_loop(self, status: diagnostics.StatusBuilder) -> None:
        self.rate_check.run(status)
        core = self.core
        mode, code, reason = core.status_and_mode()
        if core.fault_reason:
            status.merge_summary(diagnostics.ERROR, core.fault_reason)
        elif core.latch.latched:
            status.merge_summary(diagnostics.WARN, f"halted (latched): {core.latch.reason}"
                                 f"{_hint(core.latch.reason)}; ./pkm resume to go on")
        elif core.halt_reason:
            status.merge_summary(diagnostics.WARN, f"halted: {core.halt_reason}{_hint(core.halt_reason)}")
        age = core.feedback_age_s(self.last_now_ns) if self.last_now_ns else math.inf
        if core.feedback_joints is None or age > self.config.feedback_timeout_s:
            status.merge_summary(diagnostics.STALE,
                                 "no joint_states (is pkm_plant running? see its diagnostics)")
        status.add("mode [-]", int(mode))
        status.add("status [-]", int(code))
        status.add("reason", reason)
        status.add("joint_states age [s]", round(age, 4) if math.isfinite(age) else "never")
        status.add("watchdog scale [-]", core.watchdog_scale)
        if core.reference is not None:
            for name, value in zip(("x [m]", "y [m]", "beta [rad]"), core.reference, strict=True):
                status.add(f"reference {name}", value)
        loop = getattr(self, "loop_stats", None)
        if loop is not None:
            status.add("periods [-]", loop.periods)
            status.add("periods skipped [-]", loop.skipped)
            status.add("step overruns [-]", loop.overruns)
            status.add("max lateness [s]", loop.max_late_s)
            status.add("mean step [s]", loop.mean_step_s())
            status.add(topics.MAX_STEP_CPU_KEY, loop.max_step_cpu_s)

    def _diag_command(self, status: diagnostics.StatusBuilder) -> None:
        core = self.core
        if core.command_status != 0:
            status.summary(diagnostics.WARN, f"last command refused: {core.command_reason}")
        else:
            status.summary(diagnostics.OK, "last command accepted")
        status.add("commands received [-]", core.commands_received)
        status.add("refusals [-]", core.refusals)
        progress = core.intake_progress()
        status.add("trajectory intake [points]",
                   "none" if progress is None else f"{progress[0]}/{progress[1]}")
        status.add("command_timeout [s]", self.config.command_timeout_s)
        for topic in (topics.TOOL_SETPOINT.name, topics.TOOL_TRAJECTORY.name):
            status.add(topics.COMMAND_SUBSCRIBERS_KEY.format(topic=topic), self.count_subscribers(topic))


def _hint(halt_reason: str) -> str:
    """Which way to look, for a person at a monitor, after the reason of a halt."""
    if halt_reason.startswith("watchdog silent"):
        return " (is pkm_watchdog running?)"
    if "stale" in halt_reason:
        return " (is pkm_plant running?)"
    if "margin" in halt_reason:
        return " (move away from the singularity band: the setpoint that led here is shown in the state)"
    return ""


def main(args: list[str] | None = None) -> None:
    run_node(ControllerNode, args)


if __name__ == "__main__":
    main()
