"""Kinematics of the Chablat-Wenger-Majou 3-dof PKM: IK, DK, Jacobians and singularity margins.

The model is docs/kinematics.md (the spec, relative to the repository root). This
module imports only numpy and the standard library (plus the project's own `errors`).

Frame `pkm_base`: origin at the isotropic point S, x = e1, y = e2, z = e3. SI units and radians:
pose X = (x, y, beta) in (m, m, rad), joints q = (rho1, rho2, rho3) in m.

Two paths with the same results (agreement to 1e-12):
- a scalar path on `math` (no numpy) for the control loop: `inverse_kinematics`,
  `direct_kinematics`, `margins`;
- a vectorised numpy path over arrays of poses for maps and sweeps: `inverse_kinematics_vec`,
  `margins_vec`, `translational_lambdas_vec`, `leg3_margins_vec`.

Failure is data: an unreachable, singular or out-of-limits outcome is a result with a `Status` and
a human reason, never an exception and never NaN with status OK. Only invalid configuration
(a bad `Geometry` or `Thresholds`) raises `errors.ConfigError`.

Choices the spec leaves open (written down here, kept everywhere):
- Singularity tolerance: a configuration is SINGULAR when a normalised singularity measure falls
  below `Thresholds.singular_tolerance` (default 1e-6): |det A| / L^2 (parallel singularity of the
  translational stage), (p - a_i).e_i / L (serial singularity of leg i), m_a (serial singularity
  of leg 3) or m_b (parallel singularity of leg 3). A negative m_b (leg 3 beyond its parallel
  singularity, the other assembly mode) is also SINGULAR. A negative det A is NOT flagged: the
  IK of the working mode is defined there; the lambda band (safety.py) keeps the machine out.
- lambda_2 is +inf where det A = 0 exactly (lambda_1 stays finite there: lambda_1 = s1 s2 /
  sigma_max(adj(A) B)). Unreachable poses give NaN margins in the vectorised path and `None` in
  the scalar path.
- IK/FK do not check the workspace square (safety.py does) but check joint travel when the
  geometry has joint limits (OUT_OF_LIMITS). Status precedence when several apply:
  non_finite > unreachable > singular > out_of_limits.
- DK of beta returns beta in (-pi, pi].
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Generic, TypeVar

import numpy as np
import numpy.typing as npt

from pkm_controller.errors import ConfigError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int8]

JOINT_NAMES: tuple[str, str, str] = ("rho1", "rho2", "rho3")
"""The three prismatic actuators, in the joint order of every joint vector of the project (m);
the names of the joints on every topic (`topics.JOINT_NAMES` is this tuple)."""

Vec3 = tuple[float, float, float]
"""Three floats in one of the machine's two orders: a pose (x m, y m, beta rad) or its rate, or a
joint vector (rho1, rho2, rho3: positions m, velocities m/s, efforts N, following errors m).
The one alias of the project for both; the field or argument name says which it is."""


# --------------------------------------------------------------------------------------------
# Status
# --------------------------------------------------------------------------------------------

class Status(StrEnum):
    """Outcome of a kinematic (or safety) computation; the value is the JSON string."""

    OK = "ok"
    UNREACHABLE = "unreachable"
    SINGULAR = "singular"
    OUT_OF_LIMITS = "out_of_limits"
    OUTSIDE_WORKSPACE = "outside_workspace"
    NON_FINITE = "non_finite"

    @property
    def code(self) -> int:
        """Integer code of this status, as in the status arrays of the vectorised path."""
        return STATUS_CODES[self]

    @staticmethod
    def from_code(code: int) -> Status:
        """The status of an integer code of the vectorised path."""
        return _STATUS_BY_CODE[int(code)]


STATUS_CODES: dict[Status, int] = {
    Status.OK: 0,
    Status.UNREACHABLE: 1,
    Status.SINGULAR: 2,
    Status.OUT_OF_LIMITS: 3,
    Status.OUTSIDE_WORKSPACE: 4,
    Status.NON_FINITE: 5,
}
_STATUS_BY_CODE = {code: status for status, code in STATUS_CODES.items()}


# --------------------------------------------------------------------------------------------
# Configuration types
# --------------------------------------------------------------------------------------------

def _require_finite(owner: str, **values: float) -> None:
    for field, value in values.items():
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise ConfigError(f"{owner}.{field} = {value!r}: must be a finite number")


@dataclass(frozen=True, slots=True)
class Thresholds:
    """Prescribed bounds of the margins (the paper's defaults), and the safety layer's levels on
    the combined margin; all dimensionless. The machine file's `thresholds` (machine.py).

    lambda_min, lambda_max: band of the velocity amplification factors (paper 3.3).
    leg3_min: lower bound of m_a and m_b (0.2 = sin 11.5 deg, paper eq. 4).
    singular_tolerance: a normalised singularity measure below this is reported SINGULAR
    (default 1e-6; far below every prescribed bound, it marks only the singularity itself, not
    the approach to it, which is the safety layer's business).
    decelerate_threshold, halt_threshold, leaving_multiplier: the levels of the combined margin
    (safety.combined_margin: 1 at S, 0 on the edge of the band above) at which approaching motion
    slows and halts, and the factor of the relaxed threshold when leaving (MoveIt Servo's three
    thresholds). The controller and the watchdog both apply them, so they are the machine's, in
    one place; their rules are safety.WatchdogConfig's (machine.watchdog_config builds it).
    """

    lambda_min: float = 1.0 / 3.0
    lambda_max: float = 3.0
    leg3_min: float = 0.2
    singular_tolerance: float = 1e-6
    decelerate_threshold: float = 0.15
    halt_threshold: float = 0.03
    leaving_multiplier: float = 1.5

    def __post_init__(self) -> None:
        _require_finite("Thresholds", lambda_min=self.lambda_min, lambda_max=self.lambda_max,
                        leg3_min=self.leg3_min, singular_tolerance=self.singular_tolerance,
                        decelerate_threshold=self.decelerate_threshold,
                        halt_threshold=self.halt_threshold, leaving_multiplier=self.leaving_multiplier)
        if not 0.0 < self.lambda_min < 1.0 < self.lambda_max:
            raise ConfigError(f"Thresholds: need 0 < lambda_min < 1 < lambda_max, got "
                              f"lambda_min = {self.lambda_min!r}, lambda_max = {self.lambda_max!r}")
        if not 0.0 < self.singular_tolerance < self.leg3_min < 1.0:
            raise ConfigError(f"Thresholds: need 0 < singular_tolerance < leg3_min < 1, got "
                              f"singular_tolerance = {self.singular_tolerance!r}, "
                              f"leg3_min = {self.leg3_min!r}")


@dataclass(frozen=True)
class SafetyLimits:
    """The machine's protective timeouts and following-error limits: the machine file's `safety`.

    They guard the machine, so, like LinuxCNC's INI limits, they have one place (the machine
    file) and no client can change them on a running machine: the nodes show them as read-only
    parameters (parameters.py). Times in s, lengths in m.

    command_timeout_s: the controller refuses a setpoint or trajectory stamped longer ago.
    feedback_timeout_s: joint-state silence after which the controller holds (and, during a motion,
        latches a halt): 0.5 s, since a loaded 2-core host stalls a node for 0.2-0.4 s and a
        0.2 s bound latched halts in ordinary moves.
    watchdog_timeout_s: watchdog silence after which the controller halts (require_watchdog).
    require_watchdog: halt when no watchdog verdict arrives within watchdog_timeout_s.
    following_error_limit: the controller's backstop: feedback vs the reference in force at the
        feedback's stamp, per joint.
    watchdog_stale_timeout_s: input silence after which the watchdog reports STALE_INPUT.
    plant_command_timeout_s: commands older than this bring the plant's axes to a controlled stop
        (0.2 s: a loaded 2-core host deschedules a Python node for ~0.1 s).
    plant_following_error_limit: following error that faults a plant axis (30 mm rides out
        ~60 ms scheduling stalls at the demo's 0.5 m/s; 10 mm faulted a demo run).
    """

    command_timeout_s: float = 0.5
    feedback_timeout_s: float = 0.5
    watchdog_timeout_s: float = 0.5
    require_watchdog: bool = True
    following_error_limit: float = 0.05
    watchdog_stale_timeout_s: float = 0.5
    plant_command_timeout_s: float = 0.2
    plant_following_error_limit: float = 0.03

    def __post_init__(self) -> None:
        numbers = {name: getattr(self, name) for name in self.__dataclass_fields__
                   if name != "require_watchdog"}
        for name, value in numbers.items():
            if isinstance(value, bool) or not isinstance(value, int | float) \
                    or not math.isfinite(value) or value <= 0.0:
                raise ConfigError(f"SafetyLimits.{name} = {value!r}: must be a finite number > 0")
        if not isinstance(self.require_watchdog, bool):
            raise ConfigError(f"SafetyLimits.require_watchdog = {self.require_watchdog!r}: must be "
                              "true or false")


@dataclass(frozen=True, slots=True)
class AxisLimits:
    """Travel and dynamic limits of one prismatic actuator.

    lower, upper: travel (m); velocity (m/s); acceleration (m/s^2); effort (N).
    """

    lower: float
    upper: float
    velocity: float
    acceleration: float
    effort: float

    def __post_init__(self) -> None:
        _require_finite("AxisLimits", lower=self.lower, upper=self.upper, velocity=self.velocity,
                        acceleration=self.acceleration, effort=self.effort)
        if not self.lower < self.upper:
            raise ConfigError(f"AxisLimits: need lower < upper, got lower = {self.lower!r}, "
                              f"upper = {self.upper!r}")
        for field in ("velocity", "acceleration", "effort"):
            if not getattr(self, field) > 0.0:
                raise ConfigError(f"AxisLimits.{field} = {getattr(self, field)!r}: must be > 0")

    def contains(self, value: float) -> bool:
        """True when value (m) is inside the travel [lower, upper]."""
        return self.lower <= value <= self.upper


@dataclass(frozen=True, slots=True)
class JointLimits:
    """Limits of the three actuators, in the joint order (rho1, rho2, rho3)."""

    axes: tuple[AxisLimits, AxisLimits, AxisLimits]

    def __post_init__(self) -> None:
        if len(self.axes) != 3 or not all(isinstance(a, AxisLimits) for a in self.axes):
            raise ConfigError(f"JointLimits.axes = {self.axes!r}: need three AxisLimits")


EDGE_TOLERANCE = 1e-9
"""Points within this distance (m, or rad for beta) of the useful workspace square's edge or of
the beta range's ends count as inside (`Workspace.contains`, `safety.check_pose`), so that a
program that visits the exact corners is not refused by rounding. Absolute, not relative to the
side: the same number serves beta in rad, and 1 nm is far above the rounding of a coordinate of
order 1 m (1e-16 m, a few more after a mm-to-m conversion or a work offset) and far below the
encoder's resolution (1 um)."""


@dataclass(frozen=True, slots=True)
class Workspace:
    """The useful-workspace square: centre (m), side (m), direction of one side from e1 (rad)."""

    center: tuple[float, float]
    side: float
    angle: float

    def __post_init__(self) -> None:
        _require_finite("Workspace", cx=self.center[0], cy=self.center[1], side=self.side,
                        angle=self.angle)
        if not self.side > 0.0:
            raise ConfigError(f"Workspace.side = {self.side!r}: must be > 0")

    def coordinates(self, x: float, y: float) -> tuple[float, float]:
        """(u, v): the point (x, y) (m) in the square's own frame (m), origin at its centre, u
        along the side at `angle` from e1. Inside the square iff |u|, |v| <= side / 2."""
        dx, dy = x - self.center[0], y - self.center[1]
        c, s = math.cos(self.angle), math.sin(self.angle)
        return c * dx + s * dy, -s * dx + c * dy

    def contains(self, x: float, y: float) -> bool:
        """True when the point (x, y) (m) is inside the square or on its boundary (within
        `EDGE_TOLERANCE`, so that the corners computed by `corners()` count as inside)."""
        u, v = self.coordinates(x, y)
        bound = 0.5 * self.side + EDGE_TOLERANCE
        return abs(u) <= bound and abs(v) <= bound

    def corners(self) -> tuple[tuple[float, float], ...]:
        """The four corners (m), counter-clockwise."""
        c = math.cos(self.angle)
        s = math.sin(self.angle)
        half = 0.5 * self.side
        out = []
        for u, v in ((half, half), (-half, half), (-half, -half), (half, -half)):
            out.append((self.center[0] + u * c - v * s, self.center[1] + u * s + v * c))
        return tuple(out)


@dataclass(frozen=True, slots=True)
class Geometry:
    """The machine: leg lengths, rotation axis, placement, thresholds and limits.

    L: length of the two parallelogram legs (m). L1 = |B3 P|, L2 = |A3 B3| (m).
    psi: direction of the tool's rotation axis j from e1 (rad).
    center: centre C of the useful workspace square (m); leg 3's guide passes through
    G = C - L1 n. workspace: the square itself (or None). beta_range: the design's interval of
    beta (rad). joint_limits: travel and dynamics of the actuators, or None (no travel check).
    """

    L: float = 1.0
    L1: float = 1.0
    L2: float = 1.8
    psi: float = math.pi / 4.0
    center: tuple[float, float] = (0.0, 0.0)
    thresholds: Thresholds = Thresholds()
    joint_limits: JointLimits | None = None
    safety: SafetyLimits = SafetyLimits()
    workspace: Workspace | None = None
    beta_range: tuple[float, float] = (-0.8, 0.8)
    name: str = "paper-default"

    def __post_init__(self) -> None:
        _require_finite("Geometry", L=self.L, L1=self.L1, L2=self.L2, psi=self.psi)
        if len(self.center) != 2:
            raise ConfigError(f"Geometry.center = {self.center!r}: need (cx, cy)")
        _require_finite("Geometry", cx=self.center[0], cy=self.center[1])
        for field in ("L", "L1", "L2"):
            if not getattr(self, field) > 0.0:
                raise ConfigError(f"Geometry.{field} = {getattr(self, field)!r}: must be > 0")
        if len(self.beta_range) != 2:
            raise ConfigError(f"Geometry.beta_range = {self.beta_range!r}: need (low, high)")
        _require_finite("Geometry", beta_low=self.beta_range[0], beta_high=self.beta_range[1])
        if not self.beta_range[0] <= 0.0 <= self.beta_range[1]:
            raise ConfigError(f"Geometry.beta_range = {self.beta_range!r}: must contain 0")
        if not isinstance(self.thresholds, Thresholds):
            raise ConfigError(f"Geometry.thresholds = {self.thresholds!r}: need Thresholds")
        if not isinstance(self.safety, SafetyLimits):
            raise ConfigError(f"Geometry.safety = {self.safety!r}: need SafetyLimits")

    @staticmethod
    def paper_default() -> Geometry:
        """The paper's machine without a file: L = L1 = 1 m, L2 = 1.8 m, psi = pi/4, C = S.

        The workspace square (side 0.5 m at 45 deg around S) and the joint limits are
        provisional, as in the default machine file until `./pkm design export` regenerates it.
        The IK of that square over beta in [-0.8, 0.8] spans rho1, rho2 in [-1.354, -0.646] m and
        rho3 in [-2.517, -0.977] m; the limits add about 0.1 m on each side.
        """
        center = (0.0, 0.0)
        limits = JointLimits((
            AxisLimits(-1.45, -0.55, 0.5, 5.0, 2000.0),
            AxisLimits(-1.45, -0.55, 0.5, 5.0, 2000.0),
            AxisLimits(-2.65, -0.85, 0.5, 5.0, 2000.0),
        ))
        return Geometry(L=1.0, L1=1.0, L2=1.8, psi=math.pi / 4.0, center=center,
                        thresholds=Thresholds(), joint_limits=limits,
                        workspace=Workspace(center, 0.5, math.pi / 4.0),
                        beta_range=(-0.8, 0.8), name="paper-default")


# --------------------------------------------------------------------------------------------
# Margins and results
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class Margins:
    """Singularity margins of one pose (all dimensionless; see the spec).

    lambda_1 <= lambda_2: velocity amplification factors (singular values of J = A^-1 B of the
    translational stage); det_a = det A / L^2; serial_i = (p - a_i).e_i / L; m_a, m_b: serial
    and parallel margins of leg 3.
    """

    lambda_1: float
    lambda_2: float
    det_a: float
    serial_1: float
    serial_2: float
    m_a: float
    m_b: float

    def as_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in MARGIN_NAMES}


@dataclass(frozen=True, slots=True)
class MarginInfo:
    """Name, unit ("1": dimensionless), description and prescribed limit of one margin."""

    name: str
    unit: str
    description: str
    limit: str


MARGIN_INFO: tuple[MarginInfo, ...] = (
    MarginInfo("lambda_1", "1", "smaller velocity amplification factor (singular value of J)",
               "in [lambda_min, lambda_max] (1/3, 3)"),
    MarginInfo("lambda_2", "1", "larger velocity amplification factor (singular value of J)",
               "in [lambda_min, lambda_max] (1/3, 3)"),
    MarginInfo("det_a", "1", "det A / L^2 of the translational stage (parallel singularity at 0)",
               "|det_a| > singular_tolerance"),
    MarginInfo("serial_1", "1", "(p - a1).e1 / L, cosine of leg 1 (serial singularity at 0)",
               "> singular_tolerance"),
    MarginInfo("serial_2", "1", "(p - a2).e2 / L, cosine of leg 2 (serial singularity at 0)",
               "> singular_tolerance"),
    MarginInfo("m_a", "1", "(b3 - a3).e3 / |b3 - a3|, serial margin of leg 3 (paper eq. 4a)",
               "> leg3_min (0.2)"),
    MarginInfo("m_b", "1", "parallel margin of leg 3, (b3-a3).(j x (p-b3)) / norms (paper eq. 4b)",
               "> leg3_min (0.2)"),
)
MARGIN_NAMES: tuple[str, ...] = tuple(info.name for info in MARGIN_INFO)


def margin_bounds(name: str, thresholds: Thresholds) -> tuple[float, float]:
    """Prescribed interval (lower, upper) of one margin under the given thresholds."""
    if name in ("lambda_1", "lambda_2"):
        return (thresholds.lambda_min, thresholds.lambda_max)
    if name in ("m_a", "m_b"):
        return (thresholds.leg3_min, 1.0)
    if name in ("serial_1", "serial_2"):
        return (thresholds.singular_tolerance, 1.0)
    if name == "det_a":
        return (thresholds.singular_tolerance, 1.0)
    raise KeyError(name)


@dataclass(frozen=True, slots=True)
class IKResult:
    """Result of the inverse kinematics: joints (rho1, rho2, rho3) in m, or None if unreachable."""

    status: Status
    reason: str
    joints: Vec3 | None
    margins: Margins | None

    @property
    def ok(self) -> bool:
        return self.status is Status.OK


@dataclass(frozen=True, slots=True)
class FKResult:
    """Result of the direct kinematics: pose (x, y, beta) in (m, m, rad), or None."""

    status: Status
    reason: str
    pose: Vec3 | None
    margins: Margins | None

    @property
    def ok(self) -> bool:
        return self.status is Status.OK


# --------------------------------------------------------------------------------------------
# Scalar path (math only: fast enough for a control loop)
# --------------------------------------------------------------------------------------------

def _translational_lambdas(x: float, y: float, s1: float, s2: float, det: float) -> tuple[float, float]:
    """Singular values of J = A^-1 B = adj(A) B / det A, with s_i = (p - a_i).e_i (m)."""
    # N = adj(A) B = [[s1 s2, -y s2], [-x s1, s1 s2]]; for [[a, b], [c, a]] the singular values
    # are sqrt(a^2 + ((c - b)/2)^2) +- |b + c| / 2 (closed form, no eigen-solver).
    prod = s1 * s2
    half_diff = 0.5 * (y * s2 - x * s1)
    sigma_max = math.sqrt(prod * prod + half_diff * half_diff) + 0.5 * abs(y * s2 + x * s1)
    if sigma_max == 0.0:
        return (math.nan, math.nan)
    # sigma_min(N) = |det N| / sigma_max(N) with det N = s1 s2 det A: lambda_1 stays finite at
    # det A = 0 and has no cancellation.
    lambda_1 = prod / sigma_max
    lambda_2 = sigma_max / abs(det) if det != 0.0 else math.inf
    return (lambda_1, lambda_2)


def _singular_reasons(m: Margins, tol: float) -> list[str]:
    reasons = []
    if abs(m.det_a) < tol:
        reasons.append(f"parallel singularity of the translational stage (legs 1 and 2 colinear): "
                       f"det A / L^2 = {m.det_a:.3g}")
    if m.serial_1 < tol:
        reasons.append(f"serial singularity of leg 1: (p - a1).e1 / L = {m.serial_1:.3g}")
    if m.serial_2 < tol:
        reasons.append(f"serial singularity of leg 2: (p - a2).e2 / L = {m.serial_2:.3g}")
    if m.m_a < tol:
        reasons.append(f"serial singularity of leg 3 (A3B3 perpendicular to e3): m_a = {m.m_a:.3g}")
    if m.m_b < -tol:
        reasons.append(f"leg 3 beyond its parallel singularity (other assembly mode): m_b = {m.m_b:.3g}")
    elif m.m_b < tol:
        reasons.append(f"parallel singularity of leg 3: m_b = {m.m_b:.3g}")
    return reasons


def _limit_reasons(geometry: Geometry, joints: Vec3) -> list[str]:
    limits = geometry.joint_limits
    if limits is None:
        return []
    reasons = []
    for name, value, axis in zip(JOINT_NAMES, joints, limits.axes, strict=True):
        if not axis.lower <= value <= axis.upper:
            reasons.append(f"{name} = {value:.6g} m outside its travel "
                           f"[{axis.lower:.6g}, {axis.upper:.6g}] m")
    return reasons


def _leg3_frame(geometry: Geometry, x: float, y: float) -> tuple[float, float, float, float]:
    """(d_j, d_n, cos psi, sin psi): P - C along j and n (m), for the scalar leg-3 formulas."""
    cos_psi = math.cos(geometry.psi)
    sin_psi = math.sin(geometry.psi)
    dx = x - geometry.center[0]
    dy = y - geometry.center[1]
    return dx * cos_psi + dy * sin_psi, dy * cos_psi - dx * sin_psi, cos_psi, sin_psi


def _leg3_height2(L1: float, L2: float, d_j: float, d_n: float, beta: float
                  ) -> tuple[float, float, float, float]:
    """(q, h^2, cos beta, sin beta) of the spec: q = d_n + L1 (1 - cos beta) (m),
    h^2 = L2^2 - d_j^2 - q^2 (m^2; negative where leg 3 does not assemble)."""
    cos_b = math.cos(beta)
    sin_b = math.sin(beta)
    q = d_n + L1 * (1.0 - cos_b)
    return q, L2 * L2 - d_j * d_j - q * q, cos_b, sin_b


def _ik_core(geometry: Geometry, x: float, y: float, beta: float
             ) -> tuple[Status, str, Vec3 | None, Margins | None]:
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(beta)):
        return (Status.NON_FINITE, f"non-finite pose (x, y, beta) = ({x}, {y}, {beta})", None, None)
    L = geometry.L
    if abs(x) >= L or abs(y) >= L:
        return (Status.UNREACHABLE,
                f"(x, y) = ({x:.6g}, {y:.6g}) m outside the reach |x| < L, |y| < L of the legs "
                f"(L = {L:.6g} m)", None, None)
    s1 = math.sqrt(L * L - y * y)
    s2 = math.sqrt(L * L - x * x)
    rho1 = x - s1
    rho2 = y - s2
    L1 = geometry.L1
    L2 = geometry.L2
    d_j, d_n, _, _ = _leg3_frame(geometry, x, y)
    q, h2, cos_b, sin_b = _leg3_height2(L1, L2, d_j, d_n, beta)
    if h2 < 0.0:
        return (Status.UNREACHABLE,
                f"leg 3 does not assemble at (x, y, beta) = ({x:.6g}, {y:.6g}, {beta:.6g}): "
                f"L2^2 - d_j^2 - q^2 = {h2:.3g} m^2 < 0", None, None)
    h = math.sqrt(h2)
    rho3 = -L1 * sin_b - h
    det = s1 * s2 - x * y
    lambda_1, lambda_2 = _translational_lambdas(x, y, s1, s2, det)
    margins = Margins(lambda_1, lambda_2, det / (L * L), s1 / L, s2 / L, h / L2,
                      (h * cos_b - q * sin_b) / L2)
    joints = (rho1, rho2, rho3)
    tol = geometry.thresholds.singular_tolerance
    # Cheap comparisons first; the reasons are built only when something is wrong (control loop).
    if min(abs(margins.det_a), margins.serial_1, margins.serial_2, margins.m_a, margins.m_b) < tol:
        return (Status.SINGULAR, "; ".join(_singular_reasons(margins, tol)), joints, margins)
    limits = geometry.joint_limits
    if limits is not None:
        ax1, ax2, ax3 = limits.axes
        if not (ax1.lower <= rho1 <= ax1.upper and ax2.lower <= rho2 <= ax2.upper
                and ax3.lower <= rho3 <= ax3.upper):
            return (Status.OUT_OF_LIMITS, "; ".join(_limit_reasons(geometry, joints)), joints, margins)
    return (Status.OK, "ok", joints, margins)


