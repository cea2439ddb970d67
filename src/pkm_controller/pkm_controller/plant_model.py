"""Simulated plant, ROS-free: three prismatic servo axes plus the mechanism.

Each axis (`ServoAxis`) is a position loop around a velocity drive:
  v_target = v_ff + position_gain * (p_ref - p), the feedback part bounded by
  sqrt(max_acceleration * |p_ref - p|) (so a step does not overshoot through the acceleration
  limit), the sum clamped to +-max_velocity;
  the drive follows v_target with a first-order lag (time constant drive_lag_s), its rate of
  change clamped to +-max_acceleration; p integrates v and stops hard at the travel ends.
  p_ref is the last commanded position extrapolated with the commanded velocity (for at most
  command_timeout_s), so a 500 Hz command stream drives a 1 kHz servo smoothly.
Measured positions are quantised to encoder_resolution, plus Gaussian noise if injected.

Safety behaviour, after LinuxCNC and ros2_control's mock hardware:
- a following error |p_ref - p_measured| beyond following_error_limit latches a fault naming the
  axis; a faulted plant brings every axis to a controlled stop (max deceleration) and holds;
- commands older than command_timeout_s (or none yet) bring the axes to a controlled stop and
  hold (`stopping`); fresh commands resume tracking;
- a stop request (`request_stop`: the scheduler's, when the controller is in fault) brings the
  axes to a controlled stop too and ignores commands until it is withdrawn;
- travel limits are hard stops: an axis never leaves [lower, upper]; a command beyond them is
  clamped and latches the fault "axis rhoN commanded beyond travel";
- fault injection: lost feedback (measured state frozen, feedback_valid False), a stuck axis
  (does not move whatever the command, so its following error grows), encoder noise.
Efforts are the actuator forces balancing the tool load through the Jacobian transpose:
tau = J^T f with (x_dot, y_dot, beta_dot) = J rho_dot, so f . t_dot = tau . rho_dot (virtual work).
Times are seconds on the caller's clock (the node passes its ROS time).
"""

from __future__ import annotations

import functools
import math
import random
from dataclasses import dataclass, field, replace
from typing import Any

from pkm_controller import errors
from pkm_controller.kinematics import (
    JOINT_NAMES,
    Geometry,
    LastCall,
    Status,
    Vec3,
    direct_kinematics,
    jacobians,
)
from pkm_controller.safety import MessageEnum

# Velocity below which a stopping axis counts as stopped (m/s).
_STOPPED_VELOCITY = 1e-9
# At most this many sub-steps per step() call; a longer gap (a descheduled node) is integrated
# with the last sub-step stretched, which the stopping logic makes harmless (s / period).
_MAX_SUBSTEPS = 1000
# Pose change (m, rad) below which the efforts of the last Jacobian are reused.
_EFFORT_REFRESH = 1e-3


class PlantFault(MessageEnum):
    """What faulted the plant; same values as the FAULT_* constants of PlantState.msg."""

    NONE = 0
    FOLLOWING_ERROR = 1
    BEYOND_TRAVEL = 2
    FEEDBACK_LOST = 3


def _require(condition: bool, message: str) -> None:
    if not condition:
        raise errors.ConfigError(message)


def _finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


@dataclass(frozen=True)
class AxisConfig:
    """One prismatic servo axis.

    name; position_gain (1/s); max_velocity (m/s); max_acceleration (m/s^2); drive_lag_s (s,
    first-order lag of the velocity loop, 0 = none); encoder_resolution (m, 0 = exact);
    lower, upper (travel, m); following_error_limit (m).
    """

    name: str
    max_velocity: float
    max_acceleration: float
    lower: float
    upper: float
    position_gain: float = 200.0
    drive_lag_s: float = 0.005
    encoder_resolution: float = 1e-6
    following_error_limit: float = 0.005

    def __post_init__(self) -> None:
        _require(bool(self.name), "axis name must not be empty")
        _require(_finite(self.max_velocity, self.max_acceleration, self.lower, self.upper,
                         self.position_gain, self.drive_lag_s, self.encoder_resolution,
                         self.following_error_limit), f"axis {self.name}: every number must be finite")
        _require(self.lower < self.upper,
                 f"axis {self.name}: need lower < upper, got {self.lower}, {self.upper}")
        for attr in ("max_velocity", "max_acceleration", "position_gain", "following_error_limit"):
            _require(getattr(self, attr) > 0.0, f"axis {self.name}: {attr} must be > 0")
        for attr in ("drive_lag_s", "encoder_resolution"):
            _require(getattr(self, attr) >= 0.0, f"axis {self.name}: {attr} must be >= 0")


