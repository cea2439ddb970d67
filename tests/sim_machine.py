"""The whole machine's cores in one process with a made-up clock (no ROS), for unit tests.

Each period, in the order of the servo cycle: the plant's scheduler runs to now and measures; the
watchdog evaluates the measured joints and the previous commanded reference; the controller
updates with the feedback, the watchdog's commanded verdict and the commands given to `send`; its
joint command is queued in the plant, due one period later (what the nodes do over DDS, without
the delivery delay unless `feedback_delay_periods` or `command_delay_periods` add one). Faults
cross as the nodes' typed states carry them: the plant's state in fault reaches the controller
(`ControllerInputs.plant_fault`, with the plant's stamp) the next period, and the controller's
mode FAULT reaches the plant's scheduler (`set_controller_fault`), unless `link_faults` is false.
A process descheduled for a while is `plant_running` or `controller_running` set false: the plant
neither updates nor measures (the controller's commands queue up for it), the controller sends
nothing.
"""

from __future__ import annotations

import collections
import dataclasses
from collections.abc import Sequence

from pkm_controller import controller_core, plant_core, plant_model, safety, trajectory, watchdog_core
from pkm_controller.controller_core import Command, CommandKind, CommandPoint, ControllerInputs, Feedback
from pkm_controller.kinematics import Geometry, inverse_kinematics
from pkm_controller.machine import load_machine

BASE = "pkm_base"
T0_NS = 1_700_000_000 * 10**9


def setpoint(x: float, y: float, beta: float, feed: float = 0.0, stamp_ns: int = 0,
             frame_id: str = BASE) -> Command:
    return Command(CommandKind.SETPOINT, stamp_ns, frame_id, (CommandPoint(x, y, beta, feed),))


def trajectory_command(points: Sequence[tuple[float, float, float, float, float]], stamp_ns: int = 0,
                       frame_id: str = BASE) -> Command:
    """points: (time_from_start s, x, y, beta, feed)."""
    return Command(CommandKind.TRAJECTORY, stamp_ns, frame_id,
                   tuple(CommandPoint(x, y, b, f, t) for t, x, y, b, f in points))