def inverse_kinematics(geometry: Geometry, x: float, y: float, beta: float) -> IKResult:
    """Joints (rho1, rho2, rho3) (m) of the pose (x, y, beta) (m, m, rad), with all margins.

    Working mode of the spec: (p - a1).e1 > 0, (p - a2).e2 > 0, B3 above A3. Never raises on a
    pose; joints are None only when the pose is unreachable or non-finite.
    """
    status, reason, joints, margins = _ik_core(geometry, x, y, beta)
    return IKResult(status, reason, joints, margins)


def margins(geometry: Geometry, x: float, y: float, beta: float) -> Margins | None:
    """All margins (dimensionless) of the pose (x, y, beta), or None where it is unreachable."""
    return _ik_core(geometry, x, y, beta)[3]


_R = TypeVar("_R")
_THREE_DOUBLES = struct.Struct("3d")


class LastCall(Generic[_R]):
    """A pure function of three floats (joints in m, or a pose in m, m, rad) with its last result
    kept: called again with the same three values, bit for bit (0.0 and -0.0 differ), it returns
    that result instead of computing it again. A machine at rest evaluates the same joints and the
    same poses every period; each call site of a core keeps its own (the geometry and the
    configuration are bound into `fn`, and do not change in a core's life). The results are frozen,
    so sharing one between periods is safe."""

    __slots__ = ("_fn", "_key", "_result")

    def __init__(self, fn: Callable[[float, float, float], _R]) -> None:
        self._fn = fn
        self._key = b""
        self._result: _R | None = None

    def __call__(self, a: float, b: float, c: float) -> _R:
        key = _THREE_DOUBLES.pack(a, b, c)
        if key != self._key or self._result is None:
            self._result = self._fn(a, b, c)
            self._key = key
        return self._result