@dataclass(frozen=True)
class FaultInjection:
    """Injected faults: lost_feedback (the measured state freezes, feedback_valid False);
    stuck_axis (index 0..2 of an axis that does not move, -1 none); noise_std (m, Gaussian noise
    on the measured positions); seed (of the noise)."""

    lost_feedback: bool = False
    stuck_axis: int = -1
    noise_std: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        _require(self.stuck_axis in (-1, 0, 1, 2), f"stuck_axis must be -1, 0, 1 or 2, got {self.stuck_axis}")
        _require(_finite(self.noise_std) and self.noise_std >= 0.0,
                 f"noise_std must be a finite number >= 0 m, got {self.noise_std}")


@dataclass(frozen=True)
class PlantConfig:
    """The plant: axes (rho1, rho2, rho3), servo period_s (s), command_timeout_s (s),
    tool_load (fx N, fy N, torque about j N m) and the injected faults."""

    axes: tuple[AxisConfig, AxisConfig, AxisConfig]
    period_s: float = 0.001
    command_timeout_s: float = 0.1
    tool_load: Vec3 = (0.0, 0.0, 0.0)
    faults: FaultInjection = field(default_factory=FaultInjection)

    def __post_init__(self) -> None:
        _require(len(self.axes) == 3, f"need 3 axes, got {len(self.axes)}")
        _require(_finite(self.period_s) and self.period_s > 0.0,
                 f"period_s must be > 0 s, got {self.period_s}")
        _require(_finite(self.command_timeout_s) and self.command_timeout_s > 0.0,
                 f"command_timeout_s must be > 0 s, got {self.command_timeout_s}")
        _require(len(self.tool_load) == 3 and _finite(*self.tool_load),
                 f"tool_load must be three finite numbers (N, N, N m), got {self.tool_load}")

    @staticmethod
    def from_geometry(geometry: Geometry, **overrides: Any) -> PlantConfig:
        """Axes from geometry.joint_limits (travel, velocity, acceleration). Overrides: any
        PlantConfig field (period_s, command_timeout_s, tool_load, faults), and any AxisConfig
        field except name and travel (position_gain, drive_lag_s, encoder_resolution,
        following_error_limit, max_velocity, max_acceleration) applied to all three axes."""
        if geometry.joint_limits is None:
            raise errors.ConfigError(f"machine '{geometry.name}' has no joint limits to build a plant from")
        axis_fields = {"position_gain", "drive_lag_s", "encoder_resolution", "following_error_limit",
                       "max_velocity", "max_acceleration"}
        plant_fields = {"period_s", "command_timeout_s", "tool_load", "faults"}
        unknown = set(overrides) - axis_fields - plant_fields
        if unknown:
            raise errors.ConfigError(f"unknown plant parameter(s): {', '.join(sorted(unknown))}")
        axis_over = {k: v for k, v in overrides.items() if k in axis_fields}
        axes = []
        for name, limits in zip(JOINT_NAMES, geometry.joint_limits.axes, strict=True):
            base = AxisConfig(name=name, max_velocity=limits.velocity, max_acceleration=limits.acceleration,
                              lower=limits.lower, upper=limits.upper)
            axes.append(replace(base, **axis_over))
        plant_over = {k: v for k, v in overrides.items() if k in plant_fields}
        if "tool_load" in plant_over:
            plant_over["tool_load"] = tuple(float(v) for v in plant_over["tool_load"])
        return PlantConfig(axes=(axes[0], axes[1], axes[2]), **plant_over)


@dataclass(frozen=True)
class PlantState:
    """What the plant reports after a step.

    t (s); positions (m, measured: quantised, with noise; frozen when feedback is lost);
    velocities (m/s, measured); efforts (N, actuator forces balancing tool_load, tau = J^T f; NaN
    where the Jacobian is undefined); following_errors (m, p_ref - p_measured); faults (latched
    (axis name, reason) pairs); pose (m, m, rad) by direct kinematics of the measured positions
    (None when it fails) and pose_status / pose_reason of that DK; stopping (no fresh command:
    controlled stop or hold); feedback_valid (False when feedback is lost); true_positions (m,
    the simulation's ground truth, for tests and benchmarks).
    """

    t: float
    positions: Vec3
    velocities: Vec3
    efforts: Vec3
    following_errors: Vec3
    faults: tuple[tuple[str, str], ...]
    pose: Vec3 | None
    pose_status: Status
    pose_reason: str
    stopping: bool
    feedback_valid: bool
    true_positions: Vec3


