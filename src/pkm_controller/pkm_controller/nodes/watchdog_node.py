# mypy: disable-error-code="no-untyped-call,attr-defined"
"""Singularity watchdog node (pkm_watchdog).

Computes the spec's margins (kinematics.margins + safety.combined_margin) on the commanded pose
(ControllerState.reference_tool) and on the measured pose (/joint_states through direct
kinematics), and publishes pkm_interfaces/SingularityMargins on /pkm/margins/commanded and
/pkm/margins/measured on every input message (so at the control rate), each with the thresholds
in force and the status and velocity scale of its own safety.HysteresisMonitor. When an input
stops arriving for longer than stale_timeout_s it publishes STATUS_STALE_INPUT with
velocity_scale 0 (which halts the controller) at stale_publish_rate_hz, and reports STALE on
/diagnostics ("pkm_watchdog: singularity margins", about 1 Hz).
"""

from __future__ import annotations

import math
import time
from typing import Any

from rclpy.node import Node

from pkm_controller import conversions, diagnostics, topics
from pkm_controller.nodes._runner import (
    declare,
    declare_watchdog_config,
    load_geometry,
    lookahead_pose,
    run_node,
)

Pose = tuple[float, float, float]


class _Source:
    """The watchdog's view of one input (commanded or measured)."""

    def __init__(self, name: str, monitor: Any, stale: Any) -> None:
        self.name = name
        self.monitor = monitor
        self.stale = stale
        self.pose: Any = None  # (x m, y m, beta rad) of the last input
        self.prev_pose: Pose | None = None
        self.prev_t = 0.0
        self.margin = math.nan
        self.binding = ""
        self.margins: Any = None
        self.min_margin = math.inf
        self.status = 0
        self.scale = 0.0
        self.reason = "no input yet"
        self.count = 0