def _wrap_angle(angle: float) -> float:
    """angle (rad) wrapped into (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


# Relative slack (dimensionless) under which a negative discriminant of the DK is rounding of a
# tangency (a double root, i.e. a parallel singularity) rather than no solution: the pose is then
# within ~1e-6 rad (sqrt of it) of the singular configuration and is reported SINGULAR.
_TANGENCY_SLACK = 1e-12


def direct_kinematics(geometry: Geometry, rho1: float, rho2: float, rho3: float) -> FKResult:
    """Pose (x, y, beta) (m, m, rad) of the joints (rho1, rho2, rho3) (m), with all margins.

    Translational stage: the intersection of the circles of radius L around A1 and A2 with
    det A > 0 (the assembly mode containing S). Leg 3: the root of a cos(beta) + b sin(beta) = c
    with B3 above A3 (reproduces rho3) and the larger m_b. Never raises on joint values.
    """
    if not (math.isfinite(rho1) and math.isfinite(rho2) and math.isfinite(rho3)):
        return FKResult(Status.NON_FINITE, f"non-finite joints ({rho1}, {rho2}, {rho3})", None, None)
    L = geometry.L
    tol = geometry.thresholds.singular_tolerance
    dist2 = rho1 * rho1 + rho2 * rho2
    # Within rounding of tangency (|A2 - A1| = 2 L) the circles touch: clamp, reported singular.
    if 4.0 * L * L < dist2 <= 4.0 * L * L * (1.0 + _TANGENCY_SLACK):
        dist2 = 4.0 * L * L
    if dist2 > 4.0 * L * L:
        return FKResult(Status.UNREACHABLE,
                        f"|A2 - A1| = {math.sqrt(dist2):.6g} m > 2 L = {2 * L:.6g} m: legs 1 and 2 "
                        f"cannot meet", None, None)
    if dist2 == 0.0:
        return FKResult(Status.SINGULAR, "A1 = A2: the position of P on the circle is undetermined",
                        None, None)
    dist = math.sqrt(dist2)
    half_chord = math.sqrt(L * L - 0.25 * dist2)
    # P = midpoint + half_chord * perp(A2 - A1) / |A2 - A1|, perp rotating by +90 deg: this side
    # gives det A = half_chord * |A2 - A1| > 0.
    x = 0.5 * rho1 - half_chord * rho2 / dist
    y = 0.5 * rho2 - half_chord * rho1 / dist
    s1 = x - rho1
    s2 = y - rho2
    if s1 < -tol * L or s2 < -tol * L:
        return FKResult(Status.UNREACHABLE,
                        f"the assembly with det A > 0 is not in the working mode: (p - a1).e1 = "
                        f"{s1:.3g} m, (p - a2).e2 = {s2:.3g} m", None, None)
    L1 = geometry.L1
    L2 = geometry.L2
    d_j, d_n, _, _ = _leg3_frame(geometry, x, y)
    a = -2.0 * L1 * (d_n + L1)
    b = 2.0 * L1 * rho3
    c = L2 * L2 - d_j * d_j - (d_n + L1) ** 2 - L1 * L1 - rho3 * rho3
    r2 = a * a + b * b
    disc = r2 - c * c
    if -_TANGENCY_SLACK * r2 <= disc < 0.0:
        disc = 0.0  # the two roots merge (parallel singularity of leg 3) within rounding
    pose_xy = f"(x, y) = ({x:.6g}, {y:.6g}) m"
    if r2 == 0.0 or disc < 0.0:
        return FKResult(Status.UNREACHABLE,
                        f"leg 3 cannot reach rho3 = {rho3:.6g} m at {pose_xy}", None, None)
    phi = math.atan2(b, a)
    delta = math.atan2(math.sqrt(disc), c)
    best: tuple[float, float, float, float] | None = None  # (m_b, beta, h, q)
    for root in (phi + delta, phi - delta):
        beta = _wrap_angle(root)
        cos_b = math.cos(beta)
        sin_b = math.sin(beta)
        h = -(L1 * sin_b + rho3)  # signed height of B3 above A3, m
        if h < -tol * L2:
            continue
        q = d_n + L1 * (1.0 - cos_b)
        m_b = (h * cos_b - q * sin_b) / L2
        if best is None or m_b > best[0]:
            best = (m_b, beta, h, q)
    if best is None:
        return FKResult(Status.UNREACHABLE,
                        f"leg 3 has no assembly with B3 above A3 for rho3 = {rho3:.6g} m at {pose_xy}",
                        None, None)
    m_b, beta, h, _q = best
    det = s1 * s2 - x * y
    lambda_1, lambda_2 = _translational_lambdas(x, y, max(s1, 0.0), max(s2, 0.0), det)
    result_margins = Margins(lambda_1, lambda_2, det / (L * L), s1 / L, s2 / L, h / L2, m_b)
    pose = (x, y, beta)
    reasons = _singular_reasons(result_margins, tol)
    if reasons:
        return FKResult(Status.SINGULAR, "; ".join(reasons), pose, result_margins)
    reasons = _limit_reasons(geometry, (rho1, rho2, rho3))
    if reasons:
        return FKResult(Status.OUT_OF_LIMITS, "; ".join(reasons), pose, result_margins)
    return FKResult(Status.OK, "ok", pose, result_margins)


# --------------------------------------------------------------------------------------------
# Jacobians
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Jacobians:
    """A, B and J = A^-1 B (numpy arrays) with p_dot = J rho_dot (translational 2x2) or
    (x_dot, y_dot, beta_dot) = J rho_dot (full 3x3). A and B in m (row 3 of the 3x3 A in m^2),
    J dimensionless except its beta row (1/m). J holds inf/NaN exactly at a parallel singularity.
    """

    A: FloatArray
    B: FloatArray
    J: FloatArray


def jacobians_translational(L: float, x: float, y: float) -> Jacobians | None:
    """2x2 A = [(p - a1)^T; (p - a2)^T], B = diag((p - a1).e1, (p - a2).e2), J; None if unreachable."""
    if not (math.isfinite(x) and math.isfinite(y)) or abs(x) >= L or abs(y) >= L:
        return None
    s1 = math.sqrt(L * L - y * y)
    s2 = math.sqrt(L * L - x * x)
    A = np.array([[s1, y], [x, s2]])
    B = np.diag([s1, s2])
    det = s1 * s2 - x * y
    adj_b = np.array([[s2 * s1, -y * s2], [-x * s1, s1 * s2]])
    with np.errstate(divide="ignore", invalid="ignore"):
        J = adj_b / det if det != 0.0 else adj_b * math.inf
    return Jacobians(A, B, J)


def jacobians(geometry: Geometry, x: float, y: float, beta: float) -> Jacobians | None:
    """3x3 A, B, J of the spec (paper eq. 4) at (x, y, beta); None where the pose is unreachable.

    A = [[w1x, w1y, 0], [w2x, w2y, 0], [w3x, w3y, -w3.(j x (p - b3))]], w_i = b_i - a_i,
    B = diag(w1.e1, w2.e2, w3.e3), (x_dot, y_dot, beta_dot) = J rho_dot.
    """
    trans = jacobians_translational(geometry.L, x, y)
    if trans is None or not math.isfinite(beta):
        return None
    L1 = geometry.L1
    L2 = geometry.L2
    d_j, d_n, cos_psi, sin_psi = _leg3_frame(geometry, x, y)
    q, h2, cos_b, sin_b = _leg3_height2(L1, L2, d_j, d_n, beta)
    if h2 < 0.0:
        return None
    h = math.sqrt(h2)
    # w3 = d_j j + q n + h z, with j = (cos psi, sin psi, 0), n = (-sin psi, cos psi, 0);
    # j x (p - b3) = L1 (cos beta z - sin beta n), so w3.(j x (p - b3)) = L1 (h cos beta - q sin beta).
    w3x = d_j * cos_psi - q * sin_psi
    w3y = d_j * sin_psi + q * cos_psi
    a33 = -L1 * (h * cos_b - q * sin_b)
    A = np.zeros((3, 3))
    A[:2, :2] = trans.A
    A[2] = (w3x, w3y, a33)
    B = np.diag([trans.B[0, 0], trans.B[1, 1], h])
    # A is block lower triangular: J = [[J2, 0], [-(r J2) / a33, h / a33]] with r = (w3x, w3y).
    J = np.zeros((3, 3))
    J[:2, :2] = trans.J
    with np.errstate(divide="ignore", invalid="ignore"):
        row = np.array([w3x, w3y]) @ trans.J
        J[2, :2] = -row / a33 if a33 != 0.0 else -row * math.inf
        J[2, 2] = h / a33 if a33 != 0.0 else math.inf
    return Jacobians(A, B, J)


# --------------------------------------------------------------------------------------------
# Vectorised path (numpy, over arrays of poses)
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class MarginArrays:
    """The margins of `Margins` as arrays over many poses (NaN where unreachable)."""

    lambda_1: FloatArray
    lambda_2: FloatArray
    det_a: FloatArray
    serial_1: FloatArray
    serial_2: FloatArray
    m_a: FloatArray
    m_b: FloatArray

    def as_dict(self) -> dict[str, FloatArray]:
        return {name: getattr(self, name) for name in MARGIN_NAMES}

    def at(self, index: Any) -> Margins:
        """The margins of one pose, as the scalar type."""
        return Margins(*(float(getattr(self, name)[index]) for name in MARGIN_NAMES))


@dataclass(frozen=True)
class IKArrays:
    """Vectorised IK: status codes (`STATUS_CODES`), joints (m, NaN where unreachable), margins."""

    status: IntArray
    rho1: FloatArray
    rho2: FloatArray
    rho3: FloatArray
    margins: MarginArrays


def _as_float_arrays(*values: npt.ArrayLike) -> list[FloatArray]:
    arrays = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in values))
    return [np.asarray(a) for a in arrays]


def _translational_vec(L: float, x: FloatArray, y: FloatArray
                       ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(s1, s2, det A, lambda_1, lambda_2); NaN where |x| >= L or |y| >= L (errstate set by caller)."""
    reach = (np.abs(x) < L) & (np.abs(y) < L)
    s1 = np.sqrt(np.where(reach, L * L - y * y, np.nan))
    s2 = np.sqrt(np.where(reach, L * L - x * x, np.nan))
    prod = s1 * s2
    ys2 = y * s2
    xs1 = x * s1
    half_diff = 0.5 * (ys2 - xs1)
    sigma_max = np.sqrt(prod * prod + half_diff * half_diff) + 0.5 * np.abs(ys2 + xs1)
    det = prod - x * y
    lambda_1 = prod / sigma_max
    lambda_2 = sigma_max / np.abs(det)
    return s1, s2, det, lambda_1, lambda_2