class ServoAxis:
    """One axis: position loop, lagged velocity drive, acceleration limit, travel hard stops."""

    def __init__(self, config: AxisConfig, position: float) -> None:
        self.config = config
        self.position = min(config.upper, max(config.lower, position))
        self.velocity = 0.0
        self.stuck = False

    def track(self, p_ref: float, v_ff: float, dt: float) -> None:
        """Follow the reference for dt seconds."""
        cfg = self.config
        error = p_ref - self.position
        v_fb = cfg.position_gain * error
        # Braking-aware loop: never ask for more speed toward the target than the axis can shed
        # over the remaining error (half the acceleration, the lag takes the rest), so that a
        # large step does not overshoot through the acceleration limit.
        v_stop = math.sqrt(cfg.max_acceleration * abs(error))
        v_fb = min(v_stop, max(-v_stop, v_fb))
        v_target = min(cfg.max_velocity, max(-cfg.max_velocity, v_ff + v_fb))
        if cfg.drive_lag_s > 0.0:
            # Exact discretisation of the first-order lag, then the acceleration clamp.
            alpha = 1.0 - math.exp(-dt / cfg.drive_lag_s)
            dv = alpha * (v_target - self.velocity)
        else:
            dv = v_target - self.velocity
        self._apply(dv, dt)

    def brake(self, dt: float) -> None:
        """Controlled stop: decelerate at max_acceleration to rest, then hold."""
        self._apply(-self.velocity, dt)
        if abs(self.velocity) < _STOPPED_VELOCITY:
            self.velocity = 0.0

    def _apply(self, dv: float, dt: float) -> None:
        cfg = self.config
        dv_max = cfg.max_acceleration * dt
        dv = min(dv_max, max(-dv_max, dv))
        if self.stuck:
            self.velocity = 0.0
            return
        self.velocity += dv
        self.position += self.velocity * dt
        if self.position <= cfg.lower:
            self.position = cfg.lower
            self.velocity = max(0.0, self.velocity)
        elif self.position >= cfg.upper:
            self.position = cfg.upper
            self.velocity = min(0.0, self.velocity)


