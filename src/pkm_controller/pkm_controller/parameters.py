"""Every node's parameters, one table per node: name, default, description (with its unit), the
rule a value must follow, and whether a running node accepts a change. Pure data (no rclpy), so
that the tables are read and tested without ROS.

`nodes/_runner.declare_parameters(node, TABLE)` declares a table on a node (each descriptor with
the description, the rule as its constraint, and read_only unless the parameter is `settable`),
checks every value the node starts with (a bad one is a ConfigError naming it), and installs the
node's one on-set-parameters callback, `ParameterTable.refusal`: a name that is not in the table,
a read-only parameter, or a value that breaks its rule is refused with the reason.

Three parameters of the controller and the watchdog are the machine's, not the node's: the
thresholds of the combined margin (`MACHINE_THRESHOLDS`). Both nodes apply them, so they are in
the machine file (`thresholds:` of config/machine.yaml, kinematics.Thresholds); each node shows
them as read-only parameters whose value is the machine file's, and a different value given at
start (a parameter file, `-p`) is a configuration error rather than silently ignored.

The YAML files config/<node>.yaml are documented copies of these defaults, the files `./pkm up`
passes (each value with its unit and reason, as an operator edits them; `./pkm run --dry-run`
reads the controller's limits there): tests/test_parameters.py checks that each of them lists
exactly its table's parameters, each with the table's default.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from pkm_controller import controller_core, live_view, plant_core, plant_model, scene, topics, trajectory
from pkm_controller.bag.writer import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD_S
from pkm_controller.kinematics import SafetyLimits, Thresholds

ParameterValue = bool | int | float | str | tuple[str, ...] | tuple[float, ...]
"""A parameter's value as the tables hold it (arrays as tuples; a node gets lists)."""


# --------------------------------------------------------------------------------------------
# Rules
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Rule:
    """What a value must be: `text` completes "must be ..."; `holds(value)` says whether it is."""

    text: str
    holds: Callable[[Any], bool]

    def problem(self, value: Any) -> str:
        """"" when value follows the rule, else "must be <text>"."""
        return "" if self.holds(value) else f"must be {self.text}"


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


ANY = Rule("a value of the parameter's type", lambda value: True)
BOOL = Rule("true or false", lambda value: isinstance(value, bool))
POSITIVE = Rule("a finite number > 0", lambda value: _number(value) and value > 0)
NON_NEGATIVE = Rule("a finite number >= 0", lambda value: _number(value) and value >= 0)


def within(low: float, high: float, unit: str) -> Rule:
    """A finite number in [low, high] (unit)."""
    return Rule(f"within [{low:g}, {high:g}] {unit}", lambda value: _number(value) and low <= value <= high)


def integer_within(low: int, high: int) -> Rule:
    """An integer in [low, high]."""
    return Rule(f"an integer in [{low}, {high}]",
                lambda value: isinstance(value, int) and not isinstance(value, bool) and low <= value <= high)


# --------------------------------------------------------------------------------------------
# Specs and tables
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its name, default, description (with the unit), rule, and whether a running
    node accepts a change (settable; else read-only: set at start, by a parameter file or -p).
    machine_field: for a parameter that shows a value of the machine file (a dotted path into
    kinematics.Geometry, e.g. "thresholds.halt_threshold"): the node declares it with the machine
    file's value, read-only; `default` is then the code default of that field."""

    name: str
    default: ParameterValue
    description: str
    rule: Rule = ANY
    settable: bool = False
    machine_field: str = ""

    def __post_init__(self) -> None:
        if self.settable and self.machine_field:
            raise ValueError(f"{self.name}: a value of the machine file cannot be settable")

    def problem(self, value: Any) -> str:
        """"" when value is valid, else "<name> = <value>: must be ..."."""
        problem = self.rule.problem(value)
        return f"{self.name} = {value!r}: {problem}" if problem else ""


