"""`bag plot`: the figures of a run, from a bag of rosbags-serialised machine messages."""

from __future__ import annotations

import math

import numpy as np

from pkm_controller.bag import schemas
from pkm_controller.bag.plot import load_series, plot_bag
from pkm_controller.bag.writer import BagWriter
from test_recorder_support import rosbags_typestore

STORE = rosbags_typestore()
T = STORE.types
PNG = b"\x89PNG\r\n\x1a\n"


def header(i: int):
    # Stamped as they are recorded: 2 ms apart (the plot's times are the header stamps).
    t_ns = 1_000_000_000_000 + i * 2_000_000
    stamp = T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id="pkm_base")


def machine_bag(path, steps: int = 200, stall: tuple[int, int] | None = None):
    """A bag of `steps` control periods; stall=(first, last): the recorder received the messages of
    those periods all at once, at the end of the stall (their log_time), as a stalled recorder does."""
    writer = BagWriter(path, min_free_bytes=0)
    types = {
        "/pkm_controller/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/pkm/margins/commanded": "pkm_interfaces/msg/SingularityMargins",
        "/pkm_controller/controller_state": "pkm_interfaces/msg/ControllerState",
        "/pkm/tool_pose": "geometry_msgs/msg/PoseStamped",
    }
    channel = {t: writer.add_topic(t, schemas.full_definition(ty), [], "") for t, ty in types.items()}
    zero3 = np.zeros(3)
    for i in range(steps):
        t_ns = 1_000_000_000_000 + i * 2_000_000
        q = [0.001 * i, -0.001 * i, 0.0005 * i]
        point = T["trajectory_msgs/msg/JointTrajectoryPoint"](
            positions=np.array(q), velocities=zero3, accelerations=np.zeros(0), effort=np.zeros(0),
            time_from_start=T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0))
        messages = {
            "/pkm_controller/joint_trajectory": T["trajectory_msgs/msg/JointTrajectory"](
                header=header(i), joint_names=["rho1", "rho2", "rho3"], points=[point]),
            "/joint_states": T["sensor_msgs/msg/JointState"](
                header=header(i), name=["rho1", "rho2", "rho3"], position=np.array(q) - 1e-5,
                velocity=zero3, effort=zero3),
            "/pkm/margins/commanded": T["pkm_interfaces/msg/SingularityMargins"](
                header=header(i), source="commanded", x=0.0, y=0.0, beta=0.0, lambda_1=1.0 - i / 400,
                lambda_2=1.0 + i / 400, det_a=1.0, serial_1=1.0, serial_2=1.0, m_a=0.8, m_b=0.9,
                margin=1.0 - i / 150, binding="lambda_1", lambda_min=1 / 3, lambda_max=3.0, leg3_min=0.2,
                decelerate_threshold=0.15, halt_threshold=0.03, leaving_multiplier=1.5,
                velocity_scale=1.0, status=0 if i < 120 else 1, reason=""),
            "/pkm_controller/controller_state": T["pkm_interfaces/msg/ControllerState"](
                header=header(i), joint_names=[], reference_positions=np.zeros(0),
                reference_velocities=np.zeros(0), feedback_positions=np.zeros(0),
                error_positions=np.array([1e-6 * i, 0.0, -1e-6]),
                reference_tool=np.array([0.01 * math.cos(i / 30), 0.01 * math.sin(i / 30), 0.0]),
                feedback_tool=zero3, error_tool=zero3, goal_tool=zero3, mode=2,
                status=0 if i < 150 else 4, reason="" if i < 150 else "outside the workspace",
                last_command_stamp=header(i).stamp, arrived=False, refused_index=-1),
        }
        point_xy = T["geometry_msgs/msg/Point"](x=0.01 * math.cos(i / 30), y=0.01 * math.sin(i / 30), z=0.0)
        pose = T["geometry_msgs/msg/PoseStamped"](
            header=header(i), pose=T["geometry_msgs/msg/Pose"](
                position=point_xy,
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)))
        messages["/pkm/tool_pose"] = pose
        log_ns = t_ns
        if stall is not None and stall[0] <= i <= stall[1]:
            log_ns = 1_000_000_000_000 + stall[1] * 2_000_000
        for topic, msg in messages.items():
            writer.write(channel[topic], bytes(STORE.serialize_cdr(msg, types[topic])), log_ns, t_ns)
    writer.close()


def test_series_hold_the_recorded_values_and_events(tmp_path):
    bag = tmp_path / "run.mcap"
    machine_bag(bag)
    series = load_series(bag)
    assert len(series.command) == 200 and series.command[10] == [0.01, -0.01, 0.005]
    assert series.measured_t[1] - series.measured_t[0] == 0.002
    assert len(series.margins["/pkm/margins/commanded"]["margin"]) == 200
    # One margin status change (decelerate) and one controller refusal.
    assert [round(t, 3) for t, _ in series.events] == [0.24, 0.3]
    assert "outside the workspace" in series.events[1][1]


def test_plot_writes_the_four_figures_next_to_the_bag(tmp_path):
    bag = tmp_path / "run.mcap"
    machine_bag(bag, steps=60)
    written = plot_bag(bag)
    assert [p.name for p in written] == ["joints.png", "tracking_error.png", "margins.png", "tool_path.png"]
    for path in written:
        assert path.parent == tmp_path / "run_plots"
        assert path.read_bytes().startswith(PNG) and path.stat().st_size > 10_000


def test_the_figure_and_the_summary_use_the_header_stamps_and_agree(tmp_path):
    # A recorder stall (periods 50-120 received at once) must not bend the time axis, and the
    # tracking error figure shows the values the summary reports.
    from pkm_controller.bag.summary import summarise_bag

    bag = tmp_path / "stalled.mcap"
    machine_bag(bag, stall=(50, 120))
    series = load_series(bag)
    assert np.allclose(np.diff(series.error_t), 0.002)
    assert np.allclose(np.diff(series.measured_t), 0.002)
    summary = summarise_bag(str(bag))
    assert float(np.abs(np.array(series.error)).max()) == summary["joint_error_max"]
    assert [round(t, 3) for t, _ in series.events] == [0.24, 0.3]
    assert [round(t, 3) for t, _ in summary["events"] if "controller" in _][:1] == [0.3]


def test_the_summary_reads_a_bag_without_ros(tmp_path):
    # bag/ never imports rclpy: the summary decodes with pkm_controller.cdr.
    import subprocess
    import sys

    bag = tmp_path / "run.mcap"
    machine_bag(bag)
    code = ("import sys\nfrom pkm_controller.bag.summary import format_summary, summarise_bag\n"
            f"text = format_summary(summarise_bag({str(bag)!r}))\n"
            "ros = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py', "
            "'pkm_interfaces'))\n"
            "print('ROS', ros, 'EVENTS', text.count('t = '))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert "ROS [] EVENTS 2" in out.stdout, out.stdout + out.stderr
