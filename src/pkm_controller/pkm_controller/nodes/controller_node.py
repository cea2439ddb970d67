# mypy: disable-error-code="no-untyped-call,attr-defined"
"""IK controller node (pkm_controller): tool setpoints and trajectories -> joint commands.

Every control period (control_rate_hz, default 500 Hz) it steps a trajectory.CartesianLimiter
toward the newest accepted goal, scaled by its own HysteresisMonitor and by the watchdog's
commanded-margin status (defence in depth), checks the next pose with safety.check_pose and
publishes one trajectory_msgs/JointTrajectory point (positions m, velocities m/s) plus a
pkm_interfaces/ControllerState. A refused command leaves the machine holding; its status and
reason go to ControllerState, /diagnostics and the log.

Zero header stamps: a setpoint whose stamp is zero is passed to safety.check_setpoint with
stamp_age_s=None, which treats it as "now" (as `ros2 topic pub` with an empty header sends).
"""

from __future__ import annotations

import bisect
import math
import time
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from pkm_controller import conversions, diagnostics, topics
from pkm_controller.nodes._runner import declare, declare_watchdog_config, load_geometry, run_node

Pose = tuple[float, float, float]

# Parameters a running controller accepts changes of; the others need a restart.
# A late callback catches up at most this long (s); beyond, the reference slows down in real
# time instead of jumping: the plant holds a late command after 10 ms (extrapolation_horizon_s),
# so a longer jump would be a following error.
_MAX_CATCH_UP_S = 0.01
# Commands kept for the time-aligned following-error check (~1-2 s at 500 Hz).
_HISTORY = 1000
# A velocity scale below this counts as a halt (see _watchdog_scale).
_MIN_SCALE = 0.02
_RUNTIME_PARAMETERS = {"command_timeout_s", "require_watchdog", "watchdog_timeout_s",
                       "following_error_limit", "arrival_feedback_tolerance"}


