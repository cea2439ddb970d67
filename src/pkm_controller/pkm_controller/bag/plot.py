"""PNG figures of a recorded machine run.

- joints.png: joint commands (first point of each JointTrajectory) against measured
  `/joint_states`, metres.
- tracking_error.png: the controller's tracking error per joint (ControllerState.error_positions:
  the reference in force at the feedback's stamp minus the feedback), micrometres, the same values
  the run summary reports.
- margins.png: the watchdog's combined margin against its decelerate and halt thresholds, the
  velocity amplification factors against the lambda band and the leg-3 margins against leg3_min,
  commanded and measured, with watchdog events (status changes of the margins, controller
  refusals and halts) marked.
- tool_path.png: the measured tool path and the reference in the plane over the useful-workspace
  square of the machine file.

Times are the messages' header stamps (s from the first one), not the recorder's receipt times:
a recorder that fell behind for a moment must not look like a tracking error.
Messages are read with `bag.reader` (indexed, or salvaged by a linear scan when a killed recorder
left the bag unindexed) and decoded with `rosbags` from the definitions stored in the bag itself
(no ROS environment needed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pkm_controller import errors, topics
from pkm_controller.bag.reader import ChannelInfo, read_bag

JOINT_COMMANDS = topics.JOINT_COMMANDS.name
JOINT_STATES = topics.JOINT_STATES.name
CONTROLLER_STATE = topics.CONTROLLER_STATE.name
TOOL_POSE = topics.TOOL_POSE.name
MARGINS = (topics.MARGINS_COMMANDED.name, topics.MARGINS_MEASURED.name)


@dataclass
class RunSeries:
    """Time series of one run; times in s from the bag's first message."""

    error_t: list[float] = field(default_factory=list)
    error: list[list[float]] = field(default_factory=list)
    command_t: list[float] = field(default_factory=list)
    command: list[list[float]] = field(default_factory=list)
    measured_t: list[float] = field(default_factory=list)
    measured: list[list[float]] = field(default_factory=list)
    pose_xy: list[tuple[float, float]] = field(default_factory=list)
    reference_xy: list[tuple[float, float]] = field(default_factory=list)
    margins: dict[str, dict[str, list[float]]] = field(default_factory=dict)
    events: list[tuple[float, str]] = field(default_factory=list)


MARGIN_FIELDS = ("margin", "lambda_1", "lambda_2", "m_a", "m_b", "decelerate_threshold",
                 "halt_threshold", "leaving_multiplier", "lambda_min", "lambda_max", "leg3_min", "status")


