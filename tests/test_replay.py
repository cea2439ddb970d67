"""The player: recorded timing, rate factor, start offset, topic selection, remapping and
restamping; the reference bag in bags/reference/ replays into a recorder and comes back equal."""

from __future__ import annotations

import itertools
import struct
import time
from pathlib import Path

import pytest

from conftest import FAST_DISCOVERY, REPO_ROOT, python_module, wait_for
from pkm_controller.bag.reader import read_bag
from test_recorder_support import decode_bag

REFERENCE_DIR = REPO_ROOT / "bags" / "reference"


def reference_bag() -> Path:
    bags = sorted(REFERENCE_DIR.glob("*.mcap"))
    assert bags, f"no reference bag in {REFERENCE_DIR}"
    return bags[0]


# --- pure logic (no ROS graph) -------------------------------------------------------------

def test_restamp_patches_only_the_header_stamp():
    from pkm_controller.nodes.player_node import restamp

    data = b"\x00\x01\x00\x00" + struct.pack("<iI", 12, 34) + b"rest-of-message"
    out = restamp(data, 5_000_000_007)
    assert out[:4] == data[:4] and out[12:] == data[12:]
    assert struct.unpack_from("<iI", out, 4) == (5, 7)
    big_endian = b"\x00\x00\x00\x00" + struct.pack(">iI", 1, 2) + b"x"
    assert struct.unpack_from(">iI", restamp(big_endian, 3_000_000_004), 4) == (3, 4)
    assert restamp(b"\x00\x07\x00\x00" + b"\x00" * 8, 1) == b"\x00\x07\x00\x00" + b"\x00" * 8  # not plain CDR


def test_header_detection_and_remap_parsing():
    from pkm_controller import errors
    from pkm_controller.bag import schemas
    from pkm_controller.nodes.player_node import parse_remaps, starts_with_header

    assert starts_with_header(schemas.full_definition("pkm_interfaces/msg/ToolSetpoint").text)
    # ControllerState's Header comes after its constants.
    assert starts_with_header(schemas.full_definition("pkm_interfaces/msg/ControllerState").text)
    assert not starts_with_header(schemas.full_definition("rcl_interfaces/msg/Log").text)
    assert parse_remaps(["/a:=/b", "c:=d"]) == {"/a": "/b", "/c": "/d"}
    with pytest.raises(errors.InputError):
        parse_remaps(["/a=/b"])


def test_plan_applies_offset_selection_and_restamp_rule():
    from pkm_controller.nodes.player_node import make_plan

    bag = reference_bag()
    everything, _ = read_bag(bag)
    first = everything[0].log_time
    plan = make_plan(bag, [], {}, 0.5, "auto")
    assert plan.first_ns == first + 500_000_000
    assert all(m.log_time >= plan.first_ns for m in plan.messages)
    assert len(plan.messages) == sum(1 for m in everything if m.log_time >= first + 500_000_000)
    types = {m.channel.topic: m.channel.type_name for m in plan.messages}
    commands = ("pkm_interfaces/msg/ToolSetpoint", "pkm_interfaces/msg/ToolTrajectory")
    assert plan.restamped == {t for t, ty in types.items() if ty in commands}
    assert make_plan(bag, [], {}, 0.0, "none").restamped == frozenset()


# --- over DDS --------------------------------------------------------------------------------

def record_replay(spawn, tmp_path: Path, name: str, *replay_args: str, record_topics: str = "['*']",
                  timeout_s: float = 60) -> Path:
    out = tmp_path / f"{name}.mcap"
    recorder = spawn(python_module("pkm_controller.nodes.recorder_node", "--ros-args",
                                   "-p", f"output_path:={out}", "-p", f"topics:={record_topics}"),
                     timeout_s=timeout_s + 30, name="recorder")
    assert wait_for(lambda: "recording to" in recorder.output(), 20), recorder.output()
    player = spawn(python_module("pkm_controller.cli.main", "replay", *FAST_DISCOVERY, *replay_args),
                   timeout_s=timeout_s, name="player")
    assert wait_for(lambda: not player.running(), timeout_s), player.output()
    assert player.popen.returncode == 0, player.output()
    time.sleep(0.7)
    assert recorder.stop() == 0, recorder.output()
    return out


@pytest.mark.ros
@pytest.mark.slow
def test_reference_bag_replays_with_its_timing_and_contents(spawn, tmp_path):
    bag = reference_bag()
    original, _ = read_bag(bag)
    # The player's own /rosout is not part of the bag's content.
    names = sorted({m.channel.topic for m in original if m.channel.topic != "/rosout"})
    replayed_path = record_replay(spawn, tmp_path, "replayed", str(bag), "--restamp", "none", "--rate", "2",
                                  record_topics="[" + ",".join(names) + "]")
    replayed, _ = read_bag(replayed_path)
    decode_bag(replayed_path)  # every message decodes in rosbags
    for topic in {m.channel.topic for m in original} - {"/rosout"}:
        before = [m for m in original if m.channel.topic == topic]
        after = [m for m in replayed if m.channel.topic == topic]
        assert [m.data for m in after] == [m.data for m in before], topic  # byte-exact, in order
        if len(before) > 10:
            span_before = (before[-1].log_time - before[0].log_time) * 1e-9
            span_after = (after[-1].log_time - after[0].log_time) * 1e-9
            assert span_after == pytest.approx(span_before / 2, abs=0.05 + 0.02 * span_before), topic