class ControllerNode(Node):
    """The IK controller. Units: m, rad, s; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(topics.CONTROLLER_NODE, **kwargs)
        from pkm_interfaces.msg import ControllerState, SingularityMargins, ToolSetpoint, ToolTrajectory
        from pkm_interfaces.srv import Halt, ResetFaults, SetEnabled
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from pkm_controller import safety, trajectory

        self._safety = safety
        self._trajectory = trajectory
        self._ControllerState = ControllerState
        self._msg_consts = ControllerState
        machine_file = declare(self, "machine_file", "", "machine YAML file; empty = the default")
        rate = declare(self, "control_rate_hz", 500.0, "control rate, Hz")
        self.command_timeout_s = declare(self, "command_timeout_s", 0.5,
                                         "refuse a setpoint whose header.stamp is older than this, s")
        self.require_watchdog = declare(self, "require_watchdog", True,
                                        "halt when no watchdog margins arrive within watchdog_timeout_s")
        self.watchdog_timeout_s = declare(self, "watchdog_timeout_s", 0.5,
                                          "watchdog silence that halts motion, s")
        self.following_error_limit = declare(self, "following_error_limit", 0.05,
                                             "feedback vs the reference at its stamp, per joint, "
                                             "beyond which the controller faults, m")
        self.arrival_feedback_tolerance = declare(self, "arrival_feedback_tolerance", 5e-5,
                                                  "feedback within this of the reference: arrived, m")
        self.feedback_timeout_s = declare(self, "feedback_timeout_s", 0.2,
                                          "joint_states silence that holds the machine, s")
        self.start_enabled = declare(self, "start_enabled", True, "enable motion at start")
        limiter_defaults = trajectory.LimiterConfig()
        feed = declare(self, "max_feed", limiter_defaults.max_feed, "maximum Cartesian feed, m/s")
        default_feed = declare(self, "default_feed", limiter_defaults.default_feed,
                               "feed when a setpoint gives 0, m/s")
        accel = declare(self, "max_accel", limiter_defaults.max_accel, "Cartesian acceleration limit, m/s^2")
        beta_rate = declare(self, "max_beta_rate", limiter_defaults.max_beta_rate, "beta rate limit, rad/s")
        beta_accel = declare(self, "max_beta_accel", limiter_defaults.max_beta_accel,
                             "beta acceleration limit, rad/s^2")
        blend = declare(self, "blend_tolerance", 5e-4,
                        "streamed trajectories: distance to an intermediate waypoint at which the "
                        "path blends into the next one (G64-like); 0 = exact stop at each, m")
        arrival = declare(self, "arrival_tolerance", limiter_defaults.arrival_tolerance,
                          "reference within this of the goal counts as arrived, m or rad")
        self.watchdog_config = declare_watchdog_config(self, self.watchdog_timeout_s)
        if not (math.isfinite(rate) and 1.0 <= rate <= 5000.0):
            from pkm_controller.errors import ConfigError
            raise ConfigError(f"control_rate_hz = {rate!r}: must be within [1, 5000] Hz")
        self.period_s = 1.0 / rate
        self.geometry = load_geometry(machine_file)
        self.limiter_config = trajectory.LimiterConfig(
            period_s=self.period_s, max_feed=feed, default_feed=default_feed, max_accel=accel,
            max_beta_rate=beta_rate, max_beta_accel=beta_accel, arrival_tolerance=arrival,
            blend_tolerance=blend)
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.monitor = safety.HysteresisMonitor(self.watchdog_config)
        self.limiter: Any = None  # built from the first feedback, so that the start has no jump
        self.reference: Any = None  # Pose (m, m, rad) once initialised
        self.reference_joints: Any = None  # (rho1, rho2, rho3) m once initialised
        self.reference_velocity: Pose = (0.0, 0.0, 0.0)
        self.joint_velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.goal: Any = None
        self.arrived = False
        self.enabled = bool(self.start_enabled)
        self.fault_reason = ""
        self.halted_by_user = False
        self.command_status = int(ControllerState.STATUS_OK)
        self.command_reason = ""
        self.last_command_stamp = conversions.ns_to_time(0)
        self.mode = int(ControllerState.MODE_HOLD)
        self.watchdog_halt_reason = ""
        self.refusals = 0
        self.feedback: Any = None  # measured joints, m
        self.feedback_pose: Any = None  # measured pose by direct kinematics
        self.feedback_t = -math.inf
        self.watchdog_t = -math.inf
        self.watchdog_scale = 1.0
        self.watchdog_status = 0
        self.watchdog_reason = ""
        self.measured_status = 0
        self.plant_fault = ""
        self._pending: tuple[str, Any] | None = None
        self._last_tick = time.monotonic()
        self._step_clock = time.monotonic()
        self.feedback_stamp_ns = 0
        self._history: list[tuple[int, Any]] = []  # (stamp ns, reference joints m) of each command
        self._history_stamps: list[int] = []
        self.rate_check = diagnostics.FrequencyStatus(rate, rate)

        stream = conversions.qos_profile(topics.STREAM_QOS)  # lossless at the control rate
        command = conversions.qos_profile(topics.COMMAND_QOS)  # no command lost, none replayed
        self.command_pub = self.create_publisher(JointTrajectory, topics.JOINT_COMMANDS.name, stream)
        self.state_pub = self.create_publisher(ControllerState, topics.CONTROLLER_STATE.name, stream)
        self.create_subscription(ToolSetpoint, topics.TOOL_SETPOINT.name, self._on_setpoint, command)
        self.create_subscription(ToolTrajectory, topics.TOOL_TRAJECTORY.name, self._on_trajectory, command)
        latest = conversions.qos_profile(conversions.CONTROL_INPUT_QOS)  # newest sample only
        self.create_subscription(JointState, topics.JOINT_STATES.name, self._on_joint_state, latest)
        self.create_subscription(SingularityMargins, topics.MARGINS_COMMANDED.name,
                                 self._on_commanded_margins, latest)
        # Only the commanded margins: the watchdog folds a stale measured state into them, and
        # a second 500 Hz-1 kHz subscription costs a loaded 2-core host more than it adds.
        from diagnostic_msgs.msg import DiagnosticArray
        self.create_subscription(DiagnosticArray, topics.DIAGNOSTICS.name, self._on_diagnostics,
                                 conversions.qos_profile(topics.DIAGNOSTICS.qos))
        self.create_service(SetEnabled, topics.CONTROLLER_ENABLE[0], self._on_enable)
        self.create_service(Halt, topics.CONTROLLER_HALT[0], self._on_halt)
        self.create_service(ResetFaults, topics.CONTROLLER_RESET_FAULTS[0], self._on_reset)
        self.updater = diagnostics.Updater(self, hardware_id=f"pkm/{self.geometry.name}")
        self.updater.add("control loop", self._diag_loop)
        self.updater.add("command", self._diag_command)
        self.timer = self.create_timer(self.period_s, self._tick)
        self.get_logger().info(f"control rate {rate:g} Hz, machine '{self.geometry.name}'")

    # --- parameters --------------------------------------------------------------------------

    def _on_set_parameters(self, params: list[Any]) -> SetParametersResult:
        for p in params:
            if p.name not in _RUNTIME_PARAMETERS:
                return SetParametersResult(successful=False,
                                           reason=f"{p.name} is read-only while running (restart the node)")
            if p.name == "require_watchdog":
                if not isinstance(p.value, bool):
                    return SetParametersResult(successful=False, reason="require_watchdog must be a bool")
            elif not (isinstance(p.value, float | int) and math.isfinite(p.value) and p.value > 0):
                return SetParametersResult(successful=False, reason=f"{p.name} must be a positive number")
        for p in params:
            setattr(self, p.name, p.value)
        return SetParametersResult(successful=True)

    # --- inputs ------------------------------------------------------------------------------

    def _now_ns(self) -> int:
        return int(self.get_clock().now().nanoseconds)

    def _on_setpoint(self, msg: Any) -> None:
        self._pending = ("setpoint", msg)

    def _on_trajectory(self, msg: Any) -> None:
        self._pending = ("trajectory", msg)

    def _on_joint_state(self, msg: Any) -> None:
        positions = conversions.joint_positions(msg)
        if positions is None:
            return  # lost feedback: the timeout below holds the machine
        from pkm_controller import kinematics
        fk = kinematics.direct_kinematics(self.geometry, *positions)
        self.feedback = positions
        self.feedback_pose = fk.pose if fk.status == kinematics.Status.OK else None
        self.feedback_t = time.monotonic()
        self.feedback_stamp_ns = conversions.time_to_ns(msg.header.stamp)

    def _on_commanded_margins(self, msg: Any) -> None:
        self.watchdog_t = time.monotonic()
        self.watchdog_scale = float(msg.velocity_scale) if math.isfinite(msg.velocity_scale) else 0.0
        self.watchdog_status = int(msg.status)
        self.watchdog_reason = msg.reason

    def _on_measured_margins(self, msg: Any) -> None:
        self.watchdog_t = time.monotonic()
        self.measured_status = int(msg.status)
        if self.measured_status in (self._safety.WatchdogStatus.STALE_INPUT,
                                    self._safety.WatchdogStatus.INVALID_INPUT):
            self.watchdog_reason = f"measured: {msg.reason}"

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            if status.name.startswith(f"{topics.PLANT_NODE}:") and \
                    conversions.diagnostic_level(status.level) == diagnostics.ERROR and not self.fault_reason:
                self._fault(f"plant fault: {status.message}")

    # --- services ----------------------------------------------------------------------------

    def _on_enable(self, request: Any, response: Any) -> Any:
        self.enabled = bool(request.enable)
        if not self.enabled and self.limiter is not None:
            self.limiter.hold()
        response.success = True
        response.message = "enabled" if self.enabled else "disabled: holding"
        return response

    def _on_halt(self, request: Any, response: Any) -> Any:
        if self.limiter is not None:
            self.limiter.hold()
        self.goal = self.reference
        response.success = True
        response.message = "halting: decelerating to rest and holding"
        return response

    def _on_reset(self, request: Any, response: Any) -> Any:
        if self.feedback is None or self.feedback_pose is None:
            response.success, response.message = False, "no valid feedback: cannot reset"
            return response
        self.fault_reason = ""
        self.monitor.reset()
        self.limiter.reset(self.feedback_pose)
        self.reference = self.feedback_pose
        self.goal = self.feedback_pose
        response.success, response.message = True, "faults cleared; holding at the measured pose"
        return response

    # --- the control period ------------------------------------------------------------------

    def _fault(self, reason: str) -> None:
        self.fault_reason = reason
        if self.limiter is not None and self.feedback_pose is not None:
            # As LinuxCNC on a following error: motion stops and the command takes the measured
            # position, so the axes hold where they are and the plant's fault can be reset.
            self.limiter.reset(self.feedback_pose)
            self.reference = self.feedback_pose
            self.reference_velocity = (0.0, 0.0, 0.0)
            self.joint_velocity = (0.0, 0.0, 0.0)
            self.goal = self.feedback_pose
        elif self.limiter is not None:
            self.limiter.hold()
        self.get_logger().error(reason)
        self.updater.force_update()

    def _refuse(self, stamp: Any, status: int, reason: str) -> None:
        self.command_status, self.command_reason = int(status), reason
        self.last_command_stamp = stamp
        self.refusals += 1
        if self.limiter is not None:
            self.limiter.hold()  # a refusal stops the current move: the machine holds
            self.goal = self.reference
        self.get_logger().warning(f"command refused: {reason}")
        self.updater.force_update()

    def _handle_pending(self) -> None:
        kind, msg = self._pending  # type: ignore[misc]
        self._pending = None
        S = self._safety.CommandStatus
        stamp = msg.header.stamp
        if not self.enabled:
            self._refuse(stamp, S.REFUSED_DISABLED, "motion is disabled (call enable)")
            return
        if self.fault_reason:
            self._refuse(stamp, S.FAULT, f"faulted: {self.fault_reason} (call reset_faults)")
            return
        age = conversions.stamp_age_s(stamp, self._now_ns())
        points = [msg] if kind == "setpoint" else list(msg.points)
        if not points:
            self._refuse(stamp, S.REFUSED_NON_FINITE, "trajectory has no points")
            return
        for index, point in enumerate(points):
            where = "" if kind == "setpoint" else f"waypoint {index}: "
            # The feed is an input too: refused here, so that no bad value reaches the limiter.
            feed = float(point.feed_rate)
            if not (math.isfinite(feed) and feed >= 0.0):
                self._refuse(stamp, S.REFUSED_NON_FINITE,
                             where + f"feed_rate = {feed!r} m/s: must be finite and >= 0")
                return
            verdict = self._safety.check_setpoint(
                self.geometry, *conversions.setpoint_pose(point), frame_id=msg.header.frame_id,
                expected_frame=topics.BASE_FRAME, stamp_age_s=age, max_age_s=self.command_timeout_s,
                watchdog=self.watchdog_config)
            if verdict.status != S.OK:
                self._refuse(stamp, verdict.status, where + verdict.reason)
                return
        if kind == "setpoint":
            self.limiter.set_goal(*conversions.setpoint_pose(msg), feed=float(msg.feed_rate))
            self.mode = int(self._ControllerState.MODE_SETPOINT)
        else:
            waypoints = [self._trajectory.Waypoint(conversions.duration_to_seconds(p.time_from_start),
                                                   p.x, p.y, p.beta, p.feed_rate) for p in points]
            self.limiter.set_path(waypoints)
            self.mode = int(self._ControllerState.MODE_TRAJECTORY)
        self.goal = conversions.setpoint_pose(points[-1])
        self.halted_by_user = False
        self.command_status, self.command_reason = int(S.OK), ""
        self.last_command_stamp = stamp

    def _watchdog_scale(self, now: float) -> tuple[float, str]:
        """The velocity scale the watchdog allows, and why it is below 1 (empty when it is 1)."""
        WS = self._safety.WatchdogStatus
        if not self.require_watchdog:
            return 1.0, ""
        if now - self.watchdog_t > self.watchdog_timeout_s:
            return 0.0, "watchdog silent"
        if self.measured_status in (WS.STALE_INPUT, WS.INVALID_INPUT):
            return 0.0, self.watchdog_reason or "watchdog: measured input stale"
        if self.watchdog_status in (WS.STALE_INPUT, WS.INVALID_INPUT, WS.HALT):
            return 0.0, f"watchdog: {self.watchdog_reason}"
        scale = max(0.0, min(1.0, self.watchdog_scale))
        if scale < _MIN_SCALE:
            # The scale falls linearly to 0 at the halt threshold, so the margin would approach
            # it only asymptotically: below _MIN_SCALE the controller halts outright.
            return 0.0, f"watchdog: {self.watchdog_reason} (scale {scale:.3f})"
        return scale, ""

    def _tick(self) -> None:
        now = time.monotonic()
        self.rate_check.tick()
        self._last_tick = now
        if self.feedback is None or self.feedback_pose is None:
            return  # no reference yet: wait for the plant, command nothing
        if self.limiter is None:
            self.limiter = self._trajectory.CartesianLimiter(self.limiter_config, self.geometry,
                                                             self.feedback_pose)
            self.reference = self.feedback_pose
            self.reference_joints = self.feedback
            self.goal = self.feedback_pose
            self._step_clock = now
        if self._pending is not None:
            self._handle_pending()
        feedback_stale = now - self.feedback_t > self.feedback_timeout_s
        if feedback_stale and not self.fault_reason:
            self.watchdog_halt_reason = "joint_states stale"
        # Following error in joint space (LinuxCNC: beyond the bound disables motion, names the
        # joint), against the reference that was in force when the feedback was measured: DDS
        # delivery on a loaded host lags by tens of ms, which is not the axis's error.
        aligned_ref = self._reference_at(self.feedback_stamp_ns)
        aligned = aligned_ref[0] if aligned_ref is not None else None
        if aligned is not None and not self.fault_reason and not feedback_stale:
            for name, ref, meas in zip(topics.JOINT_NAMES, aligned, self.feedback, strict=True):
                if abs(ref - meas) > self.following_error_limit:
                    self._fault(f"following error on {name}: {abs(ref - meas):.4g} m > "
                                f"{self.following_error_limit:g} m")
                    break
        scale, halt_reason = self._watchdog_scale(now)
        if feedback_stale:
            scale, halt_reason = 0.0, "joint_states stale"
        # Own hysteresis on the reference (defence in depth: the watchdog may be wrong or late).
        own = self._own_decision()
        if own is not None:
            own_scale = own.velocity_scale if own.velocity_scale >= _MIN_SCALE else 0.0
            if own_scale < scale:
                scale = own_scale
                if own_scale <= 0.0:
                    halt_reason = f"controller monitor: {own.reason}"
        if self.fault_reason or not self.enabled:
            scale = 0.0
        self.watchdog_halt_reason = halt_reason if scale <= 0.0 else ""
        # The limiter advances one period per step; when this callback ran late (a loaded
        # machine), catch up so that the reference keeps real time and the velocity
        # feed-forward the plant extrapolates with stays true.
        due = int((now - self._step_clock) / self.period_s + 0.5)
        max_steps = max(1, round(_MAX_CATCH_UP_S / self.period_s))
        steps = max(1, min(max_steps, due))
        self._step_clock = now if due > max_steps else self._step_clock + steps * self.period_s
        for _ in range(steps):
            step = self.limiter.step(scale)
            if not self._accept(step):
                break
        self.arrived = bool(step.arrived) and not feedback_stale and all(
            abs(r - m) <= self.arrival_feedback_tolerance
            for r, m in zip(self.reference_joints, self.feedback, strict=True))
        now_ns = self._now_ns()
        stamp = conversions.ns_to_time(now_ns)
        self._history.append((now_ns, (self.reference_joints, self.reference)))
        self._history_stamps.append(now_ns)
        if len(self._history) > _HISTORY:
            del self._history[:_HISTORY // 2]
            del self._history_stamps[:_HISTORY // 2]
        self.command_pub.publish(conversions.joint_command(stamp, self.reference_joints,
                                                           self.joint_velocity, self.period_s))
        self._publish_state(stamp)

    def _reference_at(self, t_ns: int) -> Any:
        """(joints m, tool pose) of the reference commanded at or just before t_ns (ns), or None."""
        index = bisect.bisect_right(self._history_stamps, t_ns) - 1
        if index < 0:
            return None
        return self._history[index][1]

    def _accept(self, step: Any) -> bool:
        """Check the limiter's next pose; take it as the reference, or stop on the last good one."""
        pose = tuple(step.pose)
        verdict = self._safety.check_pose(self.geometry, pose[0], pose[1], pose[2], self.watchdog_config)
        S = self._safety.CommandStatus
        if verdict.status != S.OK or verdict.joints is None or not self._within_limits(verdict.joints):
            # The last line of defence: never send a pose that fails the checks; stop on the last
            # good one (an abrupt stop, but inside every limit).
            self.limiter.reset(self.reference)
            self.reference_velocity = (0.0, 0.0, 0.0)
            self.joint_velocity = (0.0, 0.0, 0.0)
            if not self.watchdog_halt_reason:
                self.watchdog_halt_reason = f"next pose refused: {verdict.reason}"
            return False
        self.reference = pose
        self.reference_joints = tuple(verdict.joints)
        self.reference_velocity = tuple(step.velocity)
        self.joint_velocity = tuple(step.joint_velocities)
        return True

    def _own_decision(self) -> Any:
        from pkm_controller import kinematics

        ref = self.reference
        if ref is None:
            return None
        speed = math.sqrt(sum(v * v for v in self.reference_velocity))
        ahead = self.limiter.lookahead(max(speed * 10 * self.period_s, 1e-3))
        m_now = kinematics.margins(self.geometry, *ref)
        m_next = kinematics.margins(self.geometry, *ahead)
        if m_now is None or m_next is None:
            return self.monitor.update(float("nan"), float("nan"))
        thresholds = self.geometry.thresholds
        now_margin, _ = self._safety.combined_margin(m_now, thresholds)
        next_margin, _ = self._safety.combined_margin(m_next, thresholds)
        return self.monitor.update(now_margin, next_margin)

    def _within_limits(self, joints: Any) -> bool:
        limits = self.geometry.joint_limits
        if limits is None:
            return all(math.isfinite(q) for q in joints)
        return all(axis.lower <= q <= axis.upper for axis, q in zip(limits.axes, joints, strict=True))

    def _status_and_mode(self) -> tuple[int, int, str]:
        C = self._ControllerState
        if self.fault_reason:
            return int(C.MODE_FAULT), int(C.STATUS_FAULT), self.fault_reason
        if not self.enabled:
            return int(C.MODE_DISABLED), self.command_status, self.command_reason or "disabled"
        # A refusal keeps its status until the next command (the client matches it by stamp);
        # a watchdog halt then shows in the mode.
        if self.command_status != int(C.STATUS_OK):
            mode = int(C.MODE_HALTED) if self.watchdog_halt_reason else int(C.MODE_HOLD)
            return mode, self.command_status, self.command_reason
        if self.watchdog_halt_reason:
            return int(C.MODE_HALTED), int(C.STATUS_HALTED_BY_WATCHDOG), self.watchdog_halt_reason
        mode = int(C.MODE_HOLD) if self.arrived else self.mode
        return mode, self.command_status, self.command_reason

    def _publish_state(self, stamp: Any) -> None:
        msg = self._ControllerState()
        msg.header.stamp = stamp
        msg.header.frame_id = topics.BASE_FRAME
        msg.joint_names = list(topics.JOINT_NAMES)
        msg.reference_positions = [float(v) for v in self.reference_joints]
        msg.reference_velocities = [float(v) for v in self.joint_velocity]
        msg.feedback_positions = [float(v) for v in self.feedback]
        # Errors against the reference in force when the feedback was measured (its stamp), as
        # ros2_control's state compares reference and feedback of one update: the DDS delivery
        # delay of the feedback is not a tracking error.
        aligned = self._reference_at(self.feedback_stamp_ns)
        ref_joints, ref_tool = aligned if aligned is not None else (self.reference_joints, self.reference)
        msg.error_positions = [float(r - m) for r, m in zip(ref_joints, self.feedback, strict=True)]
        msg.reference_tool = [float(v) for v in self.reference]
        fb = self.feedback_pose or (math.nan, math.nan, math.nan)
        msg.feedback_tool = [float(v) for v in fb]
        msg.error_tool = [float(r - m) for r, m in zip(ref_tool, fb, strict=True)]
        msg.goal_tool = [float(v) for v in (self.goal or self.reference)]
        msg.mode, msg.status, msg.reason = self._status_and_mode()
        msg.last_command_stamp = self.last_command_stamp
        msg.arrived = self.arrived
        self.state_pub.publish(msg)

    # --- diagnostics -------------------------------------------------------------------------

    def _diag_loop(self, status: diagnostics.StatusBuilder) -> None:
        self.rate_check.run(status)
        mode, code, reason = self._status_and_mode()
        if self.fault_reason:
            status.merge_summary(diagnostics.ERROR, self.fault_reason)
        elif self.watchdog_halt_reason:
            status.merge_summary(diagnostics.WARN, f"halted: {self.watchdog_halt_reason}")
        age = time.monotonic() - self.feedback_t
        if self.feedback is None or age > self.feedback_timeout_s:
            status.merge_summary(diagnostics.STALE, "no joint_states")
        status.add("mode [-]", mode)
        status.add("status [-]", code)
        status.add("reason", reason)
        status.add("joint_states age [s]", round(age, 4) if math.isfinite(age) else "never")
        status.add("watchdog scale [-]", self.watchdog_scale)
        if self.reference is not None:
            for name, value in zip(("x [m]", "y [m]", "beta [rad]"), self.reference, strict=True):
                status.add(f"reference {name}", value)

    def _diag_command(self, status: diagnostics.StatusBuilder) -> None:
        if self.command_status != 0:
            status.summary(diagnostics.WARN, f"last command refused: {self.command_reason}")
        else:
            status.summary(diagnostics.OK, "last command accepted")
        status.add("refusals [-]", self.refusals)
        status.add("command_timeout [s]", self.command_timeout_s)


def main(args: list[str] | None = None) -> None:
    run_node(ControllerNode, args)


if __name__ == "__main__":
    main()
