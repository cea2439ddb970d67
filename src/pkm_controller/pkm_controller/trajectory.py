"""Cartesian trajectory limiter, ROS-free: turns the latest goal into a smooth reference.

One `step()` per control period gives the next reference pose, its velocity and its joints.

How a move is shaped (the choices, written down):
- The feed is the speed of the tool centre point in (x, y), as in LinuxCNC; beta is coordinated
  along the same straight line in (x, y, beta) and its rate is bounded by
  max_beta_rate * feed / max_feed (so a pure beta move at the default feed turns at
  max_beta_rate / 4, and the feed override scales both). Accelerations: max_accel on (x, y),
  max_beta_accel on beta.
- The reference runs a discrete time-optimal tracker in the scaled space (x, y, k beta), k in
  m/rad = max(feed / max_beta_rate, max_accel / max_beta_accel) (the metric of distances, of the
  arrival test and of blends): the desired velocity points at the goal with the largest speed that
  can still stop at it (discrete braking curve), capped by the bounds above times the watchdog's
  velocity scale and by the joint velocity limits; the velocity changes by at most the
  acceleration bounds per period. From rest this is a straight line with a trapezoidal speed
  profile; a new goal mid-move blends from the current velocity (no jump).
- Joint limits: before each step the inverse Jacobian gives the joint speeds per unit path speed
  and per unit acceleration; the path speed and acceleration are lowered so that every joint stays
  within geometry.joint_limits (with 5 % margin). After the step the joint velocity and
  acceleration from IK of consecutive poses / period are checked, and the step is shortened if a
  limit would still be exceeded.
- velocity_scale < 1 (from the watchdog) lowers the speed cap; the speed follows it at the
  acceleration bound. A halt (scale 0) is also a deceleration at the maximum (not an instant
  stop): the tracker never exceeds max_accel, so a halt stops within v^2 / (2 max_accel).
- Every returned pose has valid IK within travel; if IK of the next pose fails, the reference
  stays where it is (velocity 0), the goal is dropped, and the step reports why.
- Paths (set_path) are executed waypoint by waypoint. With blend_tolerance = 0 (the default)
  there is an exact stop at each (as LinuxCNC's G61). With blend_tolerance > 0 (as G64 P) the goal
  switches to the next waypoint as soon as the reference is within blend_tolerance (scaled
  metric, m) of the current one, provided that waypoint has no dwell and the next one may depart
  (below); the tracker then turns the velocity toward the new goal within the acceleration bounds,
  so the corner is rounded instead of stopped at, and a dense stream of waypoints runs without
  stop-and-go. The last waypoint is always reached exactly. Waypoint i is not reached earlier than
  its time_from_start_s (the departure toward it is delayed by the estimated duration of the
  move), and after arriving the reference waits for the waypoint's dwell_s. A waypoint may carry
  its own blend_tolerance (a part program's G61 / G64 P, see waypoints_from_program); the
  controller's waypoints come from ToolTrajectory messages, which have no such field, and use
  the config's.
- continue_path appends a path whose first waypoint is the last of the path being executed: the
  motion blends on through that waypoint (a long program sent in pieces does not stop between
  them; that waypoint is reached exactly only when it is the last).
"""

from __future__ import annotations

import bisect
import math
from abc import abstractmethod
from array import array
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, overload

from pkm_controller import errors
from pkm_controller.kinematics import Geometry, Status, Vec3, inverse_kinematics, jacobians
from pkm_controller.safety import CommandStatus

if TYPE_CHECKING:
    # Types only: the core's import check allows the core modules and errors at run time.
    from pkm_controller.part_program import ProgramStep

# Fraction of each joint limit used by the pre-emptive caps: the Jacobian changes within a period
# and the centripetal part of the joint acceleration is not in the linear estimate.
_JOINT_LIMIT_USE = 0.95
# Fraction of the acceleration bound used by the braking curve, so that the tracker stays on it
# even when the bound shrinks along the path (joint-limited regions).
_BRAKING_USE = 0.9
MIN_FEED = 1e-5
"""Smallest feed (m/s) a goal may ask for; a smaller positive feed is raised to it, so that every
move ends in finite time."""
# Scaled distance (m) the reference may move before the cached inverse Jacobian is refreshed.
_JACOBIAN_REFRESH_M = 0.005


