"""The IK controller's decisions, ROS-free: one object stepped once per control period.

`ControllerCore.update(now_ns, inputs)` is the controller's servo cycle, after ros2_control's
`update(time, period)` and LinuxCNC's motion module. It takes plain inputs (the commands that
arrived since the last period, the newest joint feedback, the newest watchdog verdict, a plant
fault) and returns plain outputs (the joint command of this period and the controller state). The
node around it only converts messages, keeps the parameters and publishes; tests step it with a
made-up clock in one process.

One period, as named steps (see `update`):
1. read inputs: feedback (direct kinematics once), watchdog verdict, plant fault;
2. accept commands: each new setpoint or trajectory is judged at arrival, in arrival order
   (enabled, fault, empty, size, frame, stamp age); then its points are checked by the intake, at
   most intake_points_per_period per period (feed, times strictly increasing, every pose through
   safety.check_pose), so that a 100 000-waypoint trajectory spreads over periods instead of
   stretching one; meanwhile the current motion goes on. A checked command is handed over to the
   limiter; a refusal holds the machine and names the waypoint (refused_index);
3. fault checks: stale feedback holds; the following error against the reference that was in
   force at the feedback's stamp faults (LinuxCNC: beyond the bound motion stops, the joint is
   named);
4. compose the velocity scale: the watchdog's (with its timeout), the controller's own hysteresis
   monitor (defence in depth), fault and disable;
5. next command: step the limiter (catching up a late period) and check the new pose once
   (safety.check_pose: workspace, beta range, IK, joint travel, margin); a pose that fails is never
   sent: the reference stays on the last good one;
6. status and mode, by priority: fault, disabled, latched halt, refusal, watchdog halt, motion.

Stop means stopped (issue 9): a halt latches (`HaltLatch`): the halt service, a client that was
interrupted (Ctrl-C), and a stale input (joint feedback, or the watchdog silent or reporting stale
input after it has spoken) that interrupts a motion. The move is dropped (the limiter decelerates
at its limits and holds), every command is refused with REFUSED_HALTED and the reason, and only
`resume()` clears it (refused while faulted: faults need `reset_faults()`, which clears both). A
stale input at rest stops nothing and latches nothing; commands are refused while it lasts. The
watchdog's slow-down and halt near the margin band are not latched here (moving away is allowed,
as in MoveIt Servo). When joint feedback comes back after it was stale, the reference takes the
measured pose (as after a fault): the plant stopped on its own command timeout somewhere else than
the controller's decelerated reference, and commanding that reference would move the axes by
themselves when the link returns (measured: 2 mm through a cut network link).

Times: now_ns is the clock of the header stamps (ns); timeouts are measured on it.
Units: m, rad, s.
"""

from __future__ import annotations

import bisect
import enum
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from pkm_controller import errors
from pkm_controller.kinematics import (
    JOINT_NAMES,
    Geometry,
    LastCall,
    SafetyLimits,
    Status,
    Vec3,
    direct_kinematics,
    margins,
)
from pkm_controller.safety import (
    CommandStatus,
    HysteresisMonitor,
    MessageEnum,
    Verdict,
    WatchdogConfig,
    WatchdogStatus,
    check_command_header,
    check_pose,
    combined_margin,
)
from pkm_controller.trajectory import CartesianLimiter, LimiterConfig, LimiterStep, PackedWaypoints

MIN_SCALE = 0.02
"""A velocity scale below this counts as a halt: the watchdog's scale falls linearly to 0 at the
halt threshold, so the margin would approach it only asymptotically."""


class ControllerMode(MessageEnum):
    """What the controller is doing; same values as the MODE_* constants of ControllerState.msg
    (`ControllerMode.label_of(code)` names a received mode)."""

    DISABLED = 0
    HOLD = 1
    SETPOINT = 2
    TRAJECTORY = 3
    HALTED = 4
    FAULT = 5


PLANT_NOT_SERVING = "plant not taking this controller's joint commands yet"
"""The hold's reason while ControllerInputs.plant_serving is False."""

_WATCHDOG_INPUT_PROBLEMS = (WatchdogStatus.STALE_INPUT, WatchdogStatus.INVALID_INPUT)
"""Watchdog verdicts about its inputs (not about the margins): stale inputs that halt."""


class CommandKind(enum.Enum):
    SETPOINT = "setpoint"
    TRAJECTORY = "trajectory"


@dataclass(frozen=True, slots=True)
class CommandPoint:
    """One target of a command: (x m, y m, beta rad), feed (m/s, 0 = default), and for a
    trajectory waypoint its time from the command's stamp (s)."""

    x: float
    y: float
    beta: float
    feed: float
    time_from_start_s: float = 0.0


@dataclass(frozen=True, slots=True)
class Command:
    """A tool setpoint (one point) or trajectory (its waypoints) as it arrived.
    stamp_ns: header stamp (0 = "now", as `ros2 topic pub` sends); frame_id: header frame.
    points: any sequence; the intake reads it a slice at a time (the node passes one that unpacks
    only the slice asked for, conversions.PackedCommandPoints)."""

    kind: CommandKind
    stamp_ns: int
    frame_id: str
    points: Sequence[CommandPoint]