@pytest.mark.ros
def test_replay_rate_selection_remap_and_restamp(spawn, tmp_path):
    bag = reference_bag()
    original, _ = read_bag(bag)
    setpoints = [m for m in original if m.channel.type_name == "pkm_interfaces/msg/ToolSetpoint"]
    assert setpoints, "the reference bag must hold tool setpoints"
    topic = setpoints[0].channel.topic
    started_ns = time.time_ns()
    out = record_replay(spawn, tmp_path, "remapped", str(bag), "--rate", "4", "--topics", topic,
                        "--remap", f"{topic}:=/replayed/setpoint", record_topics="[/replayed/setpoint]")
    replayed, _ = read_bag(out)
    assert set(decode_bag(out)) == {"/replayed/setpoint"}  # and every message decodes in rosbags
    assert len(replayed) == len(setpoints)
    for before, after in zip(setpoints, replayed, strict=True):
        assert after.data[12:] == before.data[12:]  # the message itself is unchanged
        sec, nanosec = struct.unpack_from("<iI", after.data, 4)
        assert sec * 1_000_000_000 + nanosec >= started_ns  # header.stamp rewritten to "now"
    if len(setpoints) > 2:
        span_before = (setpoints[-1].log_time - setpoints[0].log_time) * 1e-9
        span_after = (replayed[-1].log_time - replayed[0].log_time) * 1e-9
        assert span_after == pytest.approx(span_before / 4, abs=0.1)


def _joint_commands(bag: Path) -> list[tuple[float, float, float]]:
    from test_recorder_support import rosbags_typestore

    store = rosbags_typestore()
    messages, _ = read_bag(bag, {"/pkm_controller/joint_trajectory"})
    out = []
    for message in messages:
        msg = store.deserialize_cdr(message.data, "trajectory_msgs/msg/JointTrajectory")
        out.append(tuple(float(v) for v in msg.points[0].positions))
    return out


def _holds(commands: list[tuple[float, float, float]], samples: int = 25) -> list[tuple[float, ...]]:
    """The positions the command rests at (unchanged for `samples` periods), in order."""
    holds: list[tuple[float, ...]] = []
    run = 1
    for previous, current in itertools.pairwise(commands):
        run = run + 1 if current == previous else 1
        moved = not holds or max(abs(a - b) for a, b in zip(holds[-1], current, strict=True)) > 1e-9
        if run == samples and moved:
            holds.append(current)
    return holds


@pytest.mark.ros
@pytest.mark.slow
def test_replaying_the_setpoints_into_a_live_machine_re_runs_the_part(spawn, tmp_path):
    """The reference bag's setpoints, replayed into `pkm up`, give the same joint commands: the
    same rest positions (IK of the same poses) and a path within the plant's following-error
    bound of the recorded one."""
    import numpy as np

    from pkm_controller.machine import load_machine

    bag = reference_bag()
    new_bag = tmp_path / "rerun.mcap"
    machine = spawn(python_module("pkm_controller.cli.main", "up", *FAST_DISCOVERY, "--bag", str(new_bag),
                                  "--run-name", "rerun"), timeout_s=120, name="machine")
    assert wait_for(lambda: "machine up" in machine.output(), 60), machine.output()
    # Two subscribers before playing: the controller and the machine's recorder (discovery of
    # the player by each is independent, and a volatile sample sent before a match is lost).
    player = spawn(python_module("pkm_controller.cli.main", "replay", str(bag), *FAST_DISCOVERY,
                                 "--topics", "/pkm/tool_setpoint", "--min-subscribers", "2",
                                 "--wait-subscribers", "20"), timeout_s=90, name="player")
    assert wait_for(lambda: not player.running(), 80), player.output()
    assert player.popen.returncode == 0, player.output()
    assert "no subscriber yet" not in player.output()
    time.sleep(4.0)  # the last move completes
    assert machine.stop(grace_s=15) == 0, machine.output()

    decoded = decode_bag(new_bag)  # the machine's bag opens in rosbags and every message decodes
    assert {"/joint_states", "/pkm_controller/controller_state", "/pkm/tool_setpoint"} <= set(decoded)
    assert len(decoded["/pkm/tool_setpoint"]) == 3
    before, after = _joint_commands(bag), _joint_commands(new_bag)
    holds_before, holds_after = _holds(before), _holds(after)
    assert len(holds_before) >= 3
    # Same rest positions in the same order: the IK of the same setpoints (to float rounding).
    assert len(holds_after) == len(holds_before), (holds_before, holds_after)
    assert np.allclose(holds_after, holds_before, rtol=0, atol=1e-9), (holds_before, holds_after)
    tolerance = load_machine().safety.plant_following_error_limit  # the plant's own fault bound
    path_before = np.array(before)
    worst = max(float(np.min(np.linalg.norm(path_before - np.array(p), axis=1))) for p in after[::3])
    assert worst <= tolerance, f"replayed joint commands leave the recorded path by {worst:.2e} m"
