"""The MCAP writer, reader, repair and info on bags of rosbags-serialised messages (no ROS graph).

Messages are built and serialised with `rosbags` (an independent CDR implementation), written
with the project's writer, and read back with rosbags' AnyReader and with the `mcap` library.
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from pkm_controller import errors
from pkm_controller.bag import qos, schemas
from pkm_controller.bag.info import bag_info, format_info
from pkm_controller.bag.reader import BagScanner
from pkm_controller.bag.repair import RepairStatus, repair
from pkm_controller.bag.writer import BagWriter, check_writable
from test_recorder_support import rosbags_typestore, to_plain

STORE = rosbags_typestore()
T0 = 1_797_000_000_000_000_000  # ns since the epoch
TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/pkm/margins/measured": "pkm_interfaces/msg/SingularityMargins",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/pkm/tool_trajectory": "pkm_interfaces/msg/ToolTrajectory",
}


def message(type_name: str, i: int):
    t = STORE.types
    time = t["builtin_interfaces/msg/Time"](sec=i, nanosec=7)
    header = t["std_msgs/msg/Header"](stamp=time, frame_id="pkm_base")
    if type_name == "sensor_msgs/msg/JointState":
        return t[type_name](header=header, name=["rho1", "rho2", "rho3"],
                            position=np.array([i * 1e-3, 0.5, -1.0]),
                            velocity=np.array([0.1, 0.2, 0.3]), effort=np.array([], dtype=np.float64))
    if type_name == "pkm_interfaces/msg/SingularityMargins":
        values = {name: float(i) * 0.01 for name in (
            "x", "y", "beta", "lambda_1", "lambda_2", "det_a", "serial_1", "serial_2", "m_a", "m_b", "margin",
            "lambda_min", "lambda_max", "leg3_min", "decelerate_threshold", "halt_threshold",
            "leaving_multiplier", "velocity_scale")}
        return t[type_name](header=header, source="measured", binding="lambda_1", status=i % 3 - 1,
                            reason=f"r{i}", **values)
    if type_name == "diagnostic_msgs/msg/DiagnosticArray":
        status = t["diagnostic_msgs/msg/DiagnosticStatus"](
            level=i % 4, name="pkm_plant: axes", message="ok", hardware_id="sim",
            values=[t["diagnostic_msgs/msg/KeyValue"](key="i", value=str(i))])
        return t[type_name](header=header, status=[status])
    if type_name == "pkm_interfaces/msg/ToolTrajectory":
        waypoint = t["pkm_interfaces/msg/ToolWaypoint"](
            time_from_start=t["builtin_interfaces/msg/Duration"](sec=1, nanosec=0), x=0.1 * i, y=0.0,
            beta=0.0, feed_rate=0.02)
        return t[type_name](header=header, points=[waypoint, waypoint])
    raise KeyError(type_name)


def write_bag(path: Path, count: int, *, flush_every: int = 0, chunk_size: int = 4096):
    """A bag of `count` rounds over TOPICS, 1 ms apart; returns (writer, sent, sizes after flushes)."""
    writer = BagWriter(path, chunk_size=chunk_size, min_free_bytes=0)
    channels = {topic: writer.add_topic(topic, schemas.full_definition(type_name),
                                        [qos.QosProfileData(depth=200)], schemas.type_hash(type_name))
                for topic, type_name in TOPICS.items()}
    sent: dict[str, list] = {topic: [] for topic in TOPICS}
    flushed_sizes: list[tuple[int, int]] = []  # (file size, messages written so far)
    written = 0
    for i in range(count):
        for topic, type_name in TOPICS.items():
            msg = message(type_name, i)
            t = T0 + i * 1_000_000
            writer.write(channels[topic], bytes(STORE.serialize_cdr(msg, type_name)), t, t - 500)
            sent[topic].append(to_plain(msg))
            written += 1
        if flush_every and (i + 1) % flush_every == 0:
            writer.flush()
            flushed_sizes.append((path.stat().st_size, written))
    return writer, sent, flushed_sizes


def read_with_rosbags(path: Path) -> dict[str, list]:
    from rosbags.highlevel import AnyReader

    out: dict[str, list] = {}
    with AnyReader([path], default_typestore=STORE) as reader:
        for connection, _, raw in reader.messages():
            out.setdefault(connection.topic, []).append(to_plain(reader.deserialize(raw, connection.msgtype)))
    return out


def test_written_bag_reads_back_identically_in_rosbags_and_mcap(tmp_path):
    bag = tmp_path / "run.mcap"
    writer, sent, _ = write_bag(bag, 300, flush_every=50)
    writer.close()
    assert read_with_rosbags(bag) == sent

    from mcap.reader import make_reader

    with open(bag, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        times = {}
        for schema, channel, msg in reader.iter_messages():
            assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
            times.setdefault(channel.topic, []).append((msg.log_time, msg.publish_time))
    assert summary.statistics.message_count == 1200
    assert len(summary.chunk_indexes) >= 6  # every flush closes a chunk
    for index in summary.chunk_indexes:
        assert index.compression == "zstd" and set(index.message_index_offsets)
    assert times["/joint_states"][:2] == [(T0, T0 - 500), (T0 + 1_000_000, T0 + 999_500)]
    for channel in summary.channels.values():
        assert qos.parse_profiles(channel.metadata["offered_qos_profiles"])[0].depth == 200
        assert channel.metadata["topic_type_hash"] == schemas.type_hash(TOPICS[channel.topic])
    info = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    assert info["version"] == 9 and info["message_count"] == 1200
    assert info["duration"]["nanoseconds"] == 299_000_000
    assert {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]} == {
        topic: 300 for topic in TOPICS}
    assert info["relative_file_paths"] == ["run.mcap"]


def test_unwritable_places_are_errors_before_any_data(tmp_path):
    existing = tmp_path / "exists.mcap"
    existing.write_bytes(b"x")
    with pytest.raises(errors.BagError, match="exists"):
        check_writable(existing)
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(errors.BagError, match="cannot create the bag directory"):
        BagWriter(blocker / "bag.mcap")
    with pytest.raises(errors.BagError, match="free"):
        check_writable(tmp_path / "new.mcap", min_free_bytes=1 << 62)  # a "full disk"
    with pytest.raises(errors.ConfigError):
        BagWriter(tmp_path / "tiny.mcap", chunk_size=10)


def test_unfinished_bag_keeps_every_flushed_message_and_repairs(tmp_path):
    bag = tmp_path / "crashed.mcap"
    writer, sent, sizes = write_bag(bag, 200, flush_every=40)
    # A crash: the process dies after the 3rd flush, in the middle of writing the next chunk.
    size, flushed = sizes[2]
    crashed = tmp_path / "copy.mcap"
    data = bag.read_bytes()
    next_size = sizes[3][0]
    crashed.write_bytes(data[:size + (next_size - size) // 2])
    writer.close()

    scanner = BagScanner(crashed)
    readable = sum(1 for _ in scanner.messages())
    # Everything flushed is there, plus whole chunks written since (chunks are small).
    assert flushed <= readable < sizes[3][1]
    assert not scanner.report.complete and "cut off" in scanner.report.problem

    result = repair(crashed)
    assert result.status is RepairStatus.REPAIRED and result.kept_messages == readable
    repaired = read_with_rosbags(result.output)
    assert sum(len(v) for v in repaired.values()) == readable
    for topic, values in sent.items():
        assert len(repaired[topic]) >= flushed // len(TOPICS)
        assert repaired[topic] == values[:len(repaired[topic])]
    assert BagScanner(result.output).scan().complete


def test_repair_of_a_complete_bag_keeps_everything_and_in_place_works(tmp_path):
    bag = tmp_path / "fine.mcap"
    writer, sent, _ = write_bag(bag, 20)
    writer.close()
    result = repair(bag, in_place=True)
    assert result.status is RepairStatus.ALREADY_COMPLETE and result.output == bag
    assert result.kept_messages == 80
    assert read_with_rosbags(bag) == sent


def test_repair_of_an_empty_or_foreign_file(tmp_path):
    bag = tmp_path / "header_only.mcap"
    BagWriter(bag, min_free_bytes=0)  # killed right after opening: magic and header only
    result = repair(bag)
    assert not result.ok and result.kept_messages == 0
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"not an mcap file at all")
    with pytest.raises(errors.BagError, match="not an MCAP"):
        repair(foreign)


def test_info_counts_rates_and_json(tmp_path, capsys):
    bag = tmp_path / "info.mcap"
    writer, _, _ = write_bag(bag, 1001)
    writer.close()
    info = bag_info(bag)
    assert info.message_count == 4004 and info.complete
    assert info.duration_s == pytest.approx(1.0)
    assert {t.name: t.count for t in info.topics} == {topic: 1001 for topic in TOPICS}
    assert all(t.frequency_hz == pytest.approx(1000.0) for t in info.topics)
    text = format_info(info)
    assert "Messages:          4004" in text and "Type: pkm_interfaces/msg/ToolTrajectory" in text

    from pkm_controller.cli.main import main

    assert main(["bag", "info", str(bag), "--json"]) == 0
    parsed = json.loads(capsys.readouterr().out)
    assert parsed["message_count"] == 4004 and parsed["duration_s"] == pytest.approx(1.0)

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[:-100])
    assert main(["bag", "info", str(cut)]) == 1  # readable, but not indexed: not ok
    assert "Indexed:           no" in capsys.readouterr().out
    assert main(["bag", "repair", str(cut), "-o", str(tmp_path / "fixed.mcap")]) == 0
    assert "kept 4004 messages" in capsys.readouterr().out  # only the summary was cut off
    assert main(["bag", "info", str(tmp_path / "missing.mcap")]) == 4


def test_writer_is_safe_with_a_background_flush(tmp_path):
    bag = tmp_path / "threads.mcap"
    writer = BagWriter(bag, chunk_size=2048, min_free_bytes=0)
    channel = writer.add_topic("/joint_states", schemas.full_definition("sensor_msgs/msg/JointState"), [], "")
    writer.start_periodic_flush(0.005)
    expected = []
    for i in range(3000):
        msg = message("sensor_msgs/msg/JointState", i)
        writer.write(channel, bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState")), T0 + i, T0 + i)
        expected.append(to_plain(msg))
        if i % 300 == 299:
            time.sleep(0.02)  # let the flush thread run while messages keep coming
    writer.close()
    assert writer.stats.flushes > 1
    assert read_with_rosbags(bag) == {"/joint_states": expected}
    shutil.rmtree(tmp_path, ignore_errors=True)


@pytest.mark.parametrize("compression", ["zstd", ""])
def test_a_bag_cut_anywhere_reads_a_prefix_of_what_was_written(tmp_path, compression):
    # Wherever a crash cuts the file, the reader neither raises nor returns a damaged message:
    # it returns the first messages in the order written, and only the whole file is complete.
    bag = tmp_path / "full.mcap"
    writer = BagWriter(bag, chunk_size=1024, compression=compression, min_free_bytes=0, fsync=False)
    channels = [writer.add_topic(topic, schemas.full_definition(type_name), [], "")
                for topic, type_name in list(TOPICS.items())[:2]]
    registered = bag.stat().st_size  # both channels are on disk from here on
    written = []
    for i in range(120):
        data = b"\x00\x01\x00\x00" + i.to_bytes(4, "little") + b"x" * (i % 40)
        writer.write(channels[i % 2], data, T0 + i, T0 + i)
        written.append(data)
        if i % 25 == 0:
            writer.flush()
    writer.close()
    whole = bag.read_bytes()
    cut = tmp_path / "cut.mcap"
    previous = 0
    step = len(whole) // 30 + 1  # about 30 cuts, at offsets that fall inside every kind of record
    for size in sorted({*range(8, len(whole), step), registered - 1, registered, len(whole) - 8, len(whole)}):
        cut.write_bytes(whole[:size])
        scanner = BagScanner(cut)
        got = [m.data for m in scanner.messages()]
        assert got == written[:len(got)] and len(got) >= previous, size
        previous = len(got)
        assert scanner.report.complete == (size == len(whole)), (size, scanner.report.problem)
        if size >= registered:
            assert {c.topic for c in scanner.report.channels.values()} == set(list(TOPICS)[:2])
    assert previous == len(written)