@dataclass(frozen=True, slots=True)
class Feedback:
    """Measured joints (m) stamped stamp_ns; positions None = unusable (lost feedback, NaN)."""

    stamp_ns: int
    positions: Vec3 | None


@dataclass(frozen=True, slots=True)
class WatchdogVerdict:
    """The watchdog's newest verdict on the commanded pose: status (safety.WatchdogStatus value),
    velocity scale in [0, 1], reason."""

    status: int
    velocity_scale: float
    reason: str


@dataclass(frozen=True, slots=True)
class ControllerInputs:
    """What arrived since the last period; None = nothing new."""

    commands: Sequence[Command] = ()
    feedback: Feedback | None = None
    watchdog: WatchdogVerdict | None = None
    plant_fault: str = ""
    plant_fault_stamp_ns: int | None = None
    """The header stamp of the plant state that reported plant_fault (ns, the system clock); a
    report stamped before the last reset_faults is not a new fault. None: unknown, it counts."""
    plant_serving: bool = True
    """The plant's newest state names this controller as the one whose joint commands it executes.
    False holds the machine (PLANT_NOT_SERVING, not latched): a plant that has not yet verified
    the controller's publisher drops its commands, and a move started then made the axes jump to
    the first command it took (a fresh machine's first move: "following error -43.165 mm")."""


@dataclass(frozen=True)
class ControllerConfig:
    """The controller's parameters (plain struct, validated here).

    period_s: control period (s). command_timeout_s: a command stamped longer ago than this is
    refused as stale (s). require_watchdog: halt when no watchdog verdict came within
    watchdog_timeout_s (s). following_error_limit: feedback vs the reference at its stamp, per
    joint, beyond which the controller faults (m). arrival_feedback_tolerance: feedback within
    this of the reference counts as arrived (m). feedback_timeout_s: joint feedback silence that
    holds the machine (s). start_enabled: motion enabled at start. max_catch_up_s: a late period
    catches up at most this much limiter time (s); beyond, the reference slows down in real time
    instead of jumping. history_s: how long references are kept for the time-aligned following
    error (s). lookahead_s: horizon of the look-ahead pose of the own monitor (s, at the
    reference's speed; at least 1 mm). max_trajectory_points: a trajectory with more waypoints
    is refused (REFUSED_TOO_LARGE). intake_points_per_period: the most command points checked in
    one period (each costs about 15 us here: check_pose and unpacking), so a trajectory of N
    waypoints is accepted after ceil(N / this) periods.
    """

    period_s: float = 0.002
    # The protective limits' defaults are the machine file's (kinematics.SafetyLimits).
    command_timeout_s: float = SafetyLimits.command_timeout_s
    require_watchdog: bool = SafetyLimits.require_watchdog
    watchdog_timeout_s: float = SafetyLimits.watchdog_timeout_s
    following_error_limit: float = SafetyLimits.following_error_limit
    arrival_feedback_tolerance: float = 5e-5
    feedback_timeout_s: float = SafetyLimits.feedback_timeout_s
    start_enabled: bool = True
    max_catch_up_s: float = 0.01
    history_s: float = 2.0
    lookahead_s: float = 0.02
    max_trajectory_points: int = 100_000
    intake_points_per_period: int = 50
    limiter: LimiterConfig = field(default_factory=LimiterConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)

    def __post_init__(self) -> None:
        positive = {"period_s": self.period_s, "command_timeout_s": self.command_timeout_s,
                    "watchdog_timeout_s": self.watchdog_timeout_s,
                    "following_error_limit": self.following_error_limit,
                    "arrival_feedback_tolerance": self.arrival_feedback_tolerance,
                    "feedback_timeout_s": self.feedback_timeout_s, "max_catch_up_s": self.max_catch_up_s,
                    "history_s": self.history_s, "lookahead_s": self.lookahead_s}
        for name, value in positive.items():
            if not (math.isfinite(value) and value > 0.0):
                raise errors.ConfigError(f"controller {name} = {value!r}: must be a finite number > 0")
        for name, count in (("max_trajectory_points", self.max_trajectory_points),
                            ("intake_points_per_period", self.intake_points_per_period)):
            if not (isinstance(count, int) and count >= 1):
                raise errors.ConfigError(f"controller {name} = {count!r}: must be an integer >= 1")
        if abs(self.limiter.period_s - self.period_s) > 1e-12:
            raise errors.ConfigError(f"limiter period {self.limiter.period_s} s differs from the "
                                     f"control period {self.period_s} s")


@dataclass(frozen=True, slots=True)
class ControllerState:
    """The controller's state of one period (what ControllerState.msg carries).

    reference_joints (m), joint_velocities (m/s): the command of this period; feedback_joints (m);
    error_joints: reference at the feedback's stamp minus feedback (m); reference_tool,
    feedback_tool, error_tool, goal_tool: (x m, y m, beta rad); mode, status, reason; the stamp of
    the last command handled (ns) and whether the machine has arrived; refused_index: the
    refused waypoint of a trajectory (-1: none, or the refusal is not about one waypoint).
    """

    stamp_ns: int
    reference_joints: Vec3
    joint_velocities: Vec3
    feedback_joints: Vec3
    error_joints: Vec3
    reference_tool: Vec3
    feedback_tool: Vec3
    error_tool: Vec3
    goal_tool: Vec3
    mode: ControllerMode
    status: CommandStatus
    reason: str
    last_command_stamp_ns: int
    arrived: bool
    refused_index: int = -1


