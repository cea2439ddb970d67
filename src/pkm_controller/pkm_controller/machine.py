"""Machine file (YAML, metres and radians) <-> `kinematics.Geometry`.

Uses PyYAML, so it is not part of the numpy-only core. Every field is validated on load; an
error names the file, the field (dotted path, e.g. `joint_limits.rho2.lower`) and the bad value
(`errors.MachineFileError`).

Schema (all keys required except `work_offsets`, `safety` and the `thresholds` after leg3_min,
whose defaults are kinematics.SafetyLimits' and Thresholds'; `workspace` and `joint_limits` may be
`null`; no other keys allowed):

    name: paper-default
    L: 1.0                      # parallelogram leg length, m
    L1: 1.0                     # |B3 P|, m
    L2: 1.8                     # |A3 B3|, m
    psi: 0.785398...            # direction of the rotation axis j from e1, rad
    center: [0.0, 0.0]          # centre C of the useful workspace square, m
    workspace: {side: 0.5, angle: 0.785398...}   # square side (m), side direction from e1 (rad)
    beta_range: [-0.8, 0.8]     # rad
    thresholds:                 # dimensionless
      lambda_min: 0.333...
      lambda_max: 3.0
      leg3_min: 0.2
      singular_tolerance: 1.0e-6
      decelerate_threshold: 0.15  # the combined margin's levels, applied by the controller
      halt_threshold: 0.03        # and the watchdog alike (read-only parameters of both)
      leaving_multiplier: 1.5
    joint_limits:
      rho1: {lower: -1.45, upper: -0.55, velocity: 0.5, acceleration: 5.0, effort: 2000.0}
      rho2: {...}
      rho3: {...}
    safety:                     # optional, each key too (kinematics.SafetyLimits' defaults):
      command_timeout_s: 0.5    # the protective timeouts (s) and following-error limits (m) of
      ...                       # the controller, the watchdog and the plant; read-only at run time
    work_offsets:               # optional: G-code coordinate systems G54 ... G59.3, origin in
      G54: [0.1, 0.0, 0.0]      # pkm_base (x m, y m, beta rad); missing ones are zero

`load_machine` returns the kinematic Geometry; `load_work_offsets` the work offsets (a part
program's concern, read by `./pkm run`); `watchdog_config` the safety.WatchdogConfig of the
machine's thresholds (what the controller and the watchdog run with).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import yaml

from pkm_controller.errors import ConfigError, MachineFileError
from pkm_controller.kinematics import (
    JOINT_NAMES,
    AxisLimits,
    Geometry,
    JointLimits,
    SafetyLimits,
    Thresholds,
    Vec3,
    Workspace,
)
from pkm_controller.part_program import WORK_OFFSET_CODES
from pkm_controller.safety import WatchdogConfig

_TOP_KEYS = ("name", "L", "L1", "L2", "psi", "center", "workspace", "beta_range", "thresholds",
             "joint_limits", "safety", "work_offsets")
# Optional: files written before `safety` existed load with kinematics.SafetyLimits' defaults.
_TOP_OPTIONAL = ("safety", "work_offsets")
_THRESHOLD_KEYS = ("lambda_min", "lambda_max", "leg3_min", "singular_tolerance", "decelerate_threshold",
                   "halt_threshold", "leaving_multiplier")
# Optional: files written before these keys existed load with kinematics.Thresholds' defaults.
_THRESHOLD_OPTIONAL = ("singular_tolerance", "decelerate_threshold", "halt_threshold", "leaving_multiplier")
_THRESHOLD_COMMENTS = {  # what dump_machine writes beside each threshold
    "lambda_min": "band of the velocity amplification factors",
    "lambda_max": "",
    "leg3_min": "lower bound of leg 3's m_a and m_b",
    "singular_tolerance": "a singularity measure below this is SINGULAR",
    "decelerate_threshold": "combined margin below which approaching motion slows (controller, watchdog)",
    "halt_threshold": "combined margin at which approaching motion halts; setpoints at or below are refused",
    "leaving_multiplier": "motion leaving the edge is slowed up to decelerate_threshold x this (hysteresis)",
}
_SAFETY_COMMENTS = {  # what dump_machine writes beside each protective limit
    "command_timeout_s": "s: the controller refuses a setpoint or trajectory stamped longer ago",
    "feedback_timeout_s": "s: joint_states silence that makes the controller hold",
    "watchdog_timeout_s": "s: watchdog silence that halts the controller (require_watchdog)",
    "require_watchdog": "no margins from the watchdog within watchdog_timeout_s -> halt",
    "following_error_limit": "m per joint: the controller's backstop (feedback vs reference at its stamp)",
    "watchdog_stale_timeout_s": "s: input silence -> the watchdog's STALE_INPUT, velocity scale 0",
    "plant_command_timeout_s": "s: older commands bring the plant's axes to a controlled stop",
    "plant_following_error_limit": "m: following error that faults a plant axis (named)",
}
_SAFETY_KEYS = tuple(_SAFETY_COMMENTS)
_WORKSPACE_KEYS = ("side", "angle")
_AXIS_KEYS = ("lower", "upper", "velocity", "acceleration", "effort")


def package_dir() -> Path:
    """Directory of the pkm_controller Python package."""
    return Path(__file__).resolve().parent


def default_machine_path() -> Path:
    """The default machine file: `<package dir>/../config/machine.yaml` (source tree) first,
    then `$AMENT_PREFIX_PATH/*/share/pkm_controller/config/machine.yaml` (colcon install)."""
    candidates = [package_dir().parent / "config" / "machine.yaml"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "pkm_controller" / "config" / "machine.yaml")
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise ConfigError("no default machine file found; looked in: "
                      + ", ".join(str(c) for c in candidates))


class _Reader:
    """Typed access to the parsed YAML with errors that name the field."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, field: str, value: object, problem: str) -> MachineFileError:
        return MachineFileError(self.source, field, value, problem)

    def mapping(self, value: object, field: str, keys: tuple[str, ...],
                optional: tuple[str, ...] = ()) -> dict[str, Any]:
        if not isinstance(value, dict):
            raise self.fail(field or "<top level>", value, "must be a mapping")
        for key in value:
            if key not in keys:
                where = f"{field}.{key}" if field else str(key)
                raise self.fail(where, value[key], f"unknown field (expected one of {', '.join(keys)})")
        for key in keys:
            if key not in value and key not in optional:
                where = f"{field}.{key}" if field else key
                raise self.fail(where, None, "missing field")
        return value

    def number(self, value: object, field: str, *, positive: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(field, value, "must be a number")
        number = float(value)
        if not math.isfinite(number):
            raise self.fail(field, value, "must be finite")
        if positive and not number > 0.0:
            raise self.fail(field, value, "must be > 0")
        return number

    def pair(self, value: object, field: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            raise self.fail(field, value, "must be a list of two numbers")
        return (self.number(value[0], f"{field}[0]"), self.number(value[1], f"{field}[1]"))


def _work_offsets(read: _Reader, raw: object) -> dict[str, Vec3]:
    if raw is None:
        return {}
    table = read.mapping(raw, "work_offsets", WORK_OFFSET_CODES, WORK_OFFSET_CODES)
    offsets: dict[str, Vec3] = {}
    for code, value in table.items():
        field = f"work_offsets.{code}"
        if not isinstance(value, list) or len(value) != 3:
            raise read.fail(field, value, "must be a list of three numbers (x m, y m, beta rad)")
        offsets[code] = (read.number(value[0], f"{field}[0]"), read.number(value[1], f"{field}[1]"),
                         read.number(value[2], f"{field}[2]"))
    return offsets


def _safety(read: _Reader, raw: object) -> SafetyLimits:
    """The `safety` section (every key optional; absent: SafetyLimits' defaults)."""
    if raw is None:
        return SafetyLimits()
    raw_s = read.mapping(raw, "safety", _SAFETY_KEYS, _SAFETY_KEYS)
    values: dict[str, Any] = {}
    for key, value in raw_s.items():
        if key == "require_watchdog":
            if not isinstance(value, bool):
                raise read.fail("safety.require_watchdog", value, "must be true or false")
            values[key] = value
        else:
            values[key] = read.number(value, f"safety.{key}", positive=True)
    return SafetyLimits(**values)


def _parse(data: object, source: str) -> Geometry:
    read = _Reader(source)
    top = read.mapping(data, "", _TOP_KEYS, _TOP_OPTIONAL)
    _work_offsets(read, top.get("work_offsets"))  # validated with the rest of the file
    name = top["name"]
    if not isinstance(name, str) or not name.strip():
        raise read.fail("name", name, "must be a non-empty string")
    L = read.number(top["L"], "L", positive=True)
    L1 = read.number(top["L1"], "L1", positive=True)
    L2 = read.number(top["L2"], "L2", positive=True)
    psi = read.number(top["psi"], "psi")
    center = read.pair(top["center"], "center")
    beta_range = read.pair(top["beta_range"], "beta_range")
    if not beta_range[0] <= 0.0 <= beta_range[1]:
        raise read.fail("beta_range", top["beta_range"], "must be [low, high] with low <= 0 <= high")

    raw_t = read.mapping(top["thresholds"], "thresholds", _THRESHOLD_KEYS, _THRESHOLD_OPTIONAL)
    t_values = {key: read.number(raw_t[key], f"thresholds.{key}", positive=True)
                for key in _THRESHOLD_KEYS if key in raw_t}
    try:
        thresholds = Thresholds(**t_values)
        watchdog_config(thresholds)  # the combined margin's levels, by safety.WatchdogConfig's rules
    except ConfigError as error:
        raise read.fail("thresholds", raw_t, str(error)) from None

    safety = _safety(read, top.get("safety"))

    workspace = None
    if top["workspace"] is not None:
        raw_w = read.mapping(top["workspace"], "workspace", _WORKSPACE_KEYS)
        workspace = Workspace(center, read.number(raw_w["side"], "workspace.side", positive=True),
                              read.number(raw_w["angle"], "workspace.angle"))

    joint_limits = None
    if top["joint_limits"] is not None:
        raw_j = read.mapping(top["joint_limits"], "joint_limits", JOINT_NAMES)
        axes = []
        for joint in JOINT_NAMES:
            field = f"joint_limits.{joint}"
            raw_a = read.mapping(raw_j[joint], field, _AXIS_KEYS)
            values = {key: read.number(raw_a[key], f"{field}.{key}",
                                       positive=key in ("velocity", "acceleration", "effort"))
                      for key in _AXIS_KEYS}
            if not values["lower"] < values["upper"]:
                raise read.fail(f"{field}.upper", raw_a["upper"],
                                f"must be greater than lower = {raw_a['lower']!r}")
            axes.append(AxisLimits(**values))
        joint_limits = JointLimits((axes[0], axes[1], axes[2]))

    try:
        return Geometry(L=L, L1=L1, L2=L2, psi=psi, center=center, thresholds=thresholds,
                        joint_limits=joint_limits, workspace=workspace, beta_range=beta_range,
                        name=name, safety=safety)
    except ConfigError as error:  # cross-field checks of the core
        raise read.fail("<machine>", None, str(error)) from None


def _read(path: str | os.PathLike[str] | None) -> tuple[str, str]:
    """(text, source name) of a machine file (None: the default file); MachineFileError when it
    cannot be read."""
    file_path = default_machine_path() if path is None else Path(path)
    source = str(file_path)
    try:
        return file_path.read_text(encoding="utf-8"), source
    except OSError as error:
        raise MachineFileError(source, "<file>", source, f"cannot read: {error.strerror}") from None


def load_machine(path: str | os.PathLike[str] | None = None) -> Geometry:
    """The Geometry of a machine file (None: the default file, see `default_machine_path`).

    Raises MachineFileError naming the file, the field and the bad value.
    """
    return parse_machine(*_read(path))


def load_work_offsets(path: str | os.PathLike[str] | None = None) -> dict[str, Vec3]:
    """The G-code work offsets of a machine file (None: the default file): coordinate system
    ("G54" ... "G59.3") -> origin (x m, y m, beta rad) in pkm_base; {} when the file gives none.
    The whole file is validated (MachineFileError names the file, the field and the value)."""
    text, source = _read(path)
    parse_machine(text, source)
    data = yaml.safe_load(text)
    return _work_offsets(_Reader(source), data.get("work_offsets") if isinstance(data, dict) else None)


def parse_machine(text: str, source: str = "<string>") -> Geometry:
    """The Geometry of machine-file text (source names it in errors)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise MachineFileError(source, "<file>", None, f"not valid YAML: {error}") from None
    return _parse(data, source)


def _num(value: float) -> str:
    # repr() of a float round-trips exactly through YAML; ints are written as floats so that the
    # file reads the same as a hand-written one.
    text = repr(float(value))
    if "e" in text and "." not in text.split("e")[0]:
        mantissa, exponent = text.split("e")
        text = f"{mantissa}.0e{exponent}"  # YAML 1.1 floats need a dot before the exponent
    return text


def dump_machine(geometry: Geometry, comment: str = "") -> str:
    """Machine-file text (the schema of this module) of a Geometry; `load_machine` reads it back
    to an equal Geometry. comment: optional extra header lines (without '#').

    Raises ConfigError if geometry.workspace.center differs from geometry.center (the file has
    one centre C).
    """
    g = geometry
    t = g.thresholds
    if g.workspace is not None and g.workspace.center != g.center:
        # The schema has one centre: the square is centred on C, where leg 3 is placed.
        raise ConfigError(f"workspace centre {g.workspace.center!r} differs from the machine's "
                          f"centre C = {g.center!r}; a machine file has one centre")
    lines = ["# pkm machine file (metres, radians)"]
    lines += [f"# {line}".rstrip() for line in comment.splitlines()]
    lines += [
        f"name: {yaml.safe_dump(g.name, default_style=None).splitlines()[0]}",
        f"L: {_num(g.L)}                # parallelogram leg length, m",
        f"L1: {_num(g.L1)}               # |B3 P|, m",
        f"L2: {_num(g.L2)}               # |A3 B3|, m",
        f"psi: {_num(g.psi)}     # direction of the rotation axis j from e1, rad",
        f"center: [{_num(g.center[0])}, {_num(g.center[1])}]   # centre C of the useful workspace square, m",
    ]
    if g.workspace is None:
        lines.append("workspace: null")
    else:
        lines.append(f"workspace: {{side: {_num(g.workspace.side)}, angle: {_num(g.workspace.angle)}}}"
                     "   # square side (m), direction of one side from e1 (rad)")
    lines.append(f"beta_range: [{_num(g.beta_range[0])}, {_num(g.beta_range[1])}]   # rad")
    lines.append("thresholds:   # dimensionless")
    for key, comment in _THRESHOLD_COMMENTS.items():
        entry = f"  {key}: {_num(getattr(t, key))}"
        lines.append(f"{entry:<35} # {comment}" if comment else entry)  # YAML needs a space before #
    if g.joint_limits is None:
        lines.append("joint_limits: null")
    else:
        lines.append("joint_limits:   # travel m, velocity m/s, acceleration m/s^2, effort N")
        for joint, axis in zip(JOINT_NAMES, g.joint_limits.axes, strict=True):
            lines.append(f"  {joint}: {{lower: {_num(axis.lower)}, upper: {_num(axis.upper)}, "
                         f"velocity: {_num(axis.velocity)}, acceleration: {_num(axis.acceleration)}, "
                         f"effort: {_num(axis.effort)}}}")
    lines.append("safety:   # protective limits; read-only parameters of the nodes that apply them")
    for key, comment in _SAFETY_COMMENTS.items():
        value = getattr(g.safety, key)
        entry = f"  {key}: {'true' if value is True else 'false' if value is False else _num(value)}"
        lines.append(f"{entry:<37} # {comment}")
    return "\n".join(lines) + "\n"


def watchdog_config(thresholds: Thresholds,
                    stale_timeout_s: float = WatchdogConfig.stale_timeout_s) -> WatchdogConfig:
    """The safety.WatchdogConfig of a machine's thresholds (the levels of the combined margin that
    the controller and the watchdog both apply) with an input timeout (s). Raises ConfigError
    naming the rule a bad set breaks (0 < halt < decelerate < 1, leaving_multiplier >= 1)."""
    return WatchdogConfig(decelerate_threshold=thresholds.decelerate_threshold,
                          halt_threshold=thresholds.halt_threshold,
                          leaving_multiplier=thresholds.leaving_multiplier,
                          stale_timeout_s=stale_timeout_s)


def machine_parameters(geometry: Geometry) -> dict[str, Any]:
    """The parameters of a machine as plain JSON data: L, L1, L2, psi (rad), center [cx, cy] (m)."""
    return {"name": geometry.name, "L": geometry.L, "L1": geometry.L1, "L2": geometry.L2,
            "psi": geometry.psi, "center": [geometry.center[0], geometry.center[1]]}


__all__ = ["default_machine_path", "dump_machine", "load_machine", "load_work_offsets", "machine_parameters",
           "parse_machine", "watchdog_config"]