class PlantModel:
    """The simulated machine: three servo axes plus the mechanism (see the module docstring)."""

    def __init__(self, config: PlantConfig, geometry: Geometry, initial_positions: Vec3) -> None:
        if not (len(initial_positions) == 3 and _finite(*initial_positions)):
            raise errors.InputError(
                f"initial positions must be three finite numbers (m), got {initial_positions}")
        self.config = config
        self.geometry = geometry
        self.axes = [ServoAxis(a, float(p)) for a, p in zip(config.axes, initial_positions, strict=True)]
        self._rng = random.Random(config.faults.seed)
        self._t: float | None = None
        self._cmd_pos: list[float] = [a.position for a in self.axes]
        self._cmd_vel: list[float] = [0.0, 0.0, 0.0]
        self._cmd_t: float | None = None
        self._faults: dict[str, str] = {}
        self._fault_kinds: dict[str, PlantFault] = {}
        self._stop_requested = False
        self._frozen: tuple[Vec3, Vec3] | None = None
        self._last_ferr: Vec3 = (0.0, 0.0, 0.0)
        self._effort_cache: tuple[Vec3, Vec3, Vec3] | None = None
        self._measured_fk = LastCall(functools.partial(direct_kinematics, geometry))  # the same at rest
        self._fault_injection = config.faults
        self.set_faults(config.faults)
        # The first reading: quantised, without noise (the encoder's power-up value).
        quantised = []
        for axis in self.axes:
            res = axis.config.encoder_resolution
            quantised.append(round(axis.position / res) * res if res > 0.0 else axis.position)
        self._last_measured: Vec3 = (quantised[0], quantised[1], quantised[2])
        if config.faults.lost_feedback:
            self._frozen = (self._last_measured, (0.0, 0.0, 0.0))

    # ---- inputs ------------------------------------------------------------------------------

    def set_faults(self, faults: FaultInjection) -> None:
        """Change the injected faults at run time (the node's parameter callback)."""
        if faults.seed != self._fault_injection.seed:
            self._rng = random.Random(faults.seed)
        self._fault_injection = faults
        for i, axis in enumerate(self.axes):
            axis.stuck = faults.stuck_axis == i
        if not faults.lost_feedback:
            self._frozen = None

    def set_tool_load(self, tool_load: Vec3) -> None:
        """Change the tool load (fx N, fy N, torque about j N m)."""
        if not (len(tool_load) == 3 and _finite(*tool_load)):
            raise errors.InputError(f"tool_load must be three finite numbers, got {tool_load}")
        self.config = replace(self.config, tool_load=(float(tool_load[0]), float(tool_load[1]),
                                                      float(tool_load[2])))

    def command(self, positions: Vec3, velocities: Vec3 | None, t: float) -> None:
        """A joint command received at time t (s): positions (m) and velocity feed-forward (m/s;
        None = 0). Non-finite values are ignored (the last good command stays) and count as no
        command. A position beyond travel is clamped and latches a fault naming the axis."""
        vel = velocities if velocities is not None else (0.0, 0.0, 0.0)
        if not (len(positions) == 3 and len(vel) == 3 and _finite(*positions, *vel, t)):
            return
        for i, axis in enumerate(self.axes):
            cfg = axis.config
            p = float(positions[i])
            if p < cfg.lower or p > cfg.upper:
                self._fault_kinds.setdefault(cfg.name, PlantFault.BEYOND_TRAVEL)
                self._faults.setdefault(
                    cfg.name, f"axis {cfg.name} commanded beyond travel: {p:.6g} m outside "
                    f"[{cfg.lower:.6g}, {cfg.upper:.6g}] m")
                p = min(cfg.upper, max(cfg.lower, p))
            self._cmd_pos[i] = p
            self._cmd_vel[i] = float(vel[i])
        self._cmd_t = t

    def request_stop(self, stop: bool) -> None:
        """stop True: decelerate every axis to rest at its acceleration limit and hold, whatever
        the commands (the controller is in fault); False: track fresh commands again."""
        self._stop_requested = bool(stop)

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested

    def reset_faults(self) -> tuple[bool, str]:
        """Clear the latched faults if every following error is back within its bound and every
        command is within travel; returns (success, message)."""
        if not self._faults:
            return True, "no faults latched"
        for i, axis in enumerate(self.axes):
            cfg = axis.config
            ferr = self._cmd_pos[i] - self._measured_now()[i]
            if abs(ferr) > cfg.following_error_limit:
                return False, (f"axis {cfg.name}: following error {ferr * 1e3:.3f} mm still beyond "
                               f"its bound {cfg.following_error_limit * 1e3:.3f} mm")
        cleared = "; ".join(f"{name}: {reason}" for name, reason in self._faults.items())
        self._faults.clear()
        self._fault_kinds.clear()
        return True, f"cleared: {cleared}"

    # ---- state -------------------------------------------------------------------------------

    @property
    def faulted(self) -> bool:
        return bool(self._faults)

    @property
    def faults(self) -> tuple[tuple[str, str], ...]:
        return tuple(self._faults.items())

    @property
    def first_fault_kind(self) -> PlantFault:
        """The kind of the first fault latched (NONE without one)."""
        return next(iter(self._fault_kinds.values()), PlantFault.NONE)

    def _commands_fresh(self, t: float) -> bool:
        return self._cmd_t is not None and t - self._cmd_t <= self.config.command_timeout_s

    def _measured_now(self) -> Vec3:
        if self._frozen is not None:
            return self._frozen[0]
        return self._last_measured

    def _reference(self, i: int, t: float) -> tuple[float, float]:
        """(p_ref, v_ff) of axis i at time t: the command extrapolated by its velocity, within
        travel."""
        cfg = self.axes[i].config
        if self._cmd_t is None:
            return self._cmd_pos[i], 0.0
        age = min(max(0.0, t - self._cmd_t), self.config.command_timeout_s)
        p_ref = self._cmd_pos[i] + self._cmd_vel[i] * age
        return min(cfg.upper, max(cfg.lower, p_ref)), self._cmd_vel[i]

    def step(self, t: float) -> PlantState:
        """Integrate from the last step time to t (s) in sub-steps of period_s; the first call
        only sets the clock. Returns the measured state at t."""
        if not _finite(t):
            raise errors.InputError(f"plant step time must be finite, got {t}")
        if self._t is None:
            self._t = t
        period = self.config.period_s
        remaining = t - self._t
        substeps = 0
        while remaining > 1e-12 and substeps < _MAX_SUBSTEPS:
            dt = min(period, remaining) if substeps < _MAX_SUBSTEPS - 1 else remaining
            self._substep(self._t + dt, dt)
            self._t += dt
            remaining = t - self._t
            substeps += 1
        self._t = max(self._t, t)
        return self._state(t)

    def _substep(self, t: float, dt: float) -> None:
        fresh = self._commands_fresh(t)
        stop = self.faulted or not fresh or self._stop_requested
        for i, axis in enumerate(self.axes):
            if stop:
                axis.brake(dt)
            else:
                p_ref, v_ff = self._reference(i, t)
                axis.track(p_ref, v_ff, dt)
        measured = self._measure()
        ferr = []
        for i, axis in enumerate(self.axes):
            p_ref, _ = self._reference(i, t)
            e = p_ref - measured[i]
            ferr.append(e)
            cfg = axis.config
            # While stopping the command is not tracked, so its following error is not a fault.
            if not stop and abs(e) > cfg.following_error_limit:
                self._fault_kinds.setdefault(cfg.name, PlantFault.FOLLOWING_ERROR)
                self._faults.setdefault(
                    cfg.name, f"axis {cfg.name}: following error {e * 1e3:.3f} mm beyond its bound "
                    f"{cfg.following_error_limit * 1e3:.3f} mm")
        self._last_ferr = (ferr[0], ferr[1], ferr[2])

    def _measure(self) -> Vec3:
        """Encoder reading of the true positions (quantised, noisy), or frozen on lost feedback."""
        faults = self._fault_injection
        out = []
        for axis in self.axes:
            p = axis.position
            if faults.noise_std > 0.0:
                p += self._rng.gauss(0.0, faults.noise_std)
            res = axis.config.encoder_resolution
            if res > 0.0:
                p = round(p / res) * res
            out.append(p)
        measured = (out[0], out[1], out[2])
        if faults.lost_feedback:
            if self._frozen is None:
                self._frozen = (self._last_measured, (0.0, 0.0, 0.0))
            return self._frozen[0]
        self._last_measured = measured
        return measured

    def _state(self, t: float) -> PlantState:
        if self._frozen is not None:
            positions, velocities = self._frozen
            feedback_valid = False
        else:
            positions = self._last_measured
            velocities = (self.axes[0].velocity, self.axes[1].velocity, self.axes[2].velocity)
            feedback_valid = True
        fk = self._measured_fk(positions[0], positions[1], positions[2])
        efforts: Vec3 = (math.nan, math.nan, math.nan)
        if fk.pose is not None:
            efforts = self._efforts(fk.pose)
        true_positions = (self.axes[0].position, self.axes[1].position, self.axes[2].position)
        return PlantState(
            t=t, positions=positions, velocities=velocities, efforts=efforts,
            following_errors=self._last_ferr, faults=self.faults, pose=fk.pose,
            pose_status=fk.status, pose_reason=fk.reason,
            stopping=self.faulted or self._stop_requested or not self._commands_fresh(t),
            feedback_valid=feedback_valid,
            true_positions=true_positions)

    def _efforts(self, pose: Vec3) -> Vec3:
        """tau = J^T f (N) at pose, f = tool_load; zero load costs nothing. The Jacobian costs
        several IKs, so tau is reused while the pose stays within _EFFORT_REFRESH of the pose it
        was computed at (J changes by ~1e-3 relative over 1 mm)."""
        load = self.config.tool_load
        fx, fy, torque = load
        if fx == 0.0 and fy == 0.0 and torque == 0.0:
            return (0.0, 0.0, 0.0)
        cache = self._effort_cache
        if cache is not None and cache[1] == load and max(
                abs(a - b) for a, b in zip(cache[0], pose, strict=True)) <= _EFFORT_REFRESH:
            return cache[2]
        jac = jacobians(self.geometry, pose[0], pose[1], pose[2])
        if jac is None:
            return (math.nan, math.nan, math.nan)
        j = jac.J.tolist()
        tau = [j[0][i] * fx + j[1][i] * fy + j[2][i] * torque for i in range(3)]
        efforts = (tau[0], tau[1], tau[2])
        self._effort_cache = (pose, load, efforts)
        return efforts
