"""Safety logic of the machine, ROS-free: setpoint validation, combined margin, hysteresis.

This is the logic the IK controller and the singularity watchdog call (defence in depth: both
check). Everything here is a pure function of its inputs or a tiny state machine, so that it is
unit-tested without ROS.

- `combined_margin` folds the spec's margins (lambda_1, lambda_2 against [lambda_min, lambda_max],
  m_a and m_b against leg3_min) into one dimensionless number: 1 at the isotropic point S, 0 on the
  edge of the prescribed region, negative outside.
- `check_pose` / `check_setpoint` return a `Verdict` (status + specific reason), never raise on
  a pose.
- `HysteresisMonitor` is the MoveIt-Servo-like three-threshold state machine on that margin.
- `StaleInputMonitor` is the heartbeat check (MoveIt Servo's incoming command timeout).

Failure is data: refusals come back as a status and a reason; only an invalid configuration
raises (errors.ConfigError).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pkm_controller import errors
from pkm_controller.kinematics import (
    EDGE_TOLERANCE,
    JOINT_NAMES,
    Geometry,
    Margins,
    SafetyLimits,
    Status,
    Thresholds,
    Vec3,
    inverse_kinematics,
)


class MessageEnum(enum.IntEnum):
    """Base of the enums that mirror the integer constants of a .msg file (STATUS_*, MODE_*):
    each member's name is the constant's name without its prefix, and that name is the label the
    CLI, the bag summary and the logs show (as MoveIt Servo's datatypes.hpp keeps its code -> text
    map beside the enum). A test checks every member against its .msg constant."""

    @classmethod
    def label_of(cls, code: int) -> str:
        """The label of a code as a message carries it ("REFUSED_STALE" for 3), or the number
        itself ("11") for a code this enum does not have (a newer sender, a garbled message)."""
        try:
            return cls(code).name
        except ValueError:
            return str(code)


class WatchdogStatus(MessageEnum):
    """Watchdog status; same values as the STATUS_* constants of SingularityMargins.msg, which
    are those of MoveIt Servo's StatusCode in Jazzy (moveit_servo/utils/datatypes.hpp) where they
    exist: DECELERATE_LEAVING is Servo's DECELERATE_FOR_LEAVING_SINGULARITY (3), JOINT_BOUND its
    JOINT_BOUND (6); STALE_INPUT (8) is pkm's own, past Servo's POSE_ACHIEVED (7)."""

    INVALID_INPUT = -1
    OK = 0
    DECELERATE_APPROACHING = 1
    HALT = 2
    DECELERATE_LEAVING = 3
    JOINT_BOUND = 6
    STALE_INPUT = 8


class CommandStatus(MessageEnum):
    """Status of a command; same names and values as the STATUS_* constants of
    ControllerState.msg."""

    OK = 0
    REFUSED_NON_FINITE = 1
    REFUSED_FRAME = 2
    REFUSED_STALE = 3
    REFUSED_OUTSIDE_WORKSPACE = 4
    REFUSED_UNREACHABLE = 5
    REFUSED_JOINT_LIMIT = 6
    REFUSED_SINGULARITY = 7
    REFUSED_DISABLED = 8
    HALTED_BY_WATCHDOG = 9
    FAULT = 10
    REFUSED_HALTED = 11
    REFUSED_EMPTY = 12
    REFUSED_TIMING = 13
    REFUSED_TOO_LARGE = 14

    @classmethod
    def is_refusal(cls, code: int) -> bool:
        """True for the REFUSED_* codes (1 to 8, 11 to 14): the command was not accepted; False
        for OK, HALTED_BY_WATCHDOG, FAULT and any code this enum does not have."""
        return cls.label_of(code).startswith("REFUSED_")


@dataclass(frozen=True)
class WatchdogConfig:
    """Thresholds of the watchdog, all on the combined normalised margin (dimensionless).

    decelerate_threshold: below it, motion that approaches the edge is slowed down.
    halt_threshold: at or below it, motion that approaches the edge halts (latched).
    leaving_multiplier: motion away from the edge keeps a reduced speed until the margin is above
        decelerate_threshold * leaving_multiplier (hysteresis, like MoveIt Servo's
        leaving_singularity_threshold_multiplier).
    stale_timeout_s: seconds without a heartbeat after which an input is stale.
    leaving_min_scale: velocity scale allowed when leaving at (or below) the halt threshold; it
        rises linearly to 1 at the relaxed threshold. It must be > 0, else a halted machine could
        never move away again.
    """

    decelerate_threshold: float = 0.15
    halt_threshold: float = 0.03
    leaving_multiplier: float = 1.5
    stale_timeout_s: float = SafetyLimits.watchdog_stale_timeout_s  # the machine file's default
    leaving_min_scale: float = 0.1

    def __post_init__(self) -> None:
        values = (self.decelerate_threshold, self.halt_threshold, self.leaving_multiplier,
                  self.stale_timeout_s, self.leaving_min_scale)
        if not all(math.isfinite(v) for v in values):
            raise errors.ConfigError(f"watchdog thresholds must be finite: {self}")
        if not 0.0 < self.halt_threshold < self.decelerate_threshold < 1.0:
            raise errors.ConfigError(
                "watchdog thresholds need 0 < halt_threshold < decelerate_threshold < 1, got "
                f"halt_threshold = {self.halt_threshold}, decelerate_threshold = {self.decelerate_threshold}")
        if self.leaving_multiplier < 1.0:
            raise errors.ConfigError(f"leaving_multiplier must be >= 1, got {self.leaving_multiplier}")
        if self.stale_timeout_s <= 0.0:
            raise errors.ConfigError(f"stale_timeout_s must be > 0 s, got {self.stale_timeout_s}")
        if not 0.0 < self.leaving_min_scale <= 1.0:
            raise errors.ConfigError(f"leaving_min_scale must be in (0, 1], got {self.leaving_min_scale}")

    @property
    def leaving_threshold(self) -> float:
        """The relaxed threshold used when moving away from the edge (dimensionless)."""
        return self.decelerate_threshold * self.leaving_multiplier


# --------------------------------------------------------------------------------------------
# Combined margin
# --------------------------------------------------------------------------------------------

BINDING_NAMES = ("lambda_1", "lambda_2", "m_a", "m_b")
"""Names of the quantities that can bind the combined margin, as returned in `binding`."""


def _validate_thresholds(thresholds: Thresholds) -> None:
    if not (0.0 < thresholds.lambda_min < 1.0 < thresholds.lambda_max
            and 0.0 <= thresholds.leg3_min < 1.0):
        raise errors.ConfigError(
            "thresholds need 0 < lambda_min < 1 < lambda_max and 0 <= leg3_min < 1, got "
            f"{thresholds}")


def combined_margin(margins: Margins, thresholds: Thresholds) -> tuple[float, str]:
    """One dimensionless margin over the spec's quantities, and the name of the binding one.

    Terms (each 1 at S where lambda = (1, 1) and m_a = m_b = 1, 0 on the edge of the band):
    log(lambda_1 / lambda_min) / log(1 / lambda_min), log(lambda_max / lambda_2) / log(lambda_max),
    (m_a - leg3_min) / (1 - leg3_min), (m_b - leg3_min) / (1 - leg3_min). Logarithms because the
    band [1/3, 3] is symmetric in ratio, not in difference. The result is their minimum: <= 1,
    0 exactly on the edge of the prescribed region, negative outside. A quantity that is NaN or
    a lambda that is <= 0 (a singular configuration) gives -inf, never NaN.
    """
    _validate_thresholds(thresholds)
    lam1, lam2 = float(margins.lambda_1), float(margins.lambda_2)
    m_a, m_b = float(margins.m_a), float(margins.m_b)
    terms: list[tuple[float, str]] = []
    if math.isfinite(lam1) and lam1 > 0.0:
        terms.append((math.log(lam1 / thresholds.lambda_min) / math.log(1.0 / thresholds.lambda_min),
                      "lambda_1"))
    else:
        return -math.inf, "lambda_1"
    if math.isfinite(lam2) and lam2 > 0.0:
        terms.append((math.log(thresholds.lambda_max / lam2) / math.log(thresholds.lambda_max), "lambda_2"))
    else:
        return -math.inf, "lambda_2"
    span = 1.0 - thresholds.leg3_min
    for value, name in ((m_a, "m_a"), (m_b, "m_b")):
        if not math.isfinite(value):
            return -math.inf, name
        terms.append(((value - thresholds.leg3_min) / span, name))
    return min(terms, key=lambda term: term[0])


def combined_margin_vec(lambda_1: npt.ArrayLike, lambda_2: npt.ArrayLike, m_a: npt.ArrayLike,
                        m_b: npt.ArrayLike, thresholds: Thresholds) -> npt.NDArray[np.float64]:
    """Vectorised `combined_margin` (margin only) over arrays of equal shape; -inf where a
    quantity is NaN or a lambda is <= 0. Agrees with the scalar version to rounding."""
    _validate_thresholds(thresholds)
    l1 = np.asarray(lambda_1, dtype=np.float64)
    l2 = np.asarray(lambda_2, dtype=np.float64)
    ma = np.asarray(m_a, dtype=np.float64)
    mb = np.asarray(m_b, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = np.log(l1 / thresholds.lambda_min) / math.log(1.0 / thresholds.lambda_min)
        t2 = np.log(thresholds.lambda_max / l2) / math.log(thresholds.lambda_max)
    span = 1.0 - thresholds.leg3_min
    t3 = (ma - thresholds.leg3_min) / span
    t4 = (mb - thresholds.leg3_min) / span
    result: npt.NDArray[np.float64] = np.minimum(np.minimum(t1, t2), np.minimum(t3, t4))
    bad = ~(np.isfinite(l1) & np.isfinite(l2) & np.isfinite(ma) & np.isfinite(mb) & (l1 > 0) & (l2 > 0))
    result = np.where(bad, -np.inf, result)
    return result


# --------------------------------------------------------------------------------------------
# Setpoint validation
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Verdict:
    """Outcome of a pose or setpoint check.

    status: OK or the refusal; reason: a specific human sentence (with values and units);
    joints: (rho1, rho2, rho3) in metres when the pose is reachable, else None;
    margin: the combined margin (dimensionless) when it could be computed, else None;
    binding: the name of the quantity that sets the margin ("" when unknown).
    """

    status: CommandStatus
    reason: str
    joints: Vec3 | None = None
    margin: float | None = None
    binding: str = ""

    @property
    def ok(self) -> bool:
        return self.status == CommandStatus.OK


def workspace_coordinates(geometry: Geometry, x: float, y: float) -> tuple[float, float]:
    """(u, v): the point in the useful-workspace square's own frame (m), origin at its centre,
    u along the side at angle workspace.angle from e1. Inside the square iff |u|, |v| <= side/2.
    Raises ConfigError when the geometry has no workspace square."""
    ws = geometry.workspace
    if ws is None:
        raise errors.ConfigError(f"machine '{geometry.name}' has no useful workspace square")
    return ws.coordinates(x, y)


def check_pose(geometry: Geometry, x: float, y: float, beta: float, watchdog: WatchdogConfig) -> Verdict:
    """Check one pose (x, y in m, beta in rad) for the machine; never raises on a pose.

    A geometry without a workspace square (or joint limits) skips that check.
    Order of the checks (the first failing one is reported): non-finite -> REFUSED_NON_FINITE;
    outside the useful workspace square or geometry.beta_range -> REFUSED_OUTSIDE_WORKSPACE; IK
    unreachable -> REFUSED_UNREACHABLE; joints outside travel -> REFUSED_JOINT_LIMIT; singular IK
    or combined margin <= watchdog.halt_threshold -> REFUSED_SINGULARITY; else OK with the joints.
    """
    values = {"x": x, "y": y, "beta": beta}
    for name, value in values.items():
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            return Verdict(CommandStatus.REFUSED_NON_FINITE, f"{name} = {value} is not a finite number")
    ws = geometry.workspace
    if ws is not None:
        u, v = workspace_coordinates(geometry, x, y)
        half = 0.5 * ws.side
        if abs(u) > half + EDGE_TOLERANCE or abs(v) > half + EDGE_TOLERANCE:
            # Name the coordinate that is further out of the square's frame.
            which = "x" if abs(x - ws.center[0]) >= abs(y - ws.center[1]) else "y"
            value = x if which == "x" else y
            return Verdict(
                CommandStatus.REFUSED_OUTSIDE_WORKSPACE,
                f"{which} = {value:.4g} m is outside the useful workspace square (centre "
                f"({ws.center[0]:.4g}, {ws.center[1]:.4g}) m, side {ws.side:.4g} m, angle "
                f"{math.degrees(ws.angle):.3g} deg): the point ({x:.4g}, {y:.4g}) m is "
                f"{max(abs(u), abs(v)) - half:.4g} m beyond its edge")
    beta_lo, beta_hi = geometry.beta_range
    if not beta_lo - EDGE_TOLERANCE <= beta <= beta_hi + EDGE_TOLERANCE:
        return Verdict(
            CommandStatus.REFUSED_OUTSIDE_WORKSPACE,
            f"beta = {beta:.4g} rad ({math.degrees(beta):.3g} deg) is outside the beta range "
            f"[{beta_lo:.4g}, {beta_hi:.4g}] rad")
    ik = inverse_kinematics(geometry, x, y, beta)
    if ik.status == Status.SINGULAR:
        return Verdict(CommandStatus.REFUSED_SINGULARITY, f"pose is singular: {ik.reason}")
    if ik.status not in (Status.OK, Status.OUT_OF_LIMITS) or ik.joints is None:
        if ik.status == Status.NON_FINITE:
            return Verdict(CommandStatus.REFUSED_NON_FINITE, ik.reason)
        if ik.status == Status.OUTSIDE_WORKSPACE:
            return Verdict(CommandStatus.REFUSED_OUTSIDE_WORKSPACE, ik.reason)
        return Verdict(CommandStatus.REFUSED_UNREACHABLE, f"pose is unreachable: {ik.reason}")
    joints = (float(ik.joints[0]), float(ik.joints[1]), float(ik.joints[2]))
    limits = geometry.joint_limits.axes if geometry.joint_limits is not None else ()
    for name, rho, axis in zip(JOINT_NAMES, joints, limits, strict=False):
        if not axis.lower <= rho <= axis.upper:
            return Verdict(
                CommandStatus.REFUSED_JOINT_LIMIT,
                f"{name} = {rho:.5g} m is outside its travel [{axis.lower:.5g}, {axis.upper:.5g}] m",
                joints)
    if ik.status == Status.OUT_OF_LIMITS:
        return Verdict(CommandStatus.REFUSED_JOINT_LIMIT, ik.reason, joints)
    if ik.margins is None:
        return Verdict(CommandStatus.REFUSED_SINGULARITY, "margins could not be computed at this pose",
                       joints)
    if ik.margins.det_a <= 0.0:
        # The spec's assembly mode is det A > 0 (the one that contains S): parts of the other one
        # have both lambdas inside the band, so the margin alone would not refuse them, and the
        # direct kinematics of their joints gives a different pose. The designed squares exclude
        # them; a machine file without a square does not.
        return Verdict(CommandStatus.REFUSED_SINGULARITY,
                       f"pose is in the other assembly mode of the translational stage (det A / L^2 = "
                       f"{ik.margins.det_a:.4g} <= 0)", joints)
    margin, binding = combined_margin(ik.margins, geometry.thresholds)
    if margin <= watchdog.halt_threshold:
        return Verdict(
            CommandStatus.REFUSED_SINGULARITY,
            f"combined margin {margin:.4g} (bound by {binding} = {_margin_value(ik.margins, binding):.4g}) "
            f"is at or below the halt threshold {watchdog.halt_threshold:.4g}",
            joints, margin, binding)
    return Verdict(CommandStatus.OK, "ok", joints, margin, binding)


def _margin_value(margins: Margins, name: str) -> float:
    value: Any = getattr(margins, name, math.nan)
    return float(value)


def check_setpoint(geometry: Geometry, x: float, y: float, beta: float, *, frame_id: str,
                   expected_frame: str, stamp_age_s: float | None, max_age_s: float,
                   watchdog: WatchdogConfig) -> Verdict:
    """Check a setpoint as it arrives on a topic, then the pose (`check_pose`).

    frame_id must equal expected_frame (an empty frame is refused, like MoveIt Servo's
    frame-less commands) -> REFUSED_FRAME. stamp_age_s = receive time - header.stamp (s): older
    than max_age_s, or in the future by more than max_age_s -> REFUSED_STALE. stamp_age_s = None
    means the header stamp was zero: accepted as "now" (a hand-typed `ros2 topic pub` leaves the
    stamp at zero; MoveIt Servo likewise only checks the timeout of commands that carry time).
    """
    header = check_command_header(frame_id=frame_id, expected_frame=expected_frame,
                                  stamp_age_s=stamp_age_s, max_age_s=max_age_s)
    if header.status != CommandStatus.OK:
        return header
    return check_pose(geometry, x, y, beta, watchdog)


def check_command_header(*, frame_id: str, expected_frame: str, stamp_age_s: float | None,
                         max_age_s: float) -> Verdict:
    """The header checks of `check_setpoint` alone (frame, stamp age in s), for a command whose
    points are checked one by one afterwards (a trajectory: its header is judged at arrival)."""
    if not frame_id:
        return Verdict(CommandStatus.REFUSED_FRAME,
                       f"empty frame_id: setpoints must be in frame '{expected_frame}'")
    if frame_id != expected_frame:
        return Verdict(CommandStatus.REFUSED_FRAME,
                       f"frame_id '{frame_id}' is not the machine frame '{expected_frame}'")
    if stamp_age_s is not None:
        if not math.isfinite(stamp_age_s):
            return Verdict(CommandStatus.REFUSED_STALE, f"stamp age {stamp_age_s} s is not finite")
        if stamp_age_s > max_age_s:
            return Verdict(CommandStatus.REFUSED_STALE,
                           f"stamp is {stamp_age_s:.3f} s old, more than the {max_age_s:.3f} s allowed")
        if stamp_age_s < -max_age_s:
            return Verdict(CommandStatus.REFUSED_STALE,
                           f"stamp is {-stamp_age_s:.3f} s in the future, more than the "
                           f"{max_age_s:.3f} s allowed (clocks out of sync?)")
    return Verdict(CommandStatus.OK, "ok")


# --------------------------------------------------------------------------------------------
# Hysteresis (MoveIt Servo-like) and stale inputs
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ScaleDecision:
    """What the watchdog allows: status, velocity_scale in [0, 1] (0 = halt), and why."""

    status: WatchdogStatus
    velocity_scale: float
    reason: str


class HysteresisMonitor:
    """Three thresholds with hysteresis on the combined margin, after MoveIt Servo.

    update(margin_now, margin_next), where margin_next is the margin a little further along the
    intended motion (the node evaluates it at a look-ahead pose, see
    CartesianLimiter.lookahead):
    - approaching (margin_next < margin_now): margin > decelerate_threshold -> OK, scale 1;
      halt_threshold < margin <= decelerate_threshold -> DECELERATE_APPROACHING, scale falling
      linearly from 1 at decelerate_threshold to 0 at halt_threshold; margin <= halt_threshold ->
      HALT, scale 0, and the halt is latched.
    - leaving (margin_next >= margin_now): below decelerate_threshold * leaving_multiplier ->
      DECELERATE_LEAVING with scale rising linearly from leaving_min_scale (at the halt threshold
      and below) to 1 (at the relaxed threshold); above it -> OK, scale 1.
    - a latched HALT stays HALT (scale 0) until a motion strictly increases the margin
      (margin_next > margin_now); then it releases to DECELERATE_LEAVING. reset() clears it.
    - a non-finite margin -> INVALID_INPUT, scale 0 (the latch is kept).
    The margin used for the thresholds is min(margin_now, margin_next), so that a step that
    would jump over a threshold is caught before it is taken.
    """

    def __init__(self, config: WatchdogConfig) -> None:
        self.config = config
        self._latched = False
        self._state = WatchdogStatus.OK

    @property
    def state(self) -> WatchdogStatus:
        """Status of the last update (OK before the first)."""
        return self._state

    @property
    def latched(self) -> bool:
        """True while a halt is latched."""
        return self._latched

    def reset(self) -> None:
        """Forget any latched halt."""
        self._latched = False
        self._state = WatchdogStatus.OK

    def _decide(self, status: WatchdogStatus, scale: float, reason: str) -> ScaleDecision:
        self._state = status
        return ScaleDecision(status, scale, reason)

    def update(self, margin_now: float, margin_next: float) -> ScaleDecision:
        """One decision per control period; margins are dimensionless combined margins."""
        cfg = self.config
        # -inf (outside, singular) is a definite answer, NaN is not: only NaN is invalid.
        if math.isnan(margin_now) or math.isnan(margin_next):
            return self._decide(WatchdogStatus.INVALID_INPUT, 0.0,
                                f"margin is not a number (now {margin_now}, next {margin_next})")
        leaving = margin_next > margin_now or (margin_next == margin_now and not self._latched)
        if self._latched:
            if margin_next > margin_now:
                self._latched = False
            else:
                return self._decide(WatchdogStatus.HALT, 0.0,
                                    f"halted (latched) at margin {margin_now:.4g}; only motion that "
                                    "increases the margin is allowed")
        if leaving:
            relaxed = cfg.leaving_threshold
            margin = margin_now
            if margin >= relaxed:
                return self._decide(WatchdogStatus.OK, 1.0, "ok")
            fraction = (margin - cfg.halt_threshold) / (relaxed - cfg.halt_threshold)
            fraction = min(1.0, max(0.0, fraction))
            scale = cfg.leaving_min_scale + (1.0 - cfg.leaving_min_scale) * fraction
            return self._decide(WatchdogStatus.DECELERATE_LEAVING, scale,
                                f"leaving the margin band: margin {margin:.4g} below the relaxed "
                                f"threshold {relaxed:.4g}")
        margin = min(margin_now, margin_next)
        if margin > cfg.decelerate_threshold:
            return self._decide(WatchdogStatus.OK, 1.0, "ok")
        if margin > cfg.halt_threshold:
            scale = (margin - cfg.halt_threshold) / (cfg.decelerate_threshold - cfg.halt_threshold)
            return self._decide(WatchdogStatus.DECELERATE_APPROACHING, min(1.0, max(0.0, scale)),
                                f"approaching the margin band edge: margin {margin:.4g} below the "
                                f"decelerate threshold {cfg.decelerate_threshold:.4g}")
        self._latched = True
        return self._decide(WatchdogStatus.HALT, 0.0,
                            f"margin {margin:.4g} at or below the halt threshold {cfg.halt_threshold:.4g}")


class StaleInputMonitor:
    """Heartbeat check of one input: stale when nothing was fed for longer than timeout_s (s),
    or when nothing was ever fed. Times are seconds on any one monotonic clock."""

    def __init__(self, timeout_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise errors.ConfigError(f"stale timeout must be a finite number > 0 s, got {timeout_s}")
        self.timeout_s = timeout_s
        self._last: float | None = None

    def feed(self, t: float) -> None:
        """Record a heartbeat at time t (s)."""
        self._last = t

    def age(self, now: float) -> float:
        """Seconds since the last heartbeat; inf when none was ever fed."""
        if self._last is None:
            return math.inf
        return now - self._last

    def is_stale(self, now: float) -> bool:
        return self.age(now) > self.timeout_s

    @property
    def last(self) -> float | None:
        """Time of the last heartbeat (s), None when none was ever fed."""
        return self._last