def _typestore_for(channels: list[ChannelInfo]) -> Any:
    """Jazzy's types plus the bag's own definitions (custom pkm_interfaces types included)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for channel in channels:
        if channel.type_name not in store.types and channel.definition:
            types.update(get_types_from_msg(channel.definition, channel.type_name))
    if types:
        store.register(types)
    return store


def load_series(bag: Path) -> RunSeries:
    """Read what the figures need from a bag (indexed or not). Raises BagError if it cannot be read."""
    series = RunSeries()
    wanted = {JOINT_COMMANDS, JOINT_STATES, CONTROLLER_STATE, TOOL_POSE, *MARGINS}
    last_status: dict[str, int] = {}
    raw_messages, report = read_bag(bag, wanted)
    try:
        store = _typestore_for([c for c in report.channels.values() if c.topic in wanted])
        t0: int | None = None
        for raw in raw_messages:
            topic = raw.channel.topic
            log_time = raw.log_time
            msg: Any = store.deserialize_cdr(raw.data, raw.channel.type_name)
            stamp_ns = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
            stamp_ns = stamp_ns or log_time  # an unstamped message: its receipt time
            t0 = stamp_ns if t0 is None else t0
            t = (stamp_ns - t0) * 1e-9
            if topic == JOINT_COMMANDS and msg.points:
                series.command_t.append(t)
                series.command.append([float(v) for v in msg.points[0].positions])
            elif topic == JOINT_STATES and len(msg.position):
                series.measured_t.append(t)
                series.measured.append([float(v) for v in msg.position])
            elif topic == TOOL_POSE:
                series.pose_xy.append((float(msg.pose.position.x), float(msg.pose.position.y)))
            elif topic == CONTROLLER_STATE:
                series.reference_xy.append((float(msg.reference_tool[0]), float(msg.reference_tool[1])))
                if len(msg.error_positions) == 3:
                    series.error_t.append(t)
                    series.error.append([float(v) for v in msg.error_positions])
                if msg.status != last_status.get(topic, 0):
                    series.events.append((t, f"controller status {msg.status}: {msg.reason}"))
                last_status[topic] = int(msg.status)
            elif topic in MARGINS:
                values = series.margins.setdefault(topic, {k: [] for k in ("t", *MARGIN_FIELDS)})
                values["t"].append(t)
                for name in MARGIN_FIELDS:
                    values[name].append(float(getattr(msg, name)))
                if int(msg.status) != last_status.get(topic, 0):
                    series.events.append((t, f"{topic.rsplit('/', 1)[1]} status {msg.status}"))
                last_status[topic] = int(msg.status)
    except errors.PkmError:
        raise
    except Exception as error:  # rosbags raises its own error classes for undecodable messages
        raise errors.BagError(f"cannot decode {bag} for plotting: {error}") from error
    return series


def _workspace_corners(machine_file: str | None) -> list[tuple[float, float]] | None:
    try:
        from pkm_controller.machine import load_machine

        workspace = load_machine(machine_file).workspace
    except (errors.PkmError, ImportError, OSError):
        return None
    if workspace is None:
        return None
    corners = list(workspace.corners())
    return [*corners, corners[0]]  # closed outline


def _mark_events(axes: Any, events: list[tuple[float, str]]) -> None:
    for number, (t, label) in enumerate(events[:200]):  # a flapping status must not bury the plot
        axes.axvline(t, color="tab:red", alpha=0.35, linewidth=0.8,
                     label="watchdog / controller event" if number == 0 else None)
        del label


def plot_bag(bag: str | Path, output_dir: str | Path | None = None,
             machine_file: str | None = None) -> list[Path]:
    """Write the figures of a bag; returns their paths. Default dir: <bag stem>_plots/ next to it.

    Figures whose topics are absent from the bag are skipped.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bag = Path(bag)
    out = Path(output_dir) if output_dir is not None else bag.with_name(f"{bag.stem}_plots")
    out.mkdir(parents=True, exist_ok=True)
    series = load_series(bag)
    written: list[Path] = []
    names = topics.JOINT_NAMES

    if series.command or series.measured:
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 7))
        cmd = np.array(series.command).reshape(-1, 3) if series.command else np.zeros((0, 3))
        mea = np.array(series.measured)[:, :3] if series.measured else np.zeros((0, 3))
        for j, ax in enumerate(axes):
            if len(cmd):
                ax.plot(series.command_t, cmd[:, j], label="command", linewidth=1.2)
            if len(mea):
                ax.plot(series.measured_t, mea[:, j], "--", label="measured", linewidth=1.0)
            ax.set_ylabel(f"{names[j]} (m)")
            _mark_events(ax, series.events)
            ax.grid(alpha=0.3)
        axes[0].legend(loc="best", fontsize=8)
        axes[-1].set_xlabel("time (s)")
        fig.suptitle("Joint command vs measured state")
        written.append(_save(fig, out / "joints.png"))

    if series.error:
        fig, ax = plt.subplots(figsize=(9, 4))
        err = np.array(series.error)
        for j in range(3):
            ax.plot(series.error_t, err[:, j] * 1e6, label=names[j], linewidth=1.0)
        _mark_events(ax, series.events)
        ax.set_xlabel("time (s, header stamps)")
        ax.set_ylabel("reference - measured (um)")
        ax.set_title(f"Tracking error (controller state; max |e| {np.nanmax(np.abs(err)) * 1e6:.1f} um)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        written.append(_save(fig, out / "tracking_error.png"))

    if series.margins:
        fig, axes = plt.subplots(3, 1, sharex=True, figsize=(9, 8))
        for topic, values in sorted(series.margins.items()):
            label = topic.rsplit("/", 1)[1]
            axes[0].plot(values["t"], values["margin"], label=f"margin ({label})")
            axes[1].plot(values["t"], values["lambda_1"], label=f"lambda_1 ({label})")
            axes[1].plot(values["t"], values["lambda_2"], label=f"lambda_2 ({label})")
            axes[2].plot(values["t"], values["m_a"], label=f"m_a ({label})")
            axes[2].plot(values["t"], values["m_b"], label=f"m_b ({label})")
        first = next(iter(series.margins.values()))
        axes[0].plot(first["t"], first["decelerate_threshold"], "k--", label="decelerate threshold")
        axes[0].plot(first["t"], first["halt_threshold"], "k:", label="halt threshold")
        axes[0].plot(first["t"], np.array(first["halt_threshold"]) * np.array(first["leaving_multiplier"]),
                     color="grey", linestyle="-.", label="halt threshold when leaving")
        axes[1].plot(first["t"], first["lambda_min"], "k:", label="lambda_min")
        axes[1].plot(first["t"], first["lambda_max"], "k--", label="lambda_max")
        axes[2].plot(first["t"], first["leg3_min"], "k:", label="leg3_min")
        for ax, ylabel in zip(axes, ("combined margin (-)", "lambda (-)", "leg 3 margins (-)"), strict=True):
            ax.set_ylabel(ylabel)
            _mark_events(ax, series.events)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
        axes[-1].set_xlabel("time (s)")
        fig.suptitle("Singularity margins against thresholds (red: watchdog events)")
        written.append(_save(fig, out / "margins.png"))

    if series.pose_xy or series.reference_xy:
        fig, ax = plt.subplots(figsize=(7, 7))
        corners = _workspace_corners(machine_file)
        if corners:
            xs, ys = zip(*corners, strict=True)
            ax.fill(xs, ys, color="tab:green", alpha=0.12, label="useful workspace")
            ax.plot(xs, ys, color="tab:green", linewidth=1.0)
        if series.reference_xy:
            xs, ys = zip(*series.reference_xy, strict=True)
            ax.plot(xs, ys, label="reference", linewidth=1.2)
        if series.pose_xy:
            xs, ys = zip(*series.pose_xy, strict=True)
            ax.plot(xs, ys, "--", label="measured (direct kinematics)", linewidth=1.0)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_title("Tool path in the plane")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        written.append(_save(fig, out / "tool_path.png"))
    return written


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
