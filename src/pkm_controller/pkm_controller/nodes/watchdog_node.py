"""Singularity watchdog node (pkm_watchdog).

The decisions are in watchdog_core.WatchdogCore. Every period of its loop (the machine's control
rate) the node takes every ControllerState and every JointState that arrived (raw CDR; none is
skipped), lets the core evaluate each (the spec's margins on the commanded reference pose and on
the measured pose by direct kinematics), and publishes one pkm_interfaces/SingularityMargins per
sample on /pkm/margins/commanded and /pkm/margins/measured, with the thresholds in force and the
status and velocity scale of the source's hysteresis monitor. An input silent for longer than
stale_timeout_s gives STATUS_STALE_INPUT with velocity_scale 0 (which halts the controller) at
stale_publish_rate_hz, and STALE on /diagnostics ("pkm_watchdog: singularity margins", ~1 Hz).
"""

from __future__ import annotations

import math
import time
from typing import Any

from pkm_interfaces.msg import ControllerState, SingularityMargins
from sensor_msgs.msg import JointState

from pkm_controller import conversions, diagnostics, machine, parameters, safety, topics, watchdog_core
from pkm_controller.nodes._realtime import TakenByLoop, never_called, take_all
from pkm_controller.nodes._runner import PkmNode, declare_parameters, run_node


class WatchdogNode(PkmNode):
    """The singularity watchdog. Units: m, rad, s; margins dimensionless. Parameters:
    parameters.WATCHDOG (the thresholds are the machine file's, read-only)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(topics.WATCHDOG_NODE, **kwargs)
        declared = declare_parameters(self, parameters.WATCHDOG)  # nothing settable while running
        value = declared.values
        self.period_s = 1.0 / value["loop_rate_hz"]
        self.realtime_priority: int = value["realtime_priority"]
        self.geometry = declared.machine
        self.config = machine.watchdog_config(self.geometry.thresholds, value["stale_timeout_s"])
        self.stale_period_ns = round(1e9 / value["stale_publish_rate_hz"])
        self._next_stale_check_ns = 0
        self.core = watchdog_core.WatchdogCore(self.geometry, self.config, value["lookahead_s"])
        self.encoders = {source: conversions.MarginsEncoder(source, self.geometry.thresholds, self.config)
                         for source in (watchdog_core.COMMANDED, watchdog_core.MEASURED)}
        stream = conversions.qos_profile(topics.STREAM_QOS)  # lossless at the control rate
        self.publishers_by_source = {
            watchdog_core.COMMANDED: self.create_publisher(SingularityMargins, topics.MARGINS_COMMANDED.name,
                                                           stream),
            watchdog_core.MEASURED: self.create_publisher(SingularityMargins, topics.MARGINS_MEASURED.name,
                                                          stream),
        }
        # Every sample is evaluated: the inputs keep the streams' depth (1 s of samples).
        loop = TakenByLoop()
        inputs = conversions.qos_profile(conversions.CONTROL_STREAM_INPUT_QOS)
        self.state_sub = self.create_subscription(ControllerState, topics.CONTROLLER_STATE.name, never_called,
                                                  inputs, raw=True, callback_group=loop)
        self.joint_state_sub = self.create_subscription(JointState, topics.JOINT_STATES.name, never_called,
                                                        inputs, raw=True, callback_group=loop)
        self.updater = diagnostics.Updater(self, hardware_id=f"pkm/{self.geometry.name}")
        self.updater.add("singularity margins", self._diag_margins)
        self.updater.add("inputs", self._diag_inputs)
        cfg = self.config
        self.get_logger().info(f"thresholds: decelerate {cfg.decelerate_threshold:g}, "
                               f"halt {cfg.halt_threshold:g}, leaving x{cfg.leaving_multiplier:g}")

    # --- the loop period ---------------------------------------------------------------------

    def realtime_step(self, now_ns: int) -> None:
        """Evaluate every sample that arrived since the last period, then the stale check."""
        core = self.core
        for data in take_all(self.joint_state_sub):
            feedback = conversions.feedback_from_cdr(data)
            report = core.on_measured(now_ns, feedback.stamp_ns, feedback.positions)
            if report is not None:
                self._publish(report)
        for data in take_all(self.state_sub):
            commanded = conversions.commanded_pose_from_cdr(data)
            if commanded is not None:
                self._publish(core.on_commanded(now_ns, *commanded))
        if now_ns >= self._next_stale_check_ns:
            self._next_stale_check_ns = now_ns + self.stale_period_ns
            for report in core.stale_reports(now_ns):
                self._publish(report)
        if core.events:
            events, core.events = core.events, []
            for status, text in events:
                # rclpy fixes the severity per call site: one call per severity.
                if status == safety.WatchdogStatus.OK:
                    self.get_logger().info(text)
                else:
                    self.get_logger().warning(text)

    def _publish(self, report: watchdog_core.MarginReport) -> None:
        self.publishers_by_source[report.source].publish(self.encoders[report.source].encode(report))

    # --- diagnostics -------------------------------------------------------------------------

    @staticmethod
    def _level(status: safety.WatchdogStatus) -> int:
        WS = safety.WatchdogStatus
        if status == WS.STALE_INPUT:
            return diagnostics.STALE
        if status in (WS.HALT, WS.INVALID_INPUT):
            return diagnostics.ERROR
        if status in (WS.DECELERATE_APPROACHING, WS.DECELERATE_LEAVING, WS.JOINT_BOUND):
            return diagnostics.WARN
        return diagnostics.OK

    def _diag_margins(self, status: diagnostics.StatusBuilder) -> None:
        status.summary(diagnostics.OK, "margins ok")
        for source in (self.core.commanded, self.core.measured):
            level = self._level(source.status)
            if level != diagnostics.OK:
                status.merge_summary(level, f"{source.name}: {source.reason}")
            name = source.name
            status.add(f"{name} status [-]", source.status.name)
            status.add(f"{name} margin [-]", source.margin)
            status.add(f"{name} binding", source.binding)
            status.add(f"{name} velocity scale [-]", source.scale)
            status.add(f"{name} minimum margin [-]", source.min_margin)
            if source.margins is not None:
                for field in ("lambda_1", "lambda_2", "det_a", "m_a", "m_b"):
                    status.add(f"{name} {field} [-]", float(getattr(source.margins, field)))
        status.add("decelerate threshold [-]", self.config.decelerate_threshold)
        status.add("halt threshold [-]", self.config.halt_threshold)
        status.add("leaving multiplier [-]", self.config.leaving_multiplier)

    def _diag_inputs(self, status: diagnostics.StatusBuilder) -> None:
        now = time.time_ns() * 1e-9
        status.summary(diagnostics.OK, "inputs fresh")
        for source, what in ((self.core.commanded, "controller state"), (self.core.measured, "joint_states")):
            age = source.stale.age(now)
            if source.stale.is_stale(now):
                source_node = "pkm_controller" if source is self.core.commanded else "pkm_plant"
                status.merge_summary(diagnostics.STALE, f"{what} stale (is {source_node} running?)")
            status.add(f"{what} age [s]", round(age, 4) if math.isfinite(age) else "never")
            status.add(f"{what} messages [-]", source.count)
        loop = getattr(self, "loop_stats", None)
        if loop is not None:
            status.add("periods [-]", loop.periods)
            status.add("periods skipped [-]", loop.skipped)
            status.add("max lateness [s]", loop.max_late_s)


def main(args: list[str] | None = None) -> None:
    run_node(WatchdogNode, args)


if __name__ == "__main__":
    main()