@dataclass(frozen=True)
class ParameterTable:
    """The parameters of one node (node: its default name), in the order of its YAML file."""

    node: str
    specs: tuple[ParameterSpec, ...]

    def __post_init__(self) -> None:
        names = [spec.name for spec in self.specs]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.node}: a parameter is listed twice in {names}")
        first_machine = next((i for i, spec in enumerate(self.specs) if spec.machine_field), None)
        if first_machine is not None and (MACHINE_FILE.name not in names[:first_machine]):
            raise ValueError(f"{self.node}: machine_file must come before the machine's values")

    def __iter__(self) -> Iterator[ParameterSpec]:
        return iter(self.specs)

    def __contains__(self, name: object) -> bool:
        return any(spec.name == name for spec in self.specs)

    def __getitem__(self, name: str) -> ParameterSpec:
        for spec in self.specs:
            if spec.name == name:
                return spec
        raise KeyError(f"{name} is not a parameter of {self.node}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(spec.name for spec in self.specs)

    def defaults(self) -> dict[str, ParameterValue]:
        """name -> default of every parameter that is the node's own (not the machine file's)."""
        return {spec.name: spec.default for spec in self.specs if not spec.machine_field}

    def refusal(self, name: str, value: Any) -> str:
        """Why a running node refuses to set parameter `name` to `value`; "" when it accepts.
        The rule of the node's one on-set-parameters callback (nodes/_runner)."""
        if name not in self:
            return (f"{name} is not a parameter {self.node} accepts changes of (its parameters: "
                    "pkm_controller/parameters.py)")
        spec = self[name]
        if spec.machine_field:
            return (f"{name} is read-only: it is the machine file's {spec.machine_field}, the one "
                    "place of this value; change it there and restart the node")
        if not spec.settable:
            return f"{name} is read-only while running (restart the node)"
        return spec.problem(value)


def _field_default(cls: type, name: str) -> Any:
    """The default of a dataclass field (for classes whose other fields have no default)."""
    for field in dataclasses.fields(cls):
        if field.name == name:
            return field.default
    raise KeyError(f"{cls.__name__}.{name}")


# --------------------------------------------------------------------------------------------
# Parameters several nodes share
# --------------------------------------------------------------------------------------------

MACHINE_RATE_HZ = 500.0
"""The machine's control rate (Hz): the default of the controller's control_rate_hz, the
watchdog's loop_rate_hz and the plant's publish_rate_hz (`./pkm up --rate` sets all three)."""

DEFAULT_REALTIME_PRIORITY = 50
"""SCHED_FIFO priority of the loops by default: ros2_control's controller manager asks for 50 for
its update thread and falls back with a warning where the system refuses; so does ControlLoop."""

RESTAMP_MODES = ("auto", "all", "none")
"""The player's restamp modes (nodes/player_node.py)."""

MACHINE_FILE = ParameterSpec("machine_file", "", "machine YAML file; empty = the default "
                             "(src/pkm_controller/config/machine.yaml)")
REALTIME_PRIORITY = ParameterSpec(
    "realtime_priority", DEFAULT_REALTIME_PRIORITY,
    "SCHED_FIFO priority (1-99) of the loop thread; 0 = normal scheduling", integer_within(0, 99))
DIAGNOSTIC_PERIOD_S = 1.0
"""diagnostic_updater's default period (s)."""
DIAGNOSTIC_PERIOD = ParameterSpec(
    "diagnostic_updater.period", DIAGNOSTIC_PERIOD_S,
    "period of the diagnostics on /diagnostics, s (diagnostic_updater's parameter; read at start)",
    Rule("a number of seconds in (0, 3600]", lambda value: _number(value) and 0.0 < value <= 3600.0))

_MACHINE = Thresholds()
MACHINE_THRESHOLDS = (
    ParameterSpec("decelerate_threshold", _MACHINE.decelerate_threshold,
                  "combined margin below which approaching motion slows, dimensionless (the machine "
                  "file's; read-only)", machine_field="thresholds.decelerate_threshold"),
    ParameterSpec("halt_threshold", _MACHINE.halt_threshold,
                  "combined margin at which approaching motion halts, dimensionless (the machine "
                  "file's; read-only)", machine_field="thresholds.halt_threshold"),
    ParameterSpec("leaving_multiplier", _MACHINE.leaving_multiplier,
                  "decelerate_threshold factor when leaving (hysteresis), >= 1 (the machine file's; "
                  "read-only)", machine_field="thresholds.leaving_multiplier"),
)
"""The thresholds of the combined margin that the controller and the watchdog both apply."""


_SAFETY_DESCRIPTIONS = {
    "command_timeout_s": "refuse a setpoint or trajectory whose header.stamp is older than this, s "
                         "(a zero stamp is now)",
    "require_watchdog": "halt when no watchdog margins arrive within watchdog_timeout_s",
    "watchdog_timeout_s": "watchdog silence that halts motion, s",
    "following_error_limit": "feedback vs the reference in force at the feedback's stamp, per joint, "
                             "beyond which the controller faults, m: a backstop; the plant's own "
                             "check is the primary one",
    "feedback_timeout_s": "joint_states silence that holds the machine, s",
    "watchdog_stale_timeout_s": "an input silent for longer than this is STALE (velocity scale 0), s",
    "plant_command_timeout_s": "commands older than this bring the axes to a controlled stop, s",
    "plant_following_error_limit": "following error that faults an axis, m",
}


def _safety_specs(*same_names: str, **renamed: str) -> tuple[ParameterSpec, ...]:
    """Read-only parameters showing the machine file's protective limits (kinematics.SafetyLimits,
    its `safety:` section): `same_names` are parameters named as their field, `renamed` maps a
    parameter name to its field. No client changes them on a running machine (LinuxCNC's INI
    limits, ros2_control's read-only parameters); the machine file is their one place."""
    fields = {name: name for name in same_names} | renamed
    return tuple(ParameterSpec(name, getattr(SafetyLimits, field),
                               f"{_SAFETY_DESCRIPTIONS[field]} (the machine file's safety.{field}; "
                               "read-only)", machine_field=f"safety.{field}")
                 for name, field in fields.items())


# --------------------------------------------------------------------------------------------
# The nodes
# --------------------------------------------------------------------------------------------

_CONTROLLER = controller_core.ControllerConfig()
_LIMITER = trajectory.LimiterConfig()

CONTROLLER = ParameterTable(topics.CONTROLLER_NODE, (
    MACHINE_FILE,
    ParameterSpec("control_rate_hz", MACHINE_RATE_HZ, "control rate, Hz", within(1.0, 5000.0, "Hz")),
    REALTIME_PRIORITY,
    ParameterSpec("arrival_feedback_tolerance", _CONTROLLER.arrival_feedback_tolerance,
                  "feedback within this of the reference: arrived, m", POSITIVE, settable=True),
    ParameterSpec("start_enabled", _CONTROLLER.start_enabled, "enable motion at start", BOOL),
    ParameterSpec("max_feed", _LIMITER.max_feed, "maximum Cartesian feed, m/s", POSITIVE),
    ParameterSpec("default_feed", _LIMITER.default_feed, "feed when a setpoint gives 0, m/s", POSITIVE),
    ParameterSpec("max_accel", _LIMITER.max_accel, "Cartesian acceleration limit, m/s^2", POSITIVE),
    ParameterSpec("max_beta_rate", _LIMITER.max_beta_rate, "beta rate limit, rad/s", POSITIVE),
    ParameterSpec("max_beta_accel", _LIMITER.max_beta_accel, "beta acceleration limit, rad/s^2", POSITIVE),
    ParameterSpec("arrival_tolerance", _LIMITER.arrival_tolerance,
                  "reference within this of the goal counts as arrived, m or rad", POSITIVE),
    ParameterSpec("blend_tolerance", 5e-4,
                  "streamed trajectories: distance to an intermediate waypoint at which the path blends "
                  "into the next one (G64-like), m; 0 = exact stop at each (G61). 0.5 mm on the "
                  "machine; trajectory.LimiterConfig's default 0 is the offline limiter's, whose part-"
                  "program waypoints carry their own G61 / G64 P", NON_NEGATIVE),
    ParameterSpec("lookahead_s", _CONTROLLER.lookahead_s,
                  "horizon of the own monitor's look-ahead pose at the reference's speed, s", POSITIVE),
    ParameterSpec("max_trajectory_points", _CONTROLLER.max_trajectory_points,
                  "most waypoints of one ToolTrajectory; a longer one is refused (REFUSED_TOO_LARGE), "
                  "waypoints", integer_within(1, 10_000_000)),
    ParameterSpec("intake_points_per_period", _CONTROLLER.intake_points_per_period,
                  "most command points checked per control period (about 15 us each); a trajectory "
                  "of N waypoints starts after N / this periods, points", integer_within(1, 100_000)),
    *MACHINE_THRESHOLDS,
    *_safety_specs("command_timeout_s", "require_watchdog", "watchdog_timeout_s",
                   "following_error_limit", "feedback_timeout_s"),
    DIAGNOSTIC_PERIOD,
))
"""pkm_controller (nodes/controller_node.py; config/controller.yaml)."""

WATCHDOG = ParameterTable(topics.WATCHDOG_NODE, (
    MACHINE_FILE,
    ParameterSpec("loop_rate_hz", MACHINE_RATE_HZ,
                  "rate of the loop that takes and evaluates every sample (the control rate), Hz",
                  within(1.0, 5000.0, "Hz")),
    REALTIME_PRIORITY,
    ParameterSpec("lookahead_s", 0.02,
                  "horizon of the look-ahead pose that tells approaching from leaving, s", POSITIVE),
    ParameterSpec("stale_publish_rate_hz", 50.0,
                  "rate of STALE_INPUT margins while an input is stale, Hz", POSITIVE),
    *MACHINE_THRESHOLDS,
    *_safety_specs(stale_timeout_s="watchdog_stale_timeout_s"),
    DIAGNOSTIC_PERIOD,
))
"""pkm_watchdog (nodes/watchdog_node.py; config/watchdog.yaml)."""

_FAULTS = plant_model.FaultInjection()
_SCHEDULER = plant_core.SchedulerConfig()

PLANT = ParameterTable(topics.PLANT_NODE, (
    MACHINE_FILE,
    ParameterSpec("plant_rate_hz", 1.0 / _field_default(plant_model.PlantConfig, "period_s"),
                  "servo rate of the model (its integration step), Hz (LinuxCNC's servo period: 1 ms)",
                  within(10.0, 10000.0, "Hz")),
    ParameterSpec("publish_rate_hz", MACHINE_RATE_HZ,
                  "rate of the loop that steps the model and publishes joint_states and tool_pose, Hz "
                  "(<= plant_rate_hz; the model sub-steps at plant_rate_hz)", POSITIVE),
    REALTIME_PRIORITY,
    *_safety_specs(command_timeout_s="plant_command_timeout_s",
                   following_error_limit="plant_following_error_limit"),
    ParameterSpec("position_gain", _field_default(plant_model.AxisConfig, "position_gain"),
                  "position loop gain, 1/s", POSITIVE),
    ParameterSpec("drive_lag_s", _field_default(plant_model.AxisConfig, "drive_lag_s"),
                  "first-order lag of the velocity loop, s", NON_NEGATIVE),
    ParameterSpec("encoder_resolution", _field_default(plant_model.AxisConfig, "encoder_resolution"),
                  "encoder resolution, m", NON_NEGATIVE),
    ParameterSpec("extrapolation_horizon_s", _SCHEDULER.extrapolation_horizon_s,
                  "a command is extrapolated by its velocity for at most this long, s; then it is held "
                  "(a late controller near the end of a move must not drag the axes past the goal)",
                  NON_NEGATIVE),
    ParameterSpec("input_wait_s", _SCHEDULER.input_wait_s,
                  "the simulation runs up to this far behind real time while it waits for commands "
                  "(after a stall of the plant's own loop: for the commands due during it), s",
                  NON_NEGATIVE),
    ParameterSpec("drive_headroom", 1.5,
                  "drive velocity and acceleration capability / the machine's joint limits (>= 1): the "
                  "controller plans up to the joint limits, the drive needs room to correct",
                  Rule("a finite number >= 1", lambda value: _number(value) and value >= 1.0)),
    ParameterSpec("tool_load", (0.0, 0.0, 0.0), "tool load: fx N, fy N, torque about j N m",
                  Rule("three finite numbers",
                       lambda value: len(value) == 3 and all(_number(v) for v in value))),
    ParameterSpec("lost_feedback", _FAULTS.lost_feedback,
                  "fault injection: publish NaN positions", BOOL, settable=True),
    ParameterSpec("stuck_axis", _FAULTS.stuck_axis, "fault injection: index of a stuck axis, -1 none",
                  Rule("-1, 0, 1 or 2", lambda value: value in (-1, 0, 1, 2) and not isinstance(value, bool)),
                  settable=True),
    ParameterSpec("noise_std", _FAULTS.noise_std, "fault injection: position noise, m",
                  Rule("in [0, 0.01) m", lambda value: _number(value) and 0.0 <= value < 0.01),
                  settable=True),
    ParameterSpec("seed", _FAULTS.seed, "seed of the noise"),
    DIAGNOSTIC_PERIOD,
))
"""pkm_plant (nodes/plant_node.py; config/plant.yaml). Fault injection is settable at run time."""


def _topic_list(value: Any) -> bool:
    names = [t for t in value if t]
    return "*" not in names or names == ["*"]


RECORDER = ParameterTable(topics.RECORDER_NODE, (
    ParameterSpec("output_path", "", "bag file; empty = bags/<UTC time>_<run_name>.mcap"),
    ParameterSpec("run_name", "run", "run name used in the default bag file name",
                  Rule("a non-empty name", lambda value: bool(str(value).strip()))),
    ParameterSpec("topics", ("",), "topics to record; empty = the machine's topics, ['*'] = all",
                  Rule("topic names, or '*' (all topics) alone", _topic_list)),
    ParameterSpec("flush_period_s", DEFAULT_FLUSH_PERIOD_S,
                  "period of flush + fsync, s: bounds what a crash loses",
                  Rule("in (0, 10] s", lambda value: _number(value) and 0.0 < value <= 10.0)),
    ParameterSpec("chunk_size", DEFAULT_CHUNK_SIZE, "uncompressed bytes per MCAP chunk at most",
                  Rule(">= 1024 bytes", lambda value: isinstance(value, int) and value >= 1024)),
))
"""pkm_recorder (nodes/recorder_node.py; no YAML file: `./pkm up` and `./pkm record` pass -p)."""

PLAYER = ParameterTable("pkm_player", (
    ParameterSpec("bag", "", "the MCAP bag to play",
                  Rule("a bag file (not empty)", lambda value: bool(value))),
    ParameterSpec("rate", 1.0, "playback rate factor (2.0 = twice as fast)", POSITIVE),
    ParameterSpec("start_offset_s", 0.0, "skip this many seconds from the bag's first message, s",
                  NON_NEGATIVE),
    ParameterSpec("loop", False, "play the bag again and again until stopped", BOOL),
    ParameterSpec("topics", ("",), "topics to play; empty = all"),
    ParameterSpec("remap", ("",), "topic remaps OLD:=NEW"),
    ParameterSpec("restamp", "auto", "rewrite header.stamp to now: auto (pkm setpoints and trajectories), "
                  "all (every Header type), none",
                  Rule(f"one of {', '.join(RESTAMP_MODES)}", lambda value: value in RESTAMP_MODES)),
    ParameterSpec("delay_s", 0.5, "wait this long after matching, before the first message, s", NON_NEGATIVE),
    ParameterSpec("wait_for_subscribers_s", 5.0,
                  "wait up to this long until every topic has a subscriber, s; 0 = do not wait",
                  NON_NEGATIVE),
    ParameterSpec("min_subscribers", 1,
                  "subscribers each topic must have before playing starts (e.g. 2 for a node and a "
                  "recorder)", Rule("an integer >= 1", lambda value: isinstance(value, int) and value >= 1)),
))
"""pkm_player (nodes/player_node.py; every parameter fixed for the run)."""

AGGREGATOR = ParameterTable(topics.AGGREGATOR_NODE, (
    ParameterSpec("config_file", "",
                  "analyzers YAML (diagnostic_aggregator's format); empty = config/aggregator.yaml"),
    DIAGNOSTIC_PERIOD,
))
"""pkm_diagnostic_aggregator (nodes/aggregator_node.py; it reads config/aggregator.yaml itself)."""

_SCENE = scene.SceneConfig()

SCENE = ParameterTable(topics.SCENE_NODE, (
    MACHINE_FILE,
    ParameterSpec("publish_rate_hz", 20.0,
                  "rate of /pkm/scene and /pkm/tool_transform, Hz (a viewer's rate, normal scheduling; "
                  "each period takes only the newest joint state, pose and margins)",
                  within(1.0, 60.0, "Hz")),
    ParameterSpec("path_rate_hz", 2.0,
                  "rate of /pkm/scene/path (the whole path travelled each time), Hz",
                  within(0.1, 30.0, "Hz")),
    ParameterSpec("path_max_points", _SCENE.path_max_points,
                  "points of the path travelled kept (the oldest go first)", integer_within(2, 100_000)),
    ParameterSpec("path_min_spacing_m", _SCENE.path_min_spacing_m,
                  "a path point is kept when this far (x-y) from the last one or when its margin band "
                  "changes, m", POSITIVE),
    DIAGNOSTIC_PERIOD,
))
"""pkm_scene (nodes/scene_node.py; config/scene.yaml)."""

VIEWER = ParameterTable(topics.VIEWER_NODE, (
    ParameterSpec("host", live_view.DEFAULT_HOST,
                  "address the Foxglove WebSocket server binds to (localhost unless asked: it serves "
                  "the machine's services to whoever connects)",
                  Rule("a non-empty address", lambda value: bool(str(value).strip()))),
    ParameterSpec("port", live_view.DEFAULT_PORT,
                  "TCP port of the Foxglove WebSocket server (0 = any free port)",
                  integer_within(0, 65535)),
    DIAGNOSTIC_PERIOD,
))
"""pkm_foxglove (nodes/foxglove_node.py; no YAML file: `./pkm up --foxglove` and `./pkm view` pass -p)."""

LAUNCHER = ParameterTable("pkm_launcher", (
    ParameterSpec("discovery_wait_s", 3.5,
                  "how long `./pkm up` and `./pkm replay` watch the ROS graph for a machine already "
                  "up before starting, s (measured on one host: 0.1 s, or 2.6-3.3 s when the first "
                  "discovery announcements are missed and the next periodic ones come)",
                  within(0.2, 10.0, "s")),
    ParameterSpec("silence_timeout_s", 3.0,
                  "a node whose diagnostics (1 Hz heartbeat) are not seen for this long is reported "
                  "and the machine is stopped, s",
                  within(1.5, 60.0, "s")),
))
"""pkm_launcher: the probe node of `./pkm up` (launcher.py, machine_probe.py; no YAML file, the
CLI sets them: --discovery-wait, --silence-timeout)."""

TABLES = (CONTROLLER, WATCHDOG, PLANT, RECORDER, PLAYER, AGGREGATOR, SCENE, VIEWER, LAUNCHER)
"""Every node's table."""