@dataclass(frozen=True, slots=True)
class Event:
    """Something a person should read in the log: severity "info", "warning" or "error"."""

    severity: str
    text: str


@dataclass(frozen=True, slots=True)
class ControllerOutputs:
    """state: None until the first usable feedback (nothing is commanded before it).
    events: refusals, faults and halts of this period, for the log and the diagnostics.
    command_joints: whether this period's joint command goes to the plant: not while the joint
    feedback is stale. The plant then stops on its own command timeout and holds; when feedback
    comes back the reference takes the measured pose first, so the first command the plant gets
    is where it stands (before: it got the controller's held reference, which it had never
    reached, and moved 2 mm, then 58 um, by itself when a cut link returned)."""

    state: ControllerState | None
    events: tuple[Event, ...] = ()
    command_joints: bool = True


HALT_BY_SERVICE = "halt requested (halt service)"
"""Reason of a halt through the controller's halt service (`./pkm halt`, `ros2 service call`)."""
HALT_BY_CLIENT_INTERRUPT = "interrupted by the client (Ctrl-C)"
"""Reason of a halt through the interrupt service: a client (`./pkm move`, `./pkm run`) got
SIGINT or SIGTERM while the motion it started was running."""


@dataclass(slots=True)
class HaltLatch:
    """A halt that holds until it is cleared (resume or reset_faults), never by itself.

    reason: why the machine was halted ("" = not latched); the first cause is kept, since it is
    the one that stopped the machine. since_ns: when it latched (ns, the core's clock)."""

    reason: str = ""
    since_ns: int = 0

    @property
    def latched(self) -> bool:
        return bool(self.reason)

    def latch(self, reason: str, now_ns: int) -> bool:
        """Latch with reason unless already latched; True when this call latched it."""
        if self.reason:
            return False
        self.reason, self.since_ns = reason or "halted", now_ns
        return True

    def clear(self) -> None:
        self.reason, self.since_ns = "", 0

    def refusal(self) -> str:
        """The reason a command gets (and the state shows) while latched."""
        return f"halted: {self.reason}; commands are refused until resume"


_NAN3: Vec3 = (math.nan, math.nan, math.nan)
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(slots=True)
class _Intake:
    """A command judged at arrival whose points are being checked, a slice per period.
    arrival_ns: the period it arrived in; checked: points checked so far; path: the checked
    waypoints of a trajectory (columns, see trajectory.PackedWaypoints); last_time_s: the time of
    the last checked waypoint (s)."""

    command: Command
    arrival_ns: int
    checked: int = 0
    path: PackedWaypoints = field(default_factory=PackedWaypoints)
    last_time_s: float = -math.inf


def _check_pose(geometry: Geometry, watchdog: WatchdogConfig, x: float, y: float, beta: float) -> Verdict:
    """check_pose with the pose last (for LastCall)."""
    return check_pose(geometry, x, y, beta, watchdog)