class SimulatedMachine:
    """Controller, watchdog and plant cores stepped together (see the module docstring)."""

    def __init__(self, *, rate_hz: float = 500.0, geometry: Geometry | None = None,
                 watchdog: safety.WatchdogConfig | None = None,
                 controller_watchdog: safety.WatchdogConfig | None = None,
                 max_feed: float = 0.2, plant_following_error: float = 0.03,
                 feedback_delay_periods: int = 0, command_delay_periods: int = 0,
                 link_faults: bool = True, **controller_overrides: object) -> None:
        self.geometry = geometry or load_machine(None)
        self.period_s = 1.0 / rate_hz
        self.period_ns = round(self.period_s * 1e9)
        limiter = trajectory.LimiterConfig(period_s=self.period_s, max_feed=max_feed)
        watchdog_config = watchdog or safety.WatchdogConfig()
        self.controller_config = controller_core.ControllerConfig(
            period_s=self.period_s, limiter=limiter, watchdog=controller_watchdog or safety.WatchdogConfig(),
            **controller_overrides)  # type: ignore[arg-type]
        self.controller = controller_core.ControllerCore(self.controller_config, self.geometry,
                                                         base_frame=BASE)
        self.watchdog = watchdog_core.WatchdogCore(self.geometry, watchdog_config)
        base = plant_model.PlantConfig.from_geometry(self.geometry)
        axes = tuple(dataclasses.replace(a, following_error_limit=plant_following_error,
                                         max_velocity=a.max_velocity * 1.5,
                                         max_acceleration=a.max_acceleration * 1.5) for a in base.axes)
        plant_config = dataclasses.replace(base, axes=axes, period_s=min(0.001, self.period_s),
                                           command_timeout_s=0.2)
        centre = self.geometry.workspace.center if self.geometry.workspace else (0.0, 0.0)
        start = inverse_kinematics(self.geometry, centre[0], centre[1], 0.0).joints
        assert start is not None
        self.model = plant_model.PlantModel(plant_config, self.geometry, start)
        self.scheduler = plant_core.CommandScheduler(plant_core.SchedulerConfig(), self.model)
        self.now_ns = T0_NS
        self.pending: list[Command] = []
        self.states: list[controller_core.ControllerState] = []
        self.events: list[controller_core.Event] = []
        self.reports: list[watchdog_core.MarginReport] = []
        self._last_state: controller_core.ControllerState | None = None
        self._feedback: collections.deque[Feedback] = collections.deque()
        # (stamp ns, positions, velocities, sent: the controller's command_joints)
        self._commands: collections.deque[tuple[int, tuple[float, float, float],
                                                tuple[float, float, float], bool]] = collections.deque()
        self.feedback_delay = feedback_delay_periods
        self.command_delay = command_delay_periods
        self.deliver_feedback = True
        self.deliver_watchdog = True
        self.deliver_commands = True  # False: the plant gets no joint command (a cut link)
        self.plant_running = True  # False: the plant's process is descheduled
        self.controller_running = True  # False: the controller's process is descheduled
        self.plant_serving = True  # False: the plant's state does not name the controller yet
        self.plant_state: plant_model.PlantState | None = None  # the plant's newest state
        self.link_faults = link_faults
        self._plant_report: tuple[str, int] = ("", 0)  # the plant's fault reason and stamp (ns)

    def send(self, command: Command) -> None:
        self.pending.append(command)

    def step(self) -> controller_core.ControllerState | None:
        self.now_ns += self.period_ns
        now = self.now_ns
        stamp = T0_NS + round(self.scheduler.sim_t * 1e9)
        if self.plant_running:
            state = self.scheduler.update((now - T0_NS) * 1e-9)
            self.plant_state = state
            stamp = T0_NS + round(self.scheduler.sim_t * 1e9)
            measured = state.positions if state.feedback_valid else None
            self._feedback.append(Feedback(stamp, measured))
        if not self.controller_running:
            while len(self._feedback) > self.feedback_delay + 1:
                self._feedback.popleft()  # woken, the controller takes the newest state only
            return None
        feedback = self._feedback.popleft() if len(self._feedback) > self.feedback_delay else None
        verdict = None
        if feedback is not None and feedback.positions is not None:
            report = self.watchdog.on_measured(now, feedback.stamp_ns, feedback.positions)
            if report is not None:
                self.reports.append(report)
        if self._last_state is not None:
            last = self._last_state
            report = self.watchdog.on_commanded(now, last.stamp_ns, last.reference_tool, last.goal_tool)
            self.reports.append(report)
            verdict = controller_core.WatchdogVerdict(int(report.status), report.velocity_scale,
                                                      report.reason)
        self.reports.extend(self.watchdog.stale_reports(now))
        commands, self.pending = self.pending, []
        plant_fault, plant_stamp_ns = self._plant_report if self.link_faults else ("", 0)
        outputs = self.controller.update(now, ControllerInputs(
            commands=commands,
            feedback=feedback if self.deliver_feedback else None,
            watchdog=verdict if self.deliver_watchdog else None,
            plant_fault=plant_fault, plant_fault_stamp_ns=plant_stamp_ns if plant_fault else None,
            plant_serving=self.plant_serving))
        status = self.scheduler.status()
        self._plant_report = (status.reason if status.mode == plant_core.PlantMode.FAULT else "", stamp)
        self.events.extend(outputs.events)
        out = outputs.state
        if out is not None and self.link_faults:
            in_fault = out.mode == controller_core.ControllerMode.FAULT
            fault = (out.reason or "controller in fault") if in_fault else ""
            if fault != self.scheduler.controller_fault:
                self.scheduler.set_controller_fault(fault)
        if out is not None:
            self.states.append(out)
            self._last_state = out
            self._commands.append((out.stamp_ns, out.reference_joints, out.joint_velocities,
                                   outputs.command_joints))
            while len(self._commands) > self.command_delay:
                stamp_ns, positions, velocities, sent = self._commands.popleft()
                if not (sent and self.deliver_commands):
                    continue
                self.scheduler.push((stamp_ns - T0_NS) * 1e-9 + self.period_s, positions, velocities)
        return out

    def run(self, seconds: float) -> controller_core.ControllerState | None:
        out = None
        for _ in range(round(seconds / self.period_s)):
            out = self.step()
        return out

    def run_until_arrived(self, timeout_s: float) -> bool:
        for _ in range(round(timeout_s / self.period_s)):
            out = self.step()
            if out is not None and out.arrived and not self.pending:
                return True
        return False