def translational_lambdas_vec(L: float, x: npt.ArrayLike, y: npt.ArrayLike
                              ) -> tuple[FloatArray, FloatArray]:
    """Velocity amplification factors lambda_1 <= lambda_2 (dimensionless) over arrays of (x, y) (m).

    Broadcasts x and y. NaN where unreachable (|x| >= L or |y| >= L); lambda_2 = +inf where
    det A = 0 exactly (lambda_1 stays finite there).
    """
    xa, ya = _as_float_arrays(x, y)
    with np.errstate(invalid="ignore", divide="ignore"):
        _s1, _s2, _det, lambda_1, lambda_2 = _translational_vec(L, xa, ya)
    return lambda_1, lambda_2


def _leg3_vec(L1: float, L2: float, psi: float, center: tuple[float, float], x: FloatArray,
              y: FloatArray, beta: FloatArray
              ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(h, q, sin beta, m_a, m_b) of leg 3; h NaN where leg 3 does not assemble."""
    cos_psi = math.cos(psi)
    sin_psi = math.sin(psi)
    dx = x - center[0]
    dy = y - center[1]
    d_j = dx * cos_psi + dy * sin_psi
    d_n = dy * cos_psi - dx * sin_psi
    cos_b = np.cos(beta)
    sin_b = np.sin(beta)
    q = d_n + L1 * (1.0 - cos_b)
    h2 = L2 * L2 - d_j * d_j - q * q
    # sqrt of a negative is NaN: exactly "leg 3 does not assemble".
    h = np.sqrt(h2)
    m_a = h / L2
    m_b = (h * cos_b - q * sin_b) / L2
    return h, q, sin_b, m_a, m_b


def leg3_margins_vec(L1: float, L2: float, psi: float, center: tuple[float, float],
                     x: npt.ArrayLike, y: npt.ArrayLike, beta: npt.ArrayLike
                     ) -> tuple[FloatArray, FloatArray]:
    """(m_a, m_b) of leg 3 (dimensionless) over arrays of poses (x, y, beta) (m, m, rad).

    L1, L2 (m), psi (rad), center = (cx, cy) (m) as in `Geometry`. Broadcasts; NaN where leg 3
    does not assemble (L2^2 - d_j^2 - q^2 < 0).
    """
    xa, ya, ba = _as_float_arrays(x, y, beta)
    with np.errstate(invalid="ignore"):
        _h, _q, _sb, m_a, m_b = _leg3_vec(L1, L2, psi, center, xa, ya, ba)
    return m_a, m_b


def _ik_vec(geometry: Geometry, x: FloatArray, y: FloatArray, beta: FloatArray) -> IKArrays:
    L = geometry.L
    s1, s2, det, lambda_1, lambda_2 = _translational_vec(L, x, y)
    h, _q, sin_b, m_a, m_b = _leg3_vec(geometry.L1, geometry.L2, geometry.psi, geometry.center,
                                       x, y, beta)
    rho1 = x - s1
    rho2 = y - s2
    rho3 = -geometry.L1 * sin_b - h
    det_a = det / (L * L)
    serial_1 = s1 / L
    serial_2 = s2 / L
    # Unreachable or non-finite: any NaN among the joints; make every output NaN there.
    unusable = np.isnan(rho1) | np.isnan(rho2) | np.isnan(rho3)
    status = np.zeros(x.shape, dtype=np.int8)
    if unusable.any():
        non_finite = ~(np.isfinite(x) & np.isfinite(y) & np.isfinite(beta))
        status[unusable] = STATUS_CODES[Status.UNREACHABLE]
        status[non_finite] = STATUS_CODES[Status.NON_FINITE]
        for arr in (rho1, rho2, rho3, lambda_1, lambda_2, det_a, serial_1, serial_2, m_a, m_b):
            arr[unusable] = np.nan
    tol = geometry.thresholds.singular_tolerance
    # NaN compares False, so unusable entries stay out of these masks.
    singular = ((np.abs(det_a) < tol) | (serial_1 < tol) | (serial_2 < tol) | (m_a < tol)
                | (m_b < tol))
    status[singular] = STATUS_CODES[Status.SINGULAR]
    limits = geometry.joint_limits
    if limits is not None:
        outside = np.zeros(x.shape, dtype=bool)
        for rho, axis in zip((rho1, rho2, rho3), limits.axes, strict=True):
            outside |= (rho < axis.lower) | (rho > axis.upper)
        status[outside & (status == 0)] = STATUS_CODES[Status.OUT_OF_LIMITS]
    return IKArrays(status, rho1, rho2, rho3,
                    MarginArrays(lambda_1, lambda_2, det_a, serial_1, serial_2, m_a, m_b))


# Poses per block of the vectorised IK: the ~40 temporaries of a block of 32k float64 stay in
# the CPU caches; over 1e6 poses this is about twice as fast as one pass over whole arrays.
_CHUNK = 32768
_IK_FIELDS = JOINT_NAMES  # IKArrays' joint fields are named after the joints


def inverse_kinematics_vec(geometry: Geometry, x: npt.ArrayLike, y: npt.ArrayLike,
                           beta: npt.ArrayLike) -> IKArrays:
    """Vectorised `inverse_kinematics` over broadcast arrays of poses (m, m, rad).

    Same status rules as the scalar path, as integer codes (`STATUS_CODES`, `Status.from_code`);
    joints and margins are NaN where the status is unreachable or non_finite.
    """
    xa, ya, ba = _as_float_arrays(x, y, beta)
    with np.errstate(invalid="ignore", divide="ignore"):
        if xa.size <= _CHUNK:
            return _ik_vec(geometry, xa, ya, ba)
        shape = xa.shape
        flat = [np.ascontiguousarray(a).reshape(-1) for a in (xa, ya, ba)]
        n = flat[0].size
        status = np.empty(n, dtype=np.int8)
        joints = {name: np.empty(n) for name in _IK_FIELDS}
        margin_out = {name: np.empty(n) for name in MARGIN_NAMES}
        for start in range(0, n, _CHUNK):
            block = slice(start, start + _CHUNK)
            part = _ik_vec(geometry, flat[0][block], flat[1][block], flat[2][block])
            status[block] = part.status
            for name in _IK_FIELDS:
                joints[name][block] = getattr(part, name)
            for name in MARGIN_NAMES:
                margin_out[name][block] = getattr(part.margins, name)
        shaped = {name: array.reshape(shape) for name, array in margin_out.items()}
        return IKArrays(status.reshape(shape), joints["rho1"].reshape(shape),
                        joints["rho2"].reshape(shape), joints["rho3"].reshape(shape),
                        MarginArrays(**shaped))


def margins_vec(geometry: Geometry, x: npt.ArrayLike, y: npt.ArrayLike,
                beta: npt.ArrayLike) -> MarginArrays:
    """All margins (dimensionless) over broadcast arrays of poses; NaN where unreachable."""
    return inverse_kinematics_vec(geometry, x, y, beta).margins


# --------------------------------------------------------------------------------------------
# The points of the legs (for drawing the machine)
# --------------------------------------------------------------------------------------------

Point3 = tuple[float, float, float]
"""A point or a direction in pkm_base (m, or dimensionless for a unit vector)."""


@dataclass(frozen=True, slots=True)
class LegPoints:
    """The joints of the three legs at one configuration, in pkm_base (m), as the spec places
    them: A1 = (rho1, 0, 0), A2 = (0, rho2, 0) (the sliders of the PPa legs, whose parallelograms
    end at B1 = B2 = P); G = C - L1 n (the foot of leg 3's guide), A3 = G + rho3 z (its slider),
    B3 = P - L1 (cos(beta) n + sin(beta) z) (its joint on the tool body); P = (x, y, 0), the tool
    centre point. axis_j, axis_n: the unit vectors j = (cos psi, sin psi, 0) and n = z x j;
    tool_z: z turned by beta about j (the tool body's z axis, unit)."""

    a1: Point3
    a2: Point3
    a3: Point3
    b3: Point3
    p: Point3
    g: Point3
    axis_j: Point3
    axis_n: Point3
    tool_z: Point3


def guide_foot(geometry: Geometry) -> Point3:
    """G = C - L1 n (m): the point of leg 3's guide (the line along e3 on which A3 slides) at
    rho3 = 0; A3 = G + rho3 z."""
    cos_psi, sin_psi = math.cos(geometry.psi), math.sin(geometry.psi)
    return (geometry.center[0] + geometry.L1 * sin_psi, geometry.center[1] - geometry.L1 * cos_psi, 0.0)


def leg_points(geometry: Geometry, joints: Vec3, pose: Vec3) -> LegPoints:
    """The legs' joints (m, pkm_base) of the joint vector (rho1, rho2, rho3) (m) and the tool pose
    (x, y, beta) (m, m, rad), by the spec's placement (see LegPoints). The sliders come from the
    joints and P, B3 from the pose; for a consistent pair (the pose the direct kinematics gives for
    the joints, or the joints the inverse kinematics gives for the pose) |P - A1| = |P - A2| = L,
    |B3 - A3| = L2 and |P - B3| = L1. Pure geometry: never raises, no reachability check."""
    rho1, rho2, rho3 = joints
    x, y, beta = pose
    cos_psi, sin_psi = math.cos(geometry.psi), math.sin(geometry.psi)
    n = (-sin_psi, cos_psi, 0.0)
    g = guide_foot(geometry)
    cos_b, sin_b = math.cos(beta), math.sin(beta)
    L1 = geometry.L1
    b3 = (x - L1 * cos_b * n[0], y - L1 * cos_b * n[1], -L1 * sin_b)
    # R_j(beta) z = cos(beta) z + sin(beta) (j x z) = cos(beta) z - sin(beta) n.
    tool_z = (-sin_b * n[0], -sin_b * n[1], cos_b)
    return LegPoints(a1=(rho1, 0.0, 0.0), a2=(0.0, rho2, 0.0), a3=(g[0], g[1], rho3), b3=b3,
                     p=(x, y, 0.0), g=g, axis_j=(cos_psi, sin_psi, 0.0), axis_n=n, tool_z=tool_z)