@dataclass(frozen=True)
class LimiterConfig:
    """Limits of the Cartesian limiter.

    period_s: control period (s). max_feed: path speed bound (m/s); a goal's feed is clamped to
    it. default_feed: feed used when a goal gives 0 (m/s). max_accel: path acceleration bound
    (m/s^2). max_beta_rate (rad/s), max_beta_accel (rad/s^2): bounds on beta.
    arrival_tolerance: distance to the goal (m, or rad for beta) counted as arrived.
    blend_tolerance: distance (m, scaled metric) to an intermediate path waypoint at which the
    path moves on to the next one without stopping (G64-like corner blending); 0 = exact stop.
    """

    period_s: float = 0.002
    max_feed: float = 0.2
    default_feed: float = 0.05
    max_accel: float = 1.0
    max_beta_rate: float = 1.0
    max_beta_accel: float = 5.0
    arrival_tolerance: float = 1e-6
    blend_tolerance: float = 0.0

    def __post_init__(self) -> None:
        for name in ("period_s", "max_feed", "default_feed", "max_accel", "max_beta_rate",
                     "max_beta_accel", "arrival_tolerance"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise errors.ConfigError(f"limiter {name} must be a finite number > 0, got {value!r}")
        if not (math.isfinite(self.blend_tolerance) and self.blend_tolerance >= 0.0):
            raise errors.ConfigError(
                f"limiter blend_tolerance must be a finite number >= 0, got {self.blend_tolerance!r}")
        if self.default_feed > self.max_feed:
            raise errors.ConfigError(
                f"limiter default_feed {self.default_feed} m/s exceeds max_feed {self.max_feed} m/s")


def effective_feed(config: LimiterConfig, feed: float) -> float:
    """The feed (m/s) the limiter uses for a requested feed: 0 = config.default_feed, else
    clamped to [MIN_FEED, config.max_feed]."""
    return min(config.max_feed, max(MIN_FEED, feed)) if feed > 0.0 else config.default_feed


def beta_scale(config: LimiterConfig, feed: float) -> float:
    """k (m/rad) of the scaled space (x, y, k beta) at an effective feed (m/s): see the module
    docstring."""
    return max(feed / config.max_beta_rate, config.max_accel / config.max_beta_accel)


def trapezoid_duration(distance: float, speed: float, accel: float) -> float:
    """Time (s) to travel distance (m) from rest to rest at most at speed (m/s) with a
    trapezoidal (or, when short, triangular) profile of acceleration accel (m/s^2)."""
    if distance <= speed * speed / accel:
        return 2.0 * math.sqrt(distance / accel)
    return distance / speed + speed / accel


@dataclass(frozen=True)
class Waypoint:
    """One waypoint of a path: pose (m, m, rad), feed toward it (m/s; 0 = default feed), not
    reached earlier than time_from_start_s (s from set_path), then held for dwell_s (s).
    blend_tolerance (m, scaled metric): the blend into the next waypoint for this one (0 = an
    exact stop here, as G61; a value = G64 P); None = the limiter's config.blend_tolerance.
    A ToolTrajectory message has no such field: the controller's waypoints always use None."""

    time_from_start_s: float
    x: float
    y: float
    beta: float
    feed: float = 0.0
    dwell_s: float = 0.0
    blend_tolerance: float | None = None


def waypoint_problem(w: Waypoint) -> str:
    """Why the limiter cannot use waypoint w ("" when it can): a non-finite number, a negative
    feed, dwell or blend tolerance."""
    numbers = (w.time_from_start_s, w.x, w.y, w.beta, w.feed, w.dwell_s)
    tol = w.blend_tolerance
    if not all(math.isfinite(v) for v in numbers) or w.feed < 0.0 or w.dwell_s < 0.0 or (
            tol is not None and not (math.isfinite(tol) and tol >= 0.0)):
        return f"not usable: {w}"
    return ""


class _WaypointSequence(Sequence[Waypoint]):
    """A read-only sequence of waypoints made when indexed: subclasses give len and `_at(i)`
    (0 <= i < len); negative indices and slices are handled here."""

    __slots__ = ()

    @abstractmethod
    def _at(self, index: int) -> Waypoint:
        """The waypoint at index (0 <= index < len)."""

    @overload
    def __getitem__(self, index: int) -> Waypoint: ...
    @overload
    def __getitem__(self, index: slice) -> list[Waypoint]: ...

    def __getitem__(self, index: int | slice) -> Waypoint | list[Waypoint]:
        if isinstance(index, slice):
            return [self._at(i) for i in range(*index.indices(len(self)))]
        if index < 0:
            index += len(self)
        if not 0 <= index < len(self):
            raise IndexError("waypoint index out of range")
        return self._at(index)


class PackedWaypoints(_WaypointSequence):
    """A path of waypoints kept as columns of float64 (time s, x m, y m, beta rad, feed m/s; no
    dwell, the config's blend tolerance): 100 000 waypoints are 4 MB and no objects for the
    garbage collector to scan (its full collections would stretch a control period); a Waypoint
    is made when indexed (the limiter reads one or two per period). Filled by append."""

    __slots__ = ("_beta", "_feed", "_time", "_x", "_y")

    def __init__(self) -> None:
        self._time, self._x, self._y = array("d"), array("d"), array("d")
        self._beta, self._feed = array("d"), array("d")

    def append(self, time_from_start_s: float, x: float, y: float, beta: float, feed: float) -> None:
        self._time.append(time_from_start_s)
        self._x.append(x)
        self._y.append(y)
        self._beta.append(beta)
        self._feed.append(feed)

    def __len__(self) -> int:
        return len(self._time)

    def _at(self, index: int) -> Waypoint:
        return Waypoint(self._time[index], self._x[index], self._y[index], self._beta[index],
                        self._feed[index])


class ChainedWaypoints(_WaypointSequence):
    """Paths one after another as one path, without copying them: each part is a sequence of
    waypoints, the first `skip` of which are left out, whose times are shifted by time_offset_s
    (s). The limiter chains a path that continues the one it executes (`continue_path`);
    indexing finds the part by bisection (the limiter reads one or two waypoints per period)."""

    __slots__ = ("_ends", "_parts")

    def __init__(self, first: Sequence[Waypoint]) -> None:
        self._parts: list[tuple[Sequence[Waypoint], int, float]] = [(first, 0, 0.0)]
        self._ends: list[int] = [len(first)]

    def add(self, waypoints: Sequence[Waypoint], *, skip: int, time_offset_s: float) -> None:
        self._parts.append((waypoints, skip, time_offset_s))
        self._ends.append(self._ends[-1] + max(0, len(waypoints) - skip))

    def __len__(self) -> int:
        return self._ends[-1]

    def _at(self, index: int) -> Waypoint:
        part = bisect.bisect_right(self._ends, index)
        waypoints, skip, offset = self._parts[part]
        start = self._ends[part - 1] if part else 0
        w = waypoints[index - start + skip]
        return w if offset == 0.0 else replace(w, time_from_start_s=w.time_from_start_s + offset)


@dataclass(frozen=True)
class LimiterStep:
    """One control period of the limiter.

    t: limiter time (s since construction or reset). pose (m, m, rad), velocity (m/s, m/s,
    rad/s), joints (m), joint_velocities (m/s), joint_accelerations (m/s^2).
    arrived: the reference is at the final goal (and path done, dwell over) and at rest.
    status: OK, HALTED_BY_WATCHDOG (scale 0 with a goal not reached) or the refusal that made the
    limiter hold (REFUSED_UNREACHABLE, REFUSED_JOINT_LIMIT, REFUSED_SINGULARITY), with reason.
    waypoint_index: index of the path waypoint being approached (-1: no path).
    """

    t: float
    pose: Vec3
    velocity: Vec3
    joints: Vec3
    joint_velocities: Vec3
    joint_accelerations: Vec3
    arrived: bool
    status: CommandStatus
    reason: str
    waypoint_index: int = -1


def _finite3(x: float, y: float, beta: float) -> bool:
    return math.isfinite(x) and math.isfinite(y) and math.isfinite(beta)


class CartesianLimiter:
    """Smooth, limited reference from goals, paths and holds (see the module docstring)."""

    def __init__(self, config: LimiterConfig, geometry: Geometry, start_pose: Vec3) -> None:
        self.config = config
        self.geometry = geometry
        if geometry.joint_limits is None:
            # No joint limits in the machine: only the Cartesian limits apply.
            inf3 = (math.inf, math.inf, math.inf)
            self._vmax, self._amax, self._upper = inf3, inf3, inf3
            self._lower = (-math.inf, -math.inf, -math.inf)
        else:
            axes = geometry.joint_limits.axes
            self._vmax = (axes[0].velocity, axes[1].velocity, axes[2].velocity)
            self._amax = (axes[0].acceleration, axes[1].acceleration, axes[2].acceleration)
            self._lower = (axes[0].lower, axes[1].lower, axes[2].lower)
            self._upper = (axes[0].upper, axes[1].upper, axes[2].upper)
        self._jac_cache: tuple[float, float, float, float, list[tuple[float, float, float]]] | None = None
        self._t = 0.0
        self.reset(start_pose)

    # ---- commands ----------------------------------------------------------------------------

    def reset(self, pose: Vec3) -> None:
        """Put the reference at pose (m, m, rad), at rest, with no goal. Raises InputError when
        the pose has no valid IK within travel."""
        x, y, beta = (float(v) for v in pose)
        joints = self._joints_or_none(x, y, beta)
        if joints is None:
            raise errors.InputError(
                f"limiter reset to pose ({x}, {y}, {beta}) with no valid IK within travel")
        self._pose: list[float] = [x, y, beta]
        self._vel: list[float] = [0.0, 0.0, 0.0]  # real units: m/s, m/s, rad/s
        self._joints: Vec3 = joints
        self._jvel: Vec3 = (0.0, 0.0, 0.0)
        self._jacc: Vec3 = (0.0, 0.0, 0.0)
        self._goal: Vec3 | None = None
        self._feed = self.config.default_feed
        self._k = self._scale_factor(self._feed)
        self._path: Sequence[Waypoint] = []
        self._path_index = -1
        self._path_t0 = self._t
        self._dwell_until: float | None = None
        self._status = CommandStatus.OK
        self._reason = "ok"

    def set_goal(self, x: float, y: float, beta: float, feed: float = 0.0) -> None:
        """Move to (x, y, beta) (m, m, rad) at feed (m/s; 0 = default; clamped to
        [MIN_FEED, max_feed]),
        replacing the current move or path; starts from the current reference and velocity.
        The caller checks the goal (safety.check_pose) first; raises InputError on non-finite
        values."""
        if not _finite3(x, y, beta) or not math.isfinite(feed) or feed < 0.0:
            raise errors.InputError(f"limiter goal ({x}, {y}, {beta}) at feed {feed} m/s is not usable")
        self._path = []
        self._path_index = -1
        self._dwell_until = None
        self._start_move((float(x), float(y), float(beta)), feed)
        self._status, self._reason = CommandStatus.OK, "ok"

    def set_path(self, waypoints: Sequence[Waypoint], *, checked: bool = False,
                 started_s_ago: float = 0.0) -> None:
        """Execute waypoints in order (exact stop at each, or blended within
        config.blend_tolerance), replacing the current move; raises
        InputError on an empty path or non-finite values. checked=True: the caller has checked
        every waypoint (waypoint_problem) and does not change the sequence; it is kept as it is,
        without a pass over it (the controller's intake checks a big path in bounded slices and
        hands it over here within one period). Waypoint times count from started_s_ago (s)
        before now (the controller: from the trajectory's arrival)."""
        if not waypoints:
            raise errors.InputError("empty path")
        if not checked:
            for i, w in enumerate(waypoints):
                problem = waypoint_problem(w)
                if problem:
                    raise errors.InputError(f"waypoint {i} is {problem}")
        self._path = waypoints if checked else list(waypoints)
        self._path_index = 0
        self._path_t0 = self._t - max(0.0, started_s_ago)
        self._dwell_until = None
        self._goal = None  # set when the departure time toward waypoint 0 has come
        self._status, self._reason = CommandStatus.OK, "ok"

    def continue_path(self, waypoints: Sequence[Waypoint], *, started_s_ago: float = 0.0) -> bool:
        """Append waypoints (checked, as set_path's checked=True) to the path being executed when
        their first is its last waypoint (the same x, y, beta): the motion blends on through that
        waypoint instead of stopping there, as LinuxCNC runs a G64 program that arrives in pieces.
        Their times count from started_s_ago (s) before now. O(1). Returns False, and changes
        nothing, when no path is being executed or the first waypoint is not its last."""
        if not self._path or not waypoints:
            return False
        last, first = self._path[-1], waypoints[0]
        if (first.x, first.y, first.beta) != (last.x, last.y, last.beta):
            return False
        chain = self._path if isinstance(self._path, ChainedWaypoints) else ChainedWaypoints(self._path)
        chain.add(waypoints, skip=1, time_offset_s=self._t - max(0.0, started_s_ago) - self._path_t0)
        self._path = chain
        return True

    def hold(self) -> None:
        """Drop the current move or path; decelerate to rest at max_accel and stay there."""
        self._path = []
        self._path_index = -1
        self._dwell_until = None
        self._goal = None

    # ---- queries -----------------------------------------------------------------------------

    @property
    def pose(self) -> Vec3:
        return (self._pose[0], self._pose[1], self._pose[2])

    @property
    def velocity(self) -> Vec3:
        return (self._vel[0], self._vel[1], self._vel[2])

    @property
    def joints(self) -> Vec3:
        return self._joints

    @property
    def goal(self) -> Vec3 | None:
        """Where the current move goes: the goal, or the path's last waypoint; None when holding."""
        if self._path:
            last = self._path[-1]
            return (last.x, last.y, last.beta)
        return self._goal

    @property
    def time(self) -> float:
        """Limiter time (s): steps taken times period_s."""
        return self._t

    def lookahead(self, distance: float) -> Vec3:
        """The pose `distance` further along the intended motion (scaled-space metres, where beta
        counts k m/rad): toward the current target when there is one, else along the current
        velocity, else the pose itself. The watchdog evaluates the margin there as margin_next,
        so that a halted machine at rest can still tell motion that leaves the band."""
        x, y, b = self._pose
        k = self._k
        target = self._goal
        if target is None and self._path and 0 <= self._path_index < len(self._path):
            w = self._path[self._path_index]
            target = (w.x, w.y, w.beta)
        if target is not None:
            ex, ey, eb = target[0] - x, target[1] - y, k * (target[2] - b)
        else:
            ex, ey, eb = self._vel[0], self._vel[1], k * self._vel[2]
        norm = math.sqrt(ex * ex + ey * ey + eb * eb)
        if norm <= 0.0:
            return (x, y, b)
        if target is not None:
            distance = min(distance, norm)
        f = distance / norm
        return (x + f * ex, y + f * ey, b + f * eb / k)

    # ---- the control period ------------------------------------------------------------------

    def step(self, velocity_scale: float = 1.0) -> LimiterStep:
        """Advance one period with the watchdog's velocity_scale in [0, 1] (clamped; NaN = 0)."""
        cfg = self.config
        dt = cfg.period_s
        scale = velocity_scale if math.isfinite(velocity_scale) else 0.0
        scale = min(1.0, max(0.0, scale))
        self._t += dt
        self._advance_path()

        x, y, b = self._pose
        k = self._k
        vx, vy, vb = self._vel[0], self._vel[1], k * self._vel[2]
        goal = self._goal
        if goal is not None:
            ex, ey, eb = goal[0] - x, goal[1] - y, k * (goal[2] - b)
        else:
            ex = ey = eb = 0.0
        dist = math.sqrt(ex * ex + ey * ey + eb * eb)
        speed = math.sqrt(vx * vx + vy * vy + vb * vb)

        status, reason = CommandStatus.OK, "ok"
        if dist <= cfg.arrival_tolerance and speed == 0.0:
            if goal is not None and dist > 0.0:
                self._pose = [goal[0], goal[1], goal[2]]
                joints = self._joints_or_none(goal[0], goal[1], goal[2])
                if joints is not None:
                    self._joints = joints
            self._jacc = (-self._jvel[0] / dt, -self._jvel[1] / dt, -self._jvel[2] / dt)
            self._jvel = (0.0, 0.0, 0.0)
            return self._emit(status, reason)

        # Direction of the motion for the joint-speed estimate.
        if dist > 0.0:
            ux, uy, ub = ex / dist, ey / dist, eb / dist
        elif speed > 0.0:
            ux, uy, ub = vx / speed, vy / speed, vb / speed
        else:
            ux, uy, ub = 1.0, 0.0, 0.0
        joint_speed_cap, joint_accel_cap = self._joint_caps(x, y, b, k, ux, uy, ub)
        # Path speed and acceleration (scaled space) along u that keep x-y within the feed and
        # max_accel and beta within its rate (scaled by the feed ratio) and max_beta_accel.
        uxy, ubeta = math.hypot(ux, uy), abs(ub)
        beta_rate_cap = cfg.max_beta_rate * self._feed / cfg.max_feed
        path_speed = joint_speed_cap
        path_accel = joint_accel_cap
        if uxy > 0.0:
            path_speed = min(path_speed, self._feed / uxy)
            path_accel = min(path_accel, cfg.max_accel / uxy)
        if ubeta > 0.0:
            path_speed = min(path_speed, beta_rate_cap * k / ubeta)
            path_accel = min(path_accel, cfg.max_beta_accel * k / ubeta)
        if goal is None:
            want = 0.0
        else:
            a_brake = _BRAKING_USE * path_accel
            brake = a_brake * dt * (math.sqrt(0.25 + 2.0 * dist / (a_brake * dt * dt)) - 0.5)
            want = min(path_speed * scale, brake, dist / dt)
        if goal is not None and scale == 0.0 and dist > cfg.arrival_tolerance:
            status, reason = CommandStatus.HALTED_BY_WATCHDOG, "halted by the watchdog (velocity scale 0)"
        # Velocity change toward the wanted velocity, each bound applied to its own components
        # (so that blends between goals obey them too), direction kept.
        dvx, dvy, dvb = want * ux - vx, want * uy - vy, want * ub - vb
        f = 1.0
        dv_xy = math.hypot(dvx, dvy)
        if dv_xy > cfg.max_accel * dt:
            f = cfg.max_accel * dt / dv_xy
        if abs(dvb) * f > cfg.max_beta_accel * k * dt:
            f = cfg.max_beta_accel * k * dt / abs(dvb)
        dv = math.sqrt(dvx * dvx + dvy * dvy + dvb * dvb)
        if dv * f > joint_accel_cap * dt:
            f = joint_accel_cap * dt / dv
        if f < 1.0:
            dvx, dvy, dvb = dvx * f, dvy * f, dvb * f
        nvx, nvy, nvb = vx + dvx, vy + dvy, vb + dvb
        if goal is None and nvx * nvx + nvy * nvy + nvb * nvb < 1e-24:
            nvx = nvy = nvb = 0.0
        nx, ny, nb = x + nvx * dt, y + nvy * dt, b + nvb * dt / k
        if goal is not None:
            rx, ry, rb = goal[0] - nx, goal[1] - ny, k * (goal[2] - nb)
            landing = want >= dist / dt * 0.999999  # this step was meant to end on the goal
            if landing and math.sqrt(rx * rx + ry * ry + rb * rb) <= cfg.arrival_tolerance:
                nx, ny, nb = goal

        joints = self._joints_or_none(nx, ny, nb)
        if joints is None:
            return self._refuse_step(nx, ny, nb)
        # Joint velocity and acceleration from consecutive poses; shorten the step if needed.
        f = self._joint_step_fraction(joints)
        if f < 1.0:
            nx, ny, nb = x + f * (nx - x), y + f * (ny - y), b + f * (nb - b)
            nvx, nvy, nvb = f * nvx, f * nvy, f * nvb
            joints_f = self._joints_or_none(nx, ny, nb)
            if joints_f is None:
                return self._refuse_step(nx, ny, nb)
            joints = joints_f
        jvel = ((joints[0] - self._joints[0]) / dt, (joints[1] - self._joints[1]) / dt,
                (joints[2] - self._joints[2]) / dt)
        self._jacc = ((jvel[0] - self._jvel[0]) / dt, (jvel[1] - self._jvel[1]) / dt,
                      (jvel[2] - self._jvel[2]) / dt)
        self._jvel = jvel
        self._joints = joints
        self._pose = [nx, ny, nb]
        self._vel = [nvx, nvy, nvb / k]
        return self._emit(status, reason)

    # ---- internals ---------------------------------------------------------------------------

    def _scale_factor(self, feed: float) -> float:
        return beta_scale(self.config, feed)

    def _start_move(self, goal: Vec3, feed: float) -> None:
        self._feed = effective_feed(self.config, feed)
        self._k = self._scale_factor(self._feed)
        self._goal = goal

    def _move_duration(self, w: Waypoint) -> float:
        """Estimated duration (s) of a move from the current pose at rest to w (trapezoid)."""
        feed = effective_feed(self.config, w.feed)
        k = self._scale_factor(feed)
        x, y, b = self._pose
        d = math.sqrt((w.x - x) ** 2 + (w.y - y) ** 2 + (k * (w.beta - b)) ** 2)
        return trapezoid_duration(d, feed, self.config.max_accel)

    def _advance_path(self) -> None:
        """Path bookkeeping at the start of a period: departures, arrivals, dwells."""
        if not self._path:
            return
        cfg = self.config
        while self._path_index < len(self._path):
            w = self._path[self._path_index]
            if self._goal is None:
                elapsed = self._t - self._path_t0
                if elapsed + 1e-12 < w.time_from_start_s - self._move_duration(w):
                    return  # too early to depart toward this waypoint
                self._start_move((w.x, w.y, w.beta), w.feed)
                return
            at_goal = (self._pose[0], self._pose[1], self._pose[2]) == self._goal or (
                self._distance_to(self._goal) <= cfg.arrival_tolerance)
            if not (at_goal and self._vel == [0.0, 0.0, 0.0]):
                self._blend_to_next(w)
                return
            if self._dwell_until is None:
                self._dwell_until = self._t - cfg.period_s + w.dwell_s
            if self._t < self._dwell_until - 1e-12:
                return
            self._dwell_until = None
            if self._path_index == len(self._path) - 1:
                # Path done: keep the last waypoint as the goal, so that arrived stays true.
                self._path = []
                self._path_index = -1
                return
            self._path_index += 1
            self._goal = None

    def _blend_to_next(self, current: Waypoint) -> None:
        """G64-like blending: move on to the next waypoint while still approaching `current`
        once within blend_tolerance of it (no dwell at it, and the next one may depart)."""
        cfg = self.config
        last = self._path_index >= len(self._path) - 1
        tolerance = cfg.blend_tolerance if current.blend_tolerance is None else current.blend_tolerance
        if tolerance <= 0.0 or last or current.dwell_s > 0.0 or self._goal is None:
            return
        if self._distance_to(self._goal) > tolerance:
            return
        nxt = self._path[self._path_index + 1]
        if self._t - self._path_t0 + 1e-12 < nxt.time_from_start_s - self._move_duration(nxt):
            return  # the next waypoint may not depart yet: stop exactly here instead
        self._path_index += 1
        self._start_move((nxt.x, nxt.y, nxt.beta), nxt.feed)

    def _distance_to(self, target: Vec3) -> float:
        k = self._k
        ex, ey, eb = target[0] - self._pose[0], target[1] - self._pose[1], k * (target[2] - self._pose[2])
        return math.sqrt(ex * ex + ey * ey + eb * eb)

    def _joints_or_none(self, x: float, y: float, beta: float) -> Vec3 | None:
        ik = inverse_kinematics(self.geometry, x, y, beta)
        if ik.status != Status.OK or ik.joints is None:
            return None
        q = (float(ik.joints[0]), float(ik.joints[1]), float(ik.joints[2]))
        for i in range(3):
            if not self._lower[i] <= q[i] <= self._upper[i]:
                return None
        return q

    def _joint_rows(self, x: float, y: float, b: float, k: float) -> list[tuple[float, float, float]] | None:
        """Rows of d(rho)/d(x, y, s) with s = k beta (J^-1 = B^-1 A), cached: the Jacobian costs
        ~30 us and changes little over a few millimetres, so it is refreshed only when the pose
        moved more than _JACOBIAN_REFRESH_M (scaled) or k changed. None where it is undefined."""
        cache = self._jac_cache
        if cache is not None:
            cx, cy, cb, ck, rows = cache
            if ck == k and (x - cx) ** 2 + (y - cy) ** 2 + (k * (b - cb)) ** 2 <= _JACOBIAN_REFRESH_M ** 2:
                return rows
        jac = jacobians(self.geometry, x, y, b)
        if jac is None:
            self._jac_cache = None
            return None
        a_rows = jac.A.tolist()
        b_diag = jac.B.diagonal().tolist()
        new_rows: list[tuple[float, float, float]] = []
        for i in range(3):
            bi = b_diag[i]
            if bi == 0.0 or not math.isfinite(bi):
                self._jac_cache = None
                return None
            new_rows.append((a_rows[i][0] / bi, a_rows[i][1] / bi, a_rows[i][2] / (bi * k)))
        self._jac_cache = (x, y, b, k, new_rows)
        return new_rows

    def _joint_caps(self, x: float, y: float, b: float, k: float,
                    ux: float, uy: float, ub: float) -> tuple[float, float]:
        """(speed cap, acceleration cap) in scaled space from the joint limits at this pose:
        rho_dot = J^-1 X_dot with X_dot = (x_dot, y_dot, s_dot / k), along the direction of motion
        u (the acceleration of a straight move is along u; the part of a blend across u and the
        change of J are caught by the post-step check, _joint_step_fraction)."""
        rows = self._joint_rows(x, y, b, k)
        if rows is None:
            return 0.0, self.config.max_accel
        speed_cap = math.inf
        accel_cap = math.inf
        for i in range(3):
            r0, r1, r2 = rows[i]
            gain = abs(r0 * ux + r1 * uy + r2 * ub)
            if gain > 0.0:
                speed_cap = min(speed_cap, _JOINT_LIMIT_USE * self._vmax[i] / gain)
                accel_cap = min(accel_cap, _JOINT_LIMIT_USE * self._amax[i] / gain)
        return speed_cap, accel_cap

    def _joint_step_fraction(self, joints: Vec3) -> float:
        """Largest fraction f in [0, 1] of this step that keeps every joint velocity and (as far as
        possible) acceleration within limits, the joints being linear over one period."""
        dt = self.config.period_s
        lo, hi = 0.0, 1.0
        for i in range(3):
            c = (joints[i] - self._joints[i]) / dt  # joint velocity of the full step
            p = self._jvel[i]
            vmax, dvmax = self._vmax[i], self._amax[i] * dt
            if c == 0.0:
                continue
            hi = min(hi, vmax / abs(c))
            f1, f2 = (p - dvmax) / c, (p + dvmax) / c
            lo = max(lo, min(f1, f2))
            hi = min(hi, max(f1, f2))
        if hi >= 1.0 and lo <= 1.0:
            return 1.0
        if lo <= hi:
            return max(0.0, hi)
        # Incompatible (a joint must brake harder than allowed): prefer the velocity bound.
        return max(0.0, min(hi, 1.0))

    def _refuse_step(self, x: float, y: float, beta: float) -> LimiterStep:
        ik = inverse_kinematics(self.geometry, x, y, beta)
        if ik.status == Status.OK:
            status = CommandStatus.REFUSED_JOINT_LIMIT
            reason = f"next pose ({x:.5g}, {y:.5g}, {beta:.5g}) needs joints beyond travel; holding"
        elif ik.status == Status.SINGULAR:
            status = CommandStatus.REFUSED_SINGULARITY
            reason = f"next pose ({x:.5g}, {y:.5g}, {beta:.5g}) is singular ({ik.reason}); holding"
        elif ik.status == Status.OUT_OF_LIMITS:
            status = CommandStatus.REFUSED_JOINT_LIMIT
            reason = f"next pose ({x:.5g}, {y:.5g}, {beta:.5g}): {ik.reason}; holding"
        else:
            status = CommandStatus.REFUSED_UNREACHABLE
            reason = f"next pose ({x:.5g}, {y:.5g}, {beta:.5g}) is unreachable ({ik.reason}); holding"
        dt = self.config.period_s
        self._jacc = (-self._jvel[0] / dt, -self._jvel[1] / dt, -self._jvel[2] / dt)
        self._jvel = (0.0, 0.0, 0.0)
        self._vel = [0.0, 0.0, 0.0]
        self._goal = None
        self._path = []
        self._path_index = -1
        self._status, self._reason = status, reason
        return self._emit(status, reason)

    def _emit(self, status: CommandStatus, reason: str) -> LimiterStep:
        if status == CommandStatus.OK and self._status != CommandStatus.OK:
            # A refusal that made the limiter hold stays reported until the next command.
            status, reason = self._status, self._reason
        goal = self._goal
        arrived = (goal is not None and not self._path and self._dwell_until is None
                   and self._vel == [0.0, 0.0, 0.0]
                   and self._distance_to(goal) <= self.config.arrival_tolerance)
        return LimiterStep(
            t=self._t,
            pose=(self._pose[0], self._pose[1], self._pose[2]),
            velocity=(self._vel[0], self._vel[1], self._vel[2]),
            joints=self._joints,
            joint_velocities=self._jvel,
            joint_accelerations=self._jacc,
            arrived=arrived,
            status=status,
            reason=reason,
            waypoint_index=self._path_index,
        )


def waypoints_from_program(steps: Sequence[ProgramStep], config: LimiterConfig,
                           start_pose: Vec3) -> list[Waypoint]:
    """Limiter waypoints of a parsed part program: a feed move keeps its feed (0 = default), a
    rapid runs at config.max_feed, a dwell becomes the dwell_s of the waypoint before it (of a
    waypoint at start_pose when the program starts with a dwell). The path mode is kept: a step
    that does not blend (G61) is an exact stop (blend_tolerance 0), a blended one keeps its G64 P
    tolerance (None: config.blend_tolerance); a pause (M0/M1: the limiter has no user to wait for)
    is an exact stop at the waypoint before it. No times: each waypoint is executed as soon as the
    previous one is reached (time_from_start_s = 0)."""
    waypoints: list[Waypoint] = []
    for step in steps:
        if step.kind == "dwell":
            if waypoints:
                last = waypoints[-1]
                waypoints[-1] = replace(last, dwell_s=last.dwell_s + step.dwell_s)
            else:
                waypoints.append(Waypoint(0.0, *start_pose, feed=0.0, dwell_s=step.dwell_s))
            continue
        if step.kind == "pause":
            if waypoints:
                waypoints[-1] = replace(waypoints[-1], blend_tolerance=0.0)
            continue
        feed = config.max_feed if step.kind == "rapid" else step.feed
        tolerance = step.blend_tolerance if step.blend else 0.0
        waypoints.append(Waypoint(0.0, step.x, step.y, step.beta, feed=feed, blend_tolerance=tolerance))
    return waypoints