class ControllerCore:
    """The IK controller (see the module docstring). Not thread-safe: one caller at a time."""

    def __init__(self, config: ControllerConfig, geometry: Geometry, *, base_frame: str) -> None:
        self.config = config
        self.geometry = geometry
        self.base_frame = base_frame
        self.monitor = HysteresisMonitor(config.watchdog)
        self.limiter: CartesianLimiter | None = None  # built on the first feedback: no jump at start
        self.enabled = bool(config.start_enabled)
        self.fault_reason = ""
        self._reset_at_ns: int | None = None  # the time of the last reset_faults (ns)
        self.command_status = CommandStatus.OK
        self.command_reason = ""
        self.last_command_stamp_ns = 0
        self.refused_index = -1  # the refused waypoint of the last command (-1: none)
        self._intake: _Intake | None = None  # the command whose points are being checked
        self.motion_mode = ControllerMode.HOLD
        self.halt_reason = ""  # why the scale is 0 this period ("" = not halted)
        self.latch = HaltLatch()
        self.stale_reason = ""  # a stale input of the last period ("" = inputs fresh)
        self._watchdog_armed = False  # a usable verdict came: its silence from now on is stale
        self._now_ns = 0  # the last period's time, for requests between periods
        self._pending_events: list[Event] = []  # events of requests, logged with the next period
        self.refusals = 0
        self.commands_received = 0  # setpoints and trajectories handed to update (none is lost)
        self.watchdog_scale = 1.0
        self.feedback_joints: Vec3 | None = None
        self.feedback_pose: Vec3 | None = None
        self.feedback_stamp_ns = 0
        self.feedback_t_ns: int | None = None
        self._feedback_was_stale = False  # the last period's feedback was stale
        self.watchdog_verdict: WatchdogVerdict | None = None
        self.plant_serving = True
        self.watchdog_t_ns: int | None = None
        self.reference: Vec3 | None = None
        self.reference_joints: Vec3 | None = None
        self.reference_velocity: Vec3 = _ZERO3
        self.joint_velocity: Vec3 = _ZERO3
        self.reference_margin = math.nan  # combined margin of the reference (from its check)
        self.goal: Vec3 | None = None
        self.arrived = False
        self._step_clock_ns = 0
        self._history_stamps: list[int] = []
        self._history: list[tuple[Vec3, Vec3]] = []  # (reference joints m, reference tool)
        self._history_max = max(16, round(config.history_s / config.period_s))
        self._events: list[Event] = []
        # What each period evaluates again at rest (the same feedback, look-ahead pose and step).
        self._feedback_fk = LastCall(functools.partial(direct_kinematics, geometry))
        self._lookahead_margins = LastCall(functools.partial(margins, geometry))
        self._step_check = LastCall(functools.partial(_check_pose, geometry, config.watchdog))

    # --- requests (services) ---------------------------------------------------------------

    def set_enabled(self, enable: bool) -> str:
        """Enable or disable motion; disabling decelerates to rest and holds. Returns a message."""
        self.enabled = bool(enable)
        if not self.enabled and self.limiter is not None:
            self.limiter.hold()
        return "enabled" if self.enabled else "disabled: holding"

    def halt(self, reason: str = HALT_BY_SERVICE) -> str:
        """Stop the current motion (decelerate to rest at the limits, hold) and latch: commands
        are refused until resume(). Returns a message."""
        if not self._latch(reason, self._now_ns):
            return f"already halted: {self.latch.reason}; call resume to go on"
        return f"halted: {reason}: decelerating to rest; commands are refused until resume"

    def resume(self) -> tuple[bool, str]:
        """Clear a latched halt: commands are accepted again (the halted move is not continued).
        (False, why) while faulted (reset_faults clears faults) or while the input that halted
        the machine is still stale."""
        if self.fault_reason:
            return False, f"faulted: {self.fault_reason} (call reset_faults)"
        if not self.latch.latched:
            return True, "not halted: nothing to resume"
        if self.stale_reason:
            return False, f"cannot resume: {self.stale_reason}"
        reason = self.latch.reason
        self._clear_latch()
        self._pending_events.append(Event("info", f"resumed after the halt ({reason})"))
        return True, f"resumed after the halt ({reason}): commands are accepted; holding"

    def reset_faults(self, now_ns: int | None = None) -> tuple[bool, str]:
        """Clear a fault and a latched halt and hold at the measured pose; (False, why) without
        valid feedback. now_ns: the time of the reset (ns, the clock of the plant's stamps); a
        plant fault reported before it does not fault the controller again (None: the last
        period's time)."""
        if self.limiter is None or self.feedback_pose is None:
            return False, "no valid feedback: cannot reset"
        self._reset_at_ns = self._now_ns if now_ns is None else now_ns
        self.fault_reason = ""
        self._clear_latch()
        self.monitor.reset()
        self._hold_at(self.feedback_pose)
        return True, "faults cleared; holding at the measured pose"

    def _latch(self, reason: str, now_ns: int) -> bool:
        """Latch a halt, drop the move (the limiter brakes at its limits and holds)."""
        if not self.latch.latch(reason, now_ns):
            return False
        if self._intake is not None:  # a trajectory still being checked must not start after it
            pending, self._intake = self._intake.command, None
            self._refuse(pending, CommandStatus.REFUSED_HALTED, f"halted: {reason}")
        if self.limiter is not None:
            self.limiter.hold()
        self.goal = self.reference
        self.motion_mode = ControllerMode.HOLD
        self._pending_events.append(Event("warning", f"halted (latched until resume): {reason}"))
        return True

    def _clear_latch(self) -> None:
        self.latch.clear()
        if self.command_status == CommandStatus.REFUSED_HALTED:
            # The refusals of the halt end with it; other refusals keep their status.
            self.command_status, self.command_reason = CommandStatus.OK, ""

    # --- the control period ----------------------------------------------------------------

    def update(self, now_ns: int, inputs: ControllerInputs) -> ControllerOutputs:
        """One control period at time now_ns (ns on the stamps' clock)."""
        self._events, self._pending_events = self._pending_events, []
        self._now_ns = now_ns
        self._read_inputs(now_ns, inputs)
        self.commands_received += len(inputs.commands)
        if self.limiter is None and not self._start(now_ns):
            for command in inputs.commands:
                self._events.append(Event("warning", f"{command.kind.value} ignored: no joint feedback yet"))
            return ControllerOutputs(None, tuple(self._events))
        self.stale_reason = self._stale_input(now_ns)
        for command in inputs.commands:
            self._accept_command(now_ns, command)
        self._continue_intake(now_ns)
        feedback_stale = self._check_faults(now_ns)
        if self.stale_reason and not self._at_rest():
            self._latch(self.stale_reason, now_ns)  # a stale input interrupted a motion
        self._events.extend(self._pending_events)
        self._pending_events = []
        scale = self._compose_scale(now_ns, feedback_stale)
        self._next_command(now_ns, scale, feedback_stale)
        return ControllerOutputs(self._state(now_ns), tuple(self._events), command_joints=not feedback_stale)

    # 1. inputs ------------------------------------------------------------------------------

    def _read_inputs(self, now_ns: int, inputs: ControllerInputs) -> None:
        feedback = inputs.feedback
        if feedback is not None and feedback.positions is not None:
            fk = self._feedback_fk(*feedback.positions)
            self.feedback_joints = feedback.positions
            self.feedback_pose = fk.pose if fk.status == Status.OK else None
            self.feedback_stamp_ns = feedback.stamp_ns
            self.feedback_t_ns = now_ns
        if inputs.watchdog is not None:
            self.watchdog_verdict = inputs.watchdog
            self.watchdog_t_ns = now_ns
            scale = inputs.watchdog.velocity_scale
            self.watchdog_scale = scale if math.isfinite(scale) else 0.0
            if inputs.watchdog.status not in _WATCHDOG_INPUT_PROBLEMS:
                self._watchdog_armed = True
        self.plant_serving = inputs.plant_serving
        reported_anew = not self._from_before_reset(inputs.plant_fault_stamp_ns)
        if inputs.plant_fault and not self.fault_reason and reported_anew:
            self._fault(f"plant fault: {inputs.plant_fault}")

    def _from_before_reset(self, stamp_ns: int | None) -> bool:
        """A plant report stamped before the last reset_faults: its fault is the one the reset
        cleared. On a loaded host such a report was taken after the reset (the plant reset first,
        then the controller, while the plant's last state in fault still waited in the reader's
        queue), and the next move faulted with "plant fault: ... following error" at once."""
        return stamp_ns is not None and self._reset_at_ns is not None and stamp_ns < self._reset_at_ns

    def _start(self, now_ns: int) -> bool:
        """Build the limiter at the first valid feedback, so that the start has no jump."""
        if self.feedback_joints is None or self.feedback_pose is None:
            return False
        self.limiter = CartesianLimiter(self.config.limiter, self.geometry, self.feedback_pose)
        self.reference = self.feedback_pose
        self.reference_joints = self.feedback_joints
        self.goal = self.feedback_pose
        self._step_clock_ns = now_ns
        self._measure_reference_margin()
        return True

    def _stale_input(self, now_ns: int) -> str:
        """Why an input is stale now ("" when none is): joint feedback silent beyond
        feedback_timeout_s; once the watchdog has given a usable verdict, its silence beyond
        watchdog_timeout_s or a verdict of stale or invalid input (before that, at start, it only
        holds the scale at 0)."""
        age = self.feedback_age_s(now_ns)
        if age > self.config.feedback_timeout_s:
            limit = self.config.feedback_timeout_s
            return f"joint_states stale: no feedback for {age:.3f} s (limit {limit:g} s)"
        if not (self.config.require_watchdog and self._watchdog_armed):
            return ""
        assert self.watchdog_t_ns is not None and self.watchdog_verdict is not None
        silent = (now_ns - self.watchdog_t_ns) * 1e-9
        if silent > self.config.watchdog_timeout_s:
            return f"watchdog silent for {silent:.3f} s (limit {self.config.watchdog_timeout_s:g} s)"
        if self.watchdog_verdict.status in _WATCHDOG_INPUT_PROBLEMS:
            return f"watchdog: {self.watchdog_verdict.reason}"
        return ""

    def _at_rest(self) -> bool:
        """True when the reference is at rest with no move left (no goal, or at the goal)."""
        assert self.limiter is not None
        if self.limiter.velocity != _ZERO3:
            return False
        goal = self.limiter.goal
        return goal is None or math.dist(goal, self.limiter.pose) <= self.config.limiter.arrival_tolerance

    def _measure_reference_margin(self) -> None:
        """Combined margin of the reference where no step check gave it (start, reset)."""
        assert self.reference is not None
        m = margins(self.geometry, *self.reference)
        self.reference_margin = (combined_margin(m, self.geometry.thresholds)[0] if m is not None
                                 else -math.inf)

    # 2. commands ----------------------------------------------------------------------------

    def _accept_command(self, now_ns: int, command: Command) -> None:
        """Judge a command at its arrival (what does not need its points: enabled, fault, size,
        frame, stamp age) and start its intake; it replaces a command still in intake, as a new
        command replaces the current motion. O(1): the points are read by _continue_intake."""
        assert self.limiter is not None
        self._intake = None
        if not self.enabled:
            self._refuse(command, CommandStatus.REFUSED_DISABLED, "motion is disabled (call enable)")
            return
        if self.fault_reason:
            self._refuse(command, CommandStatus.FAULT, f"faulted: {self.fault_reason} (call reset_faults)")
            return
        if self.latch.latched:
            self._refuse(command, CommandStatus.REFUSED_HALTED, self.latch.refusal())
            return
        if self.stale_reason:
            self._refuse(command, CommandStatus.REFUSED_HALTED,
                         f"halted: {self.stale_reason}; commands are refused while it lasts")
            return
        count = len(command.points)
        if count == 0:
            self._refuse(command, CommandStatus.REFUSED_EMPTY, f"{command.kind.value} has no waypoints")
            return
        limit = self.config.max_trajectory_points
        if count > limit:
            self._refuse(command, CommandStatus.REFUSED_TOO_LARGE,
                         f"{command.kind.value} of {count} waypoints: more than max_trajectory_points "
                         f"= {limit}; send it in pieces")
            return
        # The stamp is judged now, at arrival: checking the points may take many periods.
        age = None if command.stamp_ns == 0 else (now_ns - command.stamp_ns) * 1e-9
        header = check_command_header(frame_id=command.frame_id, expected_frame=self.base_frame,
                                      stamp_age_s=age, max_age_s=self.config.command_timeout_s)
        if header.status != CommandStatus.OK:
            self._refuse(command, header.status, header.reason)
            return
        self._intake = _Intake(command, now_ns)

    def _continue_intake(self, now_ns: int) -> None:
        """Check at most intake_points_per_period points of the command in intake (feed, times,
        pose); hand it over to the limiter once all are checked."""
        intake = self._intake
        if intake is None:
            return
        command = intake.command
        if self.fault_reason:  # faulted while in intake
            self._intake = None
            self._refuse(command, CommandStatus.FAULT, f"faulted: {self.fault_reason} (call reset_faults)")
            return
        if not self.enabled:  # disabled while in intake
            self._intake = None
            self._refuse(command, CommandStatus.REFUSED_DISABLED, "motion is disabled (call enable)")
            return
        trajectory = command.kind is CommandKind.TRAJECTORY
        start = intake.checked
        stop = min(len(command.points), start + self.config.intake_points_per_period)
        for index, point in enumerate(command.points[start:stop], start):
            problem = self._point_problem(intake, point, trajectory)
            if problem is not None:
                self._intake = None
                status, reason = problem
                if trajectory:
                    self._refuse(command, status, f"waypoint {index}: {reason}", index)
                else:
                    self._refuse(command, status, reason)
                return
            if trajectory:
                intake.path.append(point.time_from_start_s, point.x, point.y, point.beta, point.feed)
                intake.last_time_s = point.time_from_start_s
        intake.checked = stop
        if stop == len(command.points):
            self._intake = None
            self._hand_over(now_ns, intake)

    def _point_problem(self, intake: _Intake, point: CommandPoint,
                       trajectory: bool) -> tuple[CommandStatus, str] | None:
        """(status, reason) of a point the machine cannot take, None when it can."""
        # The feed is an input too: refused here, so that no bad value reaches the limiter.
        if not (math.isfinite(point.feed) and point.feed >= 0.0):
            return (CommandStatus.REFUSED_NON_FINITE,
                    f"feed_rate = {point.feed!r} m/s: must be finite and >= 0")
        if trajectory:
            t = point.time_from_start_s
            if not math.isfinite(t):
                return CommandStatus.REFUSED_NON_FINITE, f"time_from_start = {t!r} s is not finite"
            if t < 0.0:
                return CommandStatus.REFUSED_TIMING, f"time_from_start = {t:.9g} s is negative"
            if t <= intake.last_time_s:
                return (CommandStatus.REFUSED_TIMING,
                        f"time_from_start = {t:.9g} s is not after the previous waypoint's "
                        f"{intake.last_time_s:.9g} s: times must increase strictly")
        verdict = check_pose(self.geometry, point.x, point.y, point.beta, self.config.watchdog)
        if verdict.status != CommandStatus.OK:
            return verdict.status, verdict.reason
        return None

    def _hand_over(self, now_ns: int, intake: _Intake) -> None:
        """A command whose every point passed becomes the current motion, within this period:
        the path goes to the limiter as it is, without another pass over it."""
        assert self.limiter is not None
        command = intake.command
        last = command.points[-1]
        if command.kind is CommandKind.TRAJECTORY:
            # Waypoint times count from the trajectory's arrival, not from the end of its intake.
            started_s_ago = (now_ns - intake.arrival_ns) * 1e-9
            # A trajectory that starts at the last waypoint of the one being executed continues
            # it (a program streamed in pieces: no stop between them); any other replaces it.
            continued = self.motion_mode == ControllerMode.TRAJECTORY and \
                self.limiter.continue_path(intake.path, started_s_ago=started_s_ago)
            if not continued:
                self.limiter.set_path(intake.path, checked=True, started_s_ago=started_s_ago)
            self.motion_mode = ControllerMode.TRAJECTORY
        else:
            self.limiter.set_goal(last.x, last.y, last.beta, feed=last.feed)
            self.motion_mode = ControllerMode.SETPOINT
        self.goal = (last.x, last.y, last.beta)
        self.command_status, self.command_reason = CommandStatus.OK, ""
        self.refused_index = -1
        self.last_command_stamp_ns = command.stamp_ns

    def intake_progress(self) -> tuple[int, int] | None:
        """(points checked, points) of the command in intake, None when there is none."""
        intake = self._intake
        return None if intake is None else (intake.checked, len(intake.command.points))

    def _refuse(self, command: Command, status: CommandStatus, reason: str, index: int = -1) -> None:
        self.command_status, self.command_reason = status, reason
        self.refused_index = index
        self.last_command_stamp_ns = command.stamp_ns
        self.refusals += 1
        if self.limiter is not None:
            self.limiter.hold()  # a refusal stops the current move: the machine holds
            self.goal = self.reference
        self._events.append(Event("warning", f"command refused: {reason}"))

    # 3. faults ------------------------------------------------------------------------------

    def _check_faults(self, now_ns: int) -> bool:
        """Following error against the reference in force at the feedback's stamp (DDS delivery
        on a loaded host lags by milliseconds, which is not the axis's error); returns whether
        the feedback is stale."""
        age_s = math.inf if self.feedback_t_ns is None else (now_ns - self.feedback_t_ns) * 1e-9
        feedback_stale = age_s > self.config.feedback_timeout_s
        came_back = self._feedback_was_stale and not feedback_stale
        self._feedback_was_stale = feedback_stale
        if came_back and self.feedback_pose is not None and not self.fault_reason:
            # Hold where the axes are, not where the reference went on without feedback. The
            # references of before are no measure of this plant's error: forget them (samples
            # measured before now find none and are not checked).
            self._hold_at(self.feedback_pose)
            self._history.clear()
            self._history_stamps.clear()
            self._events.append(Event("info", "joint feedback back: holding at the measured pose"))
            return feedback_stale
        if self.fault_reason or feedback_stale or self.feedback_joints is None:
            return feedback_stale
        aligned = self._reference_at(self.feedback_stamp_ns)
        if aligned is None:
            return feedback_stale
        limit = self.config.following_error_limit
        for name, ref, meas in zip(JOINT_NAMES, aligned[0], self.feedback_joints, strict=True):
            if abs(ref - meas) > limit:
                self._fault(f"following error on {name}: {abs(ref - meas):.4g} m > {limit:g} m")
                break
        return feedback_stale

    def _fault(self, reason: str) -> None:
        self.fault_reason = reason
        if self.limiter is not None and self.feedback_pose is not None:
            # As LinuxCNC on a following error: motion stops and the command takes the measured
            # position, so the axes hold where they are and the plant's fault can be reset.
            self._hold_at(self.feedback_pose)
        elif self.limiter is not None:
            self.limiter.hold()
        self._events.append(Event("error", reason))

    def _hold_at(self, pose: Vec3) -> None:
        assert self.limiter is not None
        self.limiter.reset(pose)
        self.reference = pose
        self.reference_joints = self.limiter.joints
        self.reference_velocity = _ZERO3
        self.joint_velocity = _ZERO3
        self.goal = pose
        self.motion_mode = ControllerMode.HOLD
        self._measure_reference_margin()

    # 4. scale -------------------------------------------------------------------------------

    def _watchdog_scale(self, now_ns: int) -> tuple[float, str]:
        """The velocity scale the watchdog allows, and why it is below 1 ("" when it is 1)."""
        if not self.config.require_watchdog:
            return 1.0, ""
        verdict = self.watchdog_verdict
        if verdict is None or self.watchdog_t_ns is None or \
                (now_ns - self.watchdog_t_ns) * 1e-9 > self.config.watchdog_timeout_s:
            return 0.0, "watchdog silent"
        if verdict.status in (WatchdogStatus.STALE_INPUT, WatchdogStatus.INVALID_INPUT, WatchdogStatus.HALT):
            return 0.0, f"watchdog: {verdict.reason}"
        scale = max(0.0, min(1.0, self.watchdog_scale))
        if scale < MIN_SCALE:
            return 0.0, f"watchdog: {verdict.reason} (scale {scale:.3f})"
        return scale, ""

    def _own_scale(self) -> tuple[float, str]:
        """The controller's own hysteresis decision on its reference and a look-ahead pose."""
        assert self.limiter is not None and self.reference is not None
        speed = math.sqrt(sum(v * v for v in self.reference_velocity))
        ahead = self.limiter.lookahead(max(speed * self.config.lookahead_s, 1e-3))
        m_next = self._lookahead_margins(*ahead)
        thresholds = self.geometry.thresholds
        next_margin = combined_margin(m_next, thresholds)[0] if m_next is not None else math.nan
        decision = self.monitor.update(self.reference_margin, next_margin)
        own = decision.velocity_scale if decision.velocity_scale >= MIN_SCALE else 0.0
        return own, (f"controller monitor: {decision.reason}" if own <= 0.0 else "")

    def _compose_scale(self, now_ns: int, feedback_stale: bool) -> float:
        scale, why = self._watchdog_scale(now_ns)
        if not self.plant_serving:
            scale, why = 0.0, PLANT_NOT_SERVING
        if feedback_stale:
            scale, why = 0.0, "joint_states stale"
        own, own_why = self._own_scale()
        if own < scale:
            scale = own
            if own <= 0.0:
                why = own_why
        if self.fault_reason or not self.enabled:
            scale = 0.0
        self.halt_reason = why if scale <= 0.0 else ""
        return scale

    # 5. next command ------------------------------------------------------------------------

    def _next_command(self, now_ns: int, scale: float, feedback_stale: bool) -> None:
        """Step the limiter, catching up when this period came late, so that the reference keeps
        real time and the velocity feed-forward the plant extrapolates with stays true."""
        assert self.limiter is not None
        period_ns = self.config.period_s * 1e9
        due = int((now_ns - self._step_clock_ns) / period_ns + 0.5)
        max_steps = max(1, round(self.config.max_catch_up_s / self.config.period_s))
        steps = max(1, min(max_steps, due))
        if due > max_steps:
            self._step_clock_ns = now_ns
        else:
            self._step_clock_ns += round(steps * period_ns)
        step: LimiterStep | None = None
        for _ in range(steps):
            step = self.limiter.step(scale)
            if not self._accept_step(step):
                break
        assert step is not None and self.reference_joints is not None and self.feedback_joints is not None
        tolerance = self.config.arrival_feedback_tolerance
        self.arrived = bool(step.arrived) and not feedback_stale and all(
            abs(r - m) <= tolerance for r, m in zip(self.reference_joints, self.feedback_joints, strict=True))
        self._remember(now_ns)

    def _accept_step(self, step: LimiterStep) -> bool:
        """Check the limiter's next pose once (workspace, beta range, IK, joint travel, margin);
        take it as the reference, or stop on the last good one."""
        assert self.limiter is not None and self.reference is not None
        pose = step.pose
        verdict = self._step_check(pose[0], pose[1], pose[2])
        if verdict.status != CommandStatus.OK or verdict.joints is None:
            # The last line of defence: never send a pose that fails the checks; stop on the last
            # good one (an abrupt stop, but inside every limit).
            self.limiter.reset(self.reference)
            self.reference_velocity = _ZERO3
            self.joint_velocity = _ZERO3
            if not self.halt_reason:
                self.halt_reason = f"next pose refused: {verdict.reason}"
            return False
        self.reference = pose
        self.reference_joints = verdict.joints
        self.reference_velocity = step.velocity
        self.joint_velocity = step.joint_velocities
        self.reference_margin = verdict.margin if verdict.margin is not None else math.nan
        return True

    def _remember(self, now_ns: int) -> None:
        assert self.reference_joints is not None and self.reference is not None
        self._history_stamps.append(now_ns)
        self._history.append((self.reference_joints, self.reference))
        if len(self._history) > self._history_max:
            half = self._history_max // 2
            del self._history[:half]
            del self._history_stamps[:half]

    def _reference_at(self, t_ns: int) -> tuple[Vec3, Vec3] | None:
        """(joints m, tool pose) of the reference commanded at or just before t_ns, or None."""
        index = bisect.bisect_right(self._history_stamps, t_ns) - 1
        return self._history[index] if index >= 0 else None

    # 6. status ------------------------------------------------------------------------------

    def status_and_mode(self) -> tuple[ControllerMode, CommandStatus, str]:
        """(mode, status, reason) by priority: fault, disabled, latched halt, refusal, watchdog
        halt, motion."""
        if self.fault_reason:
            return ControllerMode.FAULT, CommandStatus.FAULT, self.fault_reason
        if not self.enabled:
            return ControllerMode.DISABLED, self.command_status, self.command_reason or "disabled"
        if self.latch.latched:
            return ControllerMode.HALTED, CommandStatus.REFUSED_HALTED, self.latch.refusal()
        # A refusal keeps its status until the next command (the client matches it by stamp);
        # a watchdog halt then shows in the mode.
        if self.command_status != CommandStatus.OK:
            mode = ControllerMode.HALTED if self.halt_reason else ControllerMode.HOLD
            return mode, self.command_status, self.command_reason
        if self.halt_reason:
            return ControllerMode.HALTED, CommandStatus.HALTED_BY_WATCHDOG, self.halt_reason
        mode = ControllerMode.HOLD if self.arrived else self.motion_mode
        return mode, self.command_status, self.command_reason

    def _state(self, now_ns: int) -> ControllerState:
        assert self.reference is not None and self.reference_joints is not None
        assert self.feedback_joints is not None
        # Errors against the reference in force when the feedback was measured (its stamp), as
        # ros2_control's state compares reference and feedback of one update.
        aligned = self._reference_at(self.feedback_stamp_ns)
        ref_joints, ref_tool = aligned if aligned is not None else (self.reference_joints, self.reference)
        fb_joints = self.feedback_joints
        fb_tool = self.feedback_pose or _NAN3
        mode, status, reason = self.status_and_mode()
        return ControllerState(
            stamp_ns=now_ns,
            reference_joints=self.reference_joints,
            joint_velocities=self.joint_velocity,
            feedback_joints=fb_joints,
            error_joints=(ref_joints[0] - fb_joints[0], ref_joints[1] - fb_joints[1],
                          ref_joints[2] - fb_joints[2]),
            reference_tool=self.reference,
            feedback_tool=fb_tool,
            error_tool=(ref_tool[0] - fb_tool[0], ref_tool[1] - fb_tool[1], ref_tool[2] - fb_tool[2]),
            goal_tool=self.goal or self.reference,
            mode=mode, status=status, reason=reason,
            last_command_stamp_ns=self.last_command_stamp_ns,
            arrived=self.arrived,
            refused_index=self.refused_index,
        )

    def feedback_age_s(self, now_ns: int) -> float:
        """Seconds since the last usable feedback (inf: never)."""
        return math.inf if self.feedback_t_ns is None else (now_ns - self.feedback_t_ns) * 1e-9