class WatchdogNode(Node):
    """The singularity watchdog. Units: m, rad, s; margins dimensionless."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(topics.WATCHDOG_NODE, **kwargs)
        from pkm_interfaces.msg import ControllerState, SingularityMargins
        from sensor_msgs.msg import JointState

        from pkm_controller import safety

        self._safety = safety
        machine_file = declare(self, "machine_file", "", "machine YAML file; empty = the default")
        stale_s = declare(self, "stale_timeout_s", safety.WatchdogConfig().stale_timeout_s,
                          "an input silent for longer than this is STALE, s")
        self.config = declare_watchdog_config(self, stale_s)
        self.lookahead_s = declare(self, "lookahead_s", 0.02,
                                   "horizon of the look-ahead pose that tells approaching from leaving, s")
        measured_rate = declare(self, "measured_max_rate_hz", 500.0,
                                "at most this many measured-margin evaluations per second, Hz "
                                "(the plant publishes at 1 kHz; the control rate is enough)")
        self.measured_min_period_s = 1.0 / measured_rate if measured_rate > 0 else 0.0
        self._last_measured_eval = -math.inf
        stale_rate = declare(self, "stale_publish_rate_hz", 50.0,
                             "rate of STALE_INPUT margins while an input is stale, Hz")
        self.geometry = load_geometry(machine_file)
        self._SingularityMargins = SingularityMargins
        self.commanded = _Source("commanded", safety.HysteresisMonitor(self.config),
                                 safety.StaleInputMonitor(stale_s))
        self.measured = _Source("measured", safety.HysteresisMonitor(self.config),
                                safety.StaleInputMonitor(stale_s))
        self.events: list[str] = []
        stream = conversions.qos_profile(topics.STREAM_QOS)  # lossless at the control rate
        self.commanded_pub = self.create_publisher(SingularityMargins, topics.MARGINS_COMMANDED.name, stream)
        self.measured_pub = self.create_publisher(SingularityMargins, topics.MARGINS_MEASURED.name, stream)
        latest = conversions.qos_profile(conversions.CONTROL_INPUT_QOS)  # act on the newest sample
        self.create_subscription(ControllerState, topics.CONTROLLER_STATE.name, self._on_state, latest)
        self.create_subscription(JointState, topics.JOINT_STATES.name, self._on_joint_state, latest)
        self.updater = diagnostics.Updater(self, hardware_id=f"pkm/{self.geometry.name}")
        self.updater.add("singularity margins", self._diag_margins)
        self.updater.add("inputs", self._diag_inputs)
        self.create_timer(1.0 / stale_rate, self._check_stale)
        cfg = self.config
        self.get_logger().info(f"thresholds: decelerate {cfg.decelerate_threshold:g}, "
                               f"halt {cfg.halt_threshold:g}, leaving x{cfg.leaving_multiplier:g}")

    # --- inputs ------------------------------------------------------------------------------

    def _on_state(self, msg: Any) -> None:
        pose = (float(msg.reference_tool[0]), float(msg.reference_tool[1]), float(msg.reference_tool[2]))
        goal = (float(msg.goal_tool[0]), float(msg.goal_tool[1]), float(msg.goal_tool[2]))
        self._evaluate(self.commanded, pose, goal, msg.header.stamp, self.commanded_pub)

    def _on_joint_state(self, msg: Any) -> None:
        from pkm_controller import kinematics

        positions = conversions.joint_positions(msg)
        if positions is None:
            return  # lost feedback counts as no input: the stale check reports it
        now = time.monotonic()
        if now - self._last_measured_eval < self.measured_min_period_s:
            self.measured.stale.feed(now)
            return
        self._last_measured_eval = now
        fk = kinematics.direct_kinematics(self.geometry, *positions)
        if fk.status != kinematics.Status.OK:
            self.measured.stale.feed(time.monotonic())
            self._publish(self.measured, self.measured_pub, msg.header.stamp,
                          self._safety.WatchdogStatus.INVALID_INPUT, 0.0,
                          f"direct kinematics failed: {fk.reason}")
            return
        fk_pose: Any = fk.pose
        pose = (float(fk_pose[0]), float(fk_pose[1]), float(fk_pose[2]))
        self._evaluate(self.measured, pose, None, msg.header.stamp, self.measured_pub)

    def _evaluate(self, source: _Source, pose: Pose, goal: Pose | None, stamp: Any, publisher: Any) -> None:
        from pkm_controller import kinematics

        now = time.monotonic()
        source.stale.feed(now)
        source.count += 1
        # Velocity from consecutive poses gives the look-ahead direction (approaching or leaving).
        # Header stamps, not receipt times: messages that arrive in a burst keep their spacing.
        t = conversions.time_to_ns(stamp) * 1e-9
        velocity: Any = (0.0, 0.0, 0.0)
        if source.pose is not None and 0.0 < t - source.prev_t < 0.1:
            dt = t - source.prev_t
            velocity = tuple((a - b) / dt for a, b in zip(pose, source.pose, strict=True))
        source.prev_pose, source.pose, source.prev_t = source.pose, pose, t
        ahead = lookahead_pose(pose, velocity, goal, self.lookahead_s)
        m_now = kinematics.margins(self.geometry, *pose)
        m_next = kinematics.margins(self.geometry, *ahead) if ahead != pose else m_now
        thresholds = self.geometry.thresholds
        margin_now = (self._safety.combined_margin(m_now, thresholds) if m_now is not None
                      else (-math.inf, "assembly"))
        margin_next = (self._safety.combined_margin(m_next, thresholds)[0] if m_next is not None
                       else -math.inf)
        decision = source.monitor.update(margin_now[0], margin_next)
        source.margins = m_now
        source.margin, source.binding = margin_now
        source.min_margin = min(source.min_margin, margin_now[0])
        status, scale, reason = int(decision.status), float(decision.velocity_scale), decision.reason
        if source is self.commanded and self.measured.stale.is_stale(now):
            # The commanded margins are the watchdog's verdict for the controller: a stale
            # measured state halts motion through them too.
            age = self.measured.stale.age(now)
            why = "never received" if math.isinf(age) else f"silent for {age:.3f} s"
            status, scale = int(self._safety.WatchdogStatus.STALE_INPUT), 0.0
            reason = f"joint_states {why}: halt"
        self._publish(source, publisher, stamp, status, scale, reason)

    def _publish(self, source: _Source, publisher: Any, stamp: Any, status: int, scale: float,
                 reason: str) -> None:
        if status != source.status:
            name = self._safety.WatchdogStatus(status).name
            event = f"{source.name}: {name} ({reason})"
            self.events.append(event)
            # rclpy fixes the severity per call site: one call per severity.
            if status != 0:
                self.get_logger().warning(event)
            else:
                self.get_logger().info(event)
        source.status, source.scale, source.reason = status, scale, reason
        publisher.publish(conversions.margins_message(
            stamp=stamp, source=source.name, pose=source.pose or (math.nan,) * 3, margins=source.margins,
            margin=source.margin, binding=source.binding, thresholds=self.geometry.thresholds,
            watchdog=self.config, velocity_scale=scale, status=status, reason=reason))

    def _check_stale(self) -> None:
        now = time.monotonic()
        stamp = self.get_clock().now().to_msg()
        stale = self._safety.WatchdogStatus.STALE_INPUT
        for source, publisher in ((self.commanded, self.commanded_pub), (self.measured, self.measured_pub)):
            if source.stale.is_stale(now):
                age = source.stale.age(now)
                why = "never received" if math.isinf(age) else f"silent for {age:.3f} s"
                what = "controller state" if source is self.commanded else "joint_states"
                self._publish(source, publisher, stamp, int(stale), 0.0, f"{what} {why}: halt")

    # --- diagnostics -------------------------------------------------------------------------

    def _level(self, source: _Source) -> int:
        WS = self._safety.WatchdogStatus
        if source.status == WS.STALE_INPUT:
            return diagnostics.STALE
        if source.status in (WS.HALT, WS.INVALID_INPUT):
            return diagnostics.ERROR
        if source.status in (WS.DECELERATE_APPROACHING, WS.DECELERATE_LEAVING, WS.JOINT_BOUND):
            return diagnostics.WARN
        return diagnostics.OK

    def _diag_margins(self, status: diagnostics.StatusBuilder) -> None:
        status.summary(diagnostics.OK, "margins ok")
        for source in (self.commanded, self.measured):
            level = self._level(source)
            if level != diagnostics.OK:
                status.merge_summary(level, f"{source.name}: {source.reason}")
            name = source.name
            status.add(f"{name} status [-]", self._safety.WatchdogStatus(source.status).name)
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
        now = time.monotonic()
        status.summary(diagnostics.OK, "inputs fresh")
        for source, what in ((self.commanded, "controller state"), (self.measured, "joint_states")):
            age = source.stale.age(now)
            if source.stale.is_stale(now):
                status.merge_summary(diagnostics.STALE, f"{what} stale")
            status.add(f"{what} age [s]", round(age, 4) if math.isfinite(age) else "never")
            status.add(f"{what} messages [-]", source.count)


def main(args: list[str] | None = None) -> None:
    run_node(WatchdogNode, args)


if __name__ == "__main__":
    main()
