"""The recorder node over real DDS: nothing lost, every message decoded by rosbags and compared
with what was sent, SIGTERM finalises an indexed bag, SIGKILL + repair keeps all but the last
fraction of a second, the unindexed bag of a SIGKILL is read without repair by `bag info`,
`bag plot` and the player, and an unusable output path is an error at start."""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from conftest import python_module, wait_for
from test_recorder_support import PUBLISHER_NODE, STREAMS, decode_bag, make_message, to_plain

SUPPORT = str(Path(__file__).with_name("test_recorder_support.py"))
pytestmark = pytest.mark.ros


def start_recorder(spawn, bag: Path, *extra: str, timeout_s: float = 120):
    proc = spawn(python_module("pkm_controller.nodes.recorder_node", "--ros-args",
                               "-p", f"output_path:={bag}", *extra), timeout_s=timeout_s, name="recorder")
    assert wait_for(lambda: "recording to" in proc.output(), 20), proc.output()
    return proc


def start_publisher(spawn, log: Path, rate: float, duration: float, topics: str = ""):
    return spawn([sys.executable, SUPPORT, "--rate", str(rate), "--duration", str(duration),
                  "--log", str(log), "--topics", topics], timeout_s=duration + 60, name="publisher")


def wait_exit(proc, timeout_s: float) -> int | None:
    wait_for(lambda: not proc.running(), timeout_s)
    return proc.popen.poll()


def index_of(plain: dict) -> int:
    """The publisher's message index, encoded in header.stamp (sec = 1000 + i // 1000, ms = i % 1000)."""
    stamp = plain["header"]["stamp"]
    return (stamp["sec"] - 1000) * 1000 + stamp["nanosec"] // 1_000_000


def assert_bag_holds_what_was_sent(bag: Path, sent: dict[str, list[list[int]]]) -> dict[str, int]:
    decoded = decode_bag(bag)
    counts = {}
    for topic in STREAMS:
        expected = [to_plain(make_message(topic, index)) for index, _ in sent[topic]]
        got = [plain for _, _, plain in decoded.get(topic, [])]
        assert len(got) == len(expected), f"{topic}: {len(got)} recorded, {len(expected)} sent"
        assert got == expected, f"{topic}: recorded messages differ from the sent ones"
        counts[topic] = len(got)
    logs = [plain for _, _, plain in decoded.get("/rosout", []) if plain["name"] == PUBLISHER_NODE]
    assert [log["msg"] for log in logs] == [f"tick {tick}" for tick, _ in sent["/rosout"]]
    return counts


@pytest.mark.slow
def test_no_message_lost_over_12_s_at_control_rate(spawn, tmp_path):
    """Per-topic counts and contents equal what the publisher sent, at the machine's rates
    (joint states at 1 kHz, five streams at 500 Hz, setpoints at 50 Hz, trajectories and
    diagnostics at 10 Hz, logs) for 12 s (longer: bench/bench_recorder.py --loss-seconds)."""
    bag = tmp_path / "run.mcap"
    recorder = start_recorder(spawn, bag)
    publisher = start_publisher(spawn, tmp_path / "sent.json", rate=1000, duration=12)
    assert wait_exit(publisher, 120) == 0, publisher.output()
    time.sleep(1.0)  # the last samples are in flight or in the reader queues
    assert recorder.stop() == 0, recorder.output()
    sent = json.loads((tmp_path / "sent.json").read_text())
    counts = assert_bag_holds_what_was_sent(bag, sent)
    assert counts["/joint_states"] == 12_000

    from mcap.reader import make_reader

    with open(bag, "rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None and summary.statistics is not None
    by_topic = {summary.channels[cid].topic: n
                for cid, n in summary.statistics.channel_message_counts.items()}
    for topic, count in counts.items():
        assert by_topic[topic] == count


def test_sigterm_finalises_an_indexed_bag_with_rosbag2_metadata(spawn, tmp_path):
    bag = tmp_path / "term.mcap"
    recorder = start_recorder(spawn, bag)
    publisher = start_publisher(spawn, tmp_path / "sent.json", rate=200, duration=1.5)
    assert wait_exit(publisher, 60) == 0, publisher.output()
    time.sleep(0.5)
    recorder.send_signal(signal.SIGTERM)
    assert wait_exit(recorder, 15) == 0, recorder.output()
    sent = json.loads((tmp_path / "sent.json").read_text())
    counts = assert_bag_holds_what_was_sent(bag, sent)

    import yaml
    from mcap.reader import make_reader

    with open(bag, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        header = reader.get_header()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary is not None and summary.chunk_indexes, "the bag must be indexed"
    info = yaml.safe_load(metadata["rosbag2"]["serialized_metadata"])
    assert metadata["rosbag2"]["ROS_DISTRO"]
    assert info["storage_identifier"] == "mcap" and info["version"] == 9
    recorded = {t["topic_metadata"]["name"]: t["message_count"] for t in info["topics_with_message_count"]}
    for topic, count in counts.items():
        assert recorded[topic] == count
    share = Path(os.environ["AMENT_PREFIX_PATH"].split(":")[-1]) / "share"
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert channel.message_encoding == "cdr" and schema.encoding == "ros2msg"
        qos = yaml.safe_load(channel.metadata["offered_qos_profiles"])
        assert isinstance(qos, list) and qos, channel.topic
        if channel.topic in STREAMS:
            assert qos[0]["reliability"] == "reliable" and qos[0]["durability"] == "volatile"
        package, _, name = schema.name.split("/")
        json_file = share / package / "msg" / f"{name}.json"
        if json_file.exists():  # common_interfaces: the hash rosidl generated for the type
            hashes = json.loads(json_file.read_text())["type_hashes"]
            assert channel.metadata["topic_type_hash"] == hashes[0]["hash_string"]
    # A second, schema-only client (as Foxglove): every message of every machine type decodes
    # from the bag's embedded ros2msg definitions to the same values as rosbags gives.
    from test_bag_foreign_decoder import decode_with_embedded_schemas
    from test_recorder_support import decode_bag

    by_schema = decode_with_embedded_schemas(bag)
    by_rosbags = {topic: [plain for _t, _p, plain in msgs] for topic, msgs in decode_bag(bag).items()}
    assert by_schema == by_rosbags


def test_sigkill_then_repair_keeps_all_but_the_last_second(spawn, tmp_path):
    from pkm_controller.bag.repair import repair

    bag = tmp_path / "killed.mcap"
    recorder = start_recorder(spawn, bag)
    publisher = start_publisher(spawn, tmp_path / "sent.json", rate=500, duration=5)
    assert wait_for(lambda: "publishing" in publisher.output(), 30), publisher.output()
    time.sleep(3.0)
    kill_ns = time.time_ns()
    recorder.send_signal(signal.SIGKILL)
    assert wait_exit(recorder, 10) is not None
    assert wait_exit(publisher, 60) == 0, publisher.output()
    sent = json.loads((tmp_path / "sent.json").read_text())

    result = repair(bag)
    assert result.ok and result.output is not None
    decoded = decode_bag(result.output)  # opens in rosbags and every message decodes
    assert result.kept_messages == sum(len(v) for v in decoded.values())
    older = kill_ns - 1_000_000_000
    for topic in STREAMS:
        recorded = {index_of(plain) for _, _, plain in decoded.get(topic, [])}
        must_have = {index for index, sent_ns in sent[topic] if sent_ns < older}
        assert must_have, topic
        assert must_have <= recorded, f"{topic}: lost {sorted(must_have - recorded)[:5]}..."
        by_index = {index_of(plain): plain for _, _, plain in decoded[topic]}
        for index in must_have:
            assert by_index[index] == to_plain(make_message(topic, index))


def test_a_bag_left_unindexed_by_sigkill_is_read_as_it_is_by_info_plot_and_replay(spawn, tmp_path, capsys):
    """No repair first: `bag info`, `bag plot` and the player's reading salvage the killed
    recorder's bag (a linear scan with mcap's StreamReader), which an indexed reader refuses."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from pkm_controller.cli.main import main
    from pkm_controller.nodes.player_node import make_plan
    from test_recorder_support import rosbags_typestore

    bag = tmp_path / "killed.mcap"
    recorder = start_recorder(spawn, bag)
    publisher = start_publisher(spawn, tmp_path / "sent.json", rate=500, duration=4.5)
    assert wait_for(lambda: "publishing" in publisher.output(), 30), publisher.output()
    time.sleep(3.0)
    kill_ns = time.time_ns()
    recorder.send_signal(signal.SIGKILL)
    assert wait_exit(recorder, 10) is not None
    assert wait_exit(publisher, 60) == 0, publisher.output()
    sent = json.loads((tmp_path / "sent.json").read_text())
    # Flushed every 0.2 s: all of these are on disk, unless the host held the recorder back for
    # more than 1.8 s (with a bound of 1 s, one CI run on a starved host lacked one of 181).
    older = kill_ns - 2_000_000_000

    with open(bag, "rb") as stream, pytest.raises(McapError):
        make_reader(stream).get_summary()  # no footer: the file is not indexed
    with pytest.raises(Exception, match="magic"), AnyReader([bag]):
        pass

    assert main(["bag", "info", str(bag), "--json"]) == 1  # readable, but not indexed
    info = json.loads(capsys.readouterr().out)
    assert not info["complete"]
    counts = {t["name"]: t["count"] for t in info["topics"]}
    for topic in STREAMS:
        assert counts[topic] >= sum(1 for _, sent_ns in sent[topic] if sent_ns < older) > 0, topic

    figures = tmp_path / "figures"
    assert main(["bag", "plot", str(bag), "-o", str(figures)]) == 0, capsys.readouterr()
    assert sorted(p.name for p in figures.glob("*.png")) == [
        "joints.png", "margins.png", "tool_path.png", "tracking_error.png"]

    plan = make_plan(bag, [], {}, 0.0, "none")
    assert len(plan.messages) == info["message_count"]
    assert [m.log_time for m in plan.messages] == sorted(m.log_time for m in plan.messages)
    store = rosbags_typestore()
    by_topic: dict[str, dict[int, dict]] = {}
    for message in plan.messages:
        plain = to_plain(store.deserialize_cdr(message.data, message.channel.type_name))
        if message.channel.topic in STREAMS:
            by_topic.setdefault(message.channel.topic, {})[index_of(plain)] = plain
    for topic in STREAMS:
        for index, sent_ns in sent[topic]:
            if sent_ns < older:
                assert by_topic[topic][index] == to_plain(make_message(topic, index)), (topic, index)


def test_unusable_output_path_is_an_error_at_start(spawn, tmp_path):
    blocker = tmp_path / "not_a_directory"
    blocker.write_text("a file where the bags directory should be")
    proc = spawn(python_module("pkm_controller.nodes.recorder_node", "--ros-args",
                               "-p", f"output_path:={blocker / 'run.mcap'}"), timeout_s=30, name="recorder")
    code = wait_exit(proc, 20)
    assert code not in (0, None)
    assert "cannot create the bag directory" in proc.output()
    assert "recording to" not in proc.output()


def test_pkm_record_picks_up_topics_that_appear_later(spawn, tmp_path):
    bag = tmp_path / "late.mcap"
    recorder = spawn(python_module("pkm_controller.cli.main", "record", "/joint_states", "/pkm/tool_pose",
                                   "-o", str(bag)), timeout_s=60, name="record")
    assert wait_for(lambda: "recording to" in recorder.output(), 20), recorder.output()
    time.sleep(1.0)  # nothing publishes yet
    publisher = start_publisher(spawn, tmp_path / "sent.json", rate=100, duration=1,
                                topics="/joint_states,/pkm/tool_pose")
    assert wait_exit(publisher, 60) == 0, publisher.output()
    time.sleep(0.5)
    assert recorder.stop() == 0
    decoded = decode_bag(bag)
    assert set(decoded) == {"/joint_states", "/pkm/tool_pose"}
    sent = json.loads((tmp_path / "sent.json").read_text())
    assert len(decoded["/joint_states"]) == len(sent["/joint_states"]) == 100
