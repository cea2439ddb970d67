"""Recorder benchmark: writer throughput (messages/s, MB/s) for small messages with zstd, side by
side with the `mcap` library's writer writing the same bytes (the floor), and the end-to-end loss
of the recorder node at the machine's rates (plant 1 kHz, controller and watchdog 500 Hz).

    python bench/bench_recorder.py [--messages 200000] [--loss-seconds 10] [--no-ros] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))


def sample_payloads(count: int) -> list[bytes]:
    """CDR of small JointState messages (about 100 bytes), serialised by rosbags."""
    import numpy as np

    from test_recorder_support import rosbags_typestore

    store = rosbags_typestore()
    t = store.types
    out = []
    for i in range(256):
        stamp = t["builtin_interfaces/msg/Time"](sec=i, nanosec=i)
        header = t["std_msgs/msg/Header"](stamp=stamp, frame_id="")
        msg = t["sensor_msgs/msg/JointState"](header=header, name=["rho1", "rho2", "rho3"],
                                               position=np.array([i * 1e-4, 0.2, 0.3]),
                                               velocity=np.array([0.0, 0.0, 0.0]), effort=np.zeros(0))
        out.append(bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState")))
    return [out[i % 256] for i in range(count)]


def bench_ours(payloads: list[bytes], directory: Path) -> dict[str, float]:
    from pkm_controller.bag import schemas
    from pkm_controller.bag.writer import BagWriter

    path = directory / "ours.mcap"
    start = time.perf_counter()
    writer = BagWriter(path, min_free_bytes=0)
    channel = writer.add_topic("/joint_states", schemas.full_definition("sensor_msgs/msg/JointState"), [], "")
    writer.start_periodic_flush(0.2)  # as the recorder runs: flush + fsync every 0.2 s
    now = time.time_ns()
    for i, data in enumerate(payloads):
        writer.write(channel, data, now + i, now + i)
    writer.close()
    elapsed = time.perf_counter() - start
    return {"seconds": elapsed, "file_bytes": path.stat().st_size}


def bench_floor(payloads: list[bytes], directory: Path) -> dict[str, float]:
    from mcap.writer import CompressionType, Writer

    from pkm_controller.bag import schemas

    path = directory / "floor.mcap"
    start = time.perf_counter()
    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="bench")
        schema = writer.register_schema("sensor_msgs/msg/JointState", "ros2msg",
                                        schemas.full_definition("sensor_msgs/msg/JointState").text.encode())
        channel = writer.register_channel("/joint_states", "cdr", schema)
        now = time.time_ns()
        for i, data in enumerate(payloads):
            writer.add_message(channel, now + i, data, now + i)
        writer.finish()
    elapsed = time.perf_counter() - start
    return {"seconds": elapsed, "file_bytes": path.stat().st_size}


def bench_loss(seconds: float, directory: Path) -> dict[str, object]:
    """Recorder node + test publisher at the machine's rates; per-topic sent vs recorded."""
    from pkm_controller.bag.info import bag_info

    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("PKM_BENCH_DOMAIN_ID", str(150 + os.getpid() % 50)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)
    bag = directory / "loss.mcap"
    sent_log = directory / "sent.json"
    recorder = subprocess.Popen([sys.executable, "-m", "pkm_controller.nodes.recorder_node", "--ros-args",
                                 "-p", f"output_path:={bag}"], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, start_new_session=True, text=True)
    try:
        assert recorder.stdout is not None
        recorder.stdout.readline()  # the ROS log line
        publisher = subprocess.run(
            [sys.executable, str(REPO / "tests" / "test_recorder_support.py"), "--rate", "1000",
             "--duration", str(seconds), "--log", str(sent_log)], env=env, capture_output=True,
            timeout=seconds * 10 + 60)
        if publisher.returncode != 0:
            raise RuntimeError(publisher.stderr.decode())
        time.sleep(1.0)
    finally:
        os.killpg(recorder.pid, 2)
        recorder.wait(30)
    sent = {k: len(v) for k, v in json.loads(sent_log.read_text()).items() if k != "/rosout"}
    recorded = {t.name: t.count for t in bag_info(bag).topics}
    lost = {topic: sent[topic] - recorded.get(topic, 0) for topic in sent}
    return {"seconds": seconds, "sent": sum(sent.values()), "lost": sum(lost.values()),
            "per_topic_lost": lost}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--messages", type=int, default=200_000)
    parser.add_argument("--loss-seconds", type=float, default=10.0)
    parser.add_argument("--no-ros", action="store_true", help="skip the end-to-end loss run")
    parser.add_argument("--json", action="store_true")
    options = parser.parse_args()
    payloads = sample_payloads(options.messages)
    mean_size = sum(len(p) for p in payloads) / len(payloads)
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        ours = bench_ours(payloads, directory)
        floor = bench_floor(payloads, directory)
        loss = None if options.no_ros else bench_loss(options.loss_seconds, directory)
    n = options.messages
    megabytes = n * mean_size / 1e6
    result = {
        "messages": n, "mean_payload_bytes": mean_size,
        "ours_msgs_per_s": n / ours["seconds"], "ours_mb_per_s": megabytes / ours["seconds"],
        "floor_msgs_per_s": n / floor["seconds"], "floor_mb_per_s": megabytes / floor["seconds"],
        "ours_to_floor": floor["seconds"] / ours["seconds"],
        "ours_file_bytes": ours["file_bytes"], "floor_file_bytes": floor["file_bytes"],
        "loss": loss,
    }
    if options.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"Small messages ({mean_size:.0f} B CDR JointState), {n} messages, zstd, 256 KiB chunks\n")
    print("| writer | messages/s | MB/s (payload) | file size | ratio to floor |")
    print("|---|---:|---:|---:|---:|")
    print(f"| pkm BagWriter (flush+fsync every 0.2 s) | {result['ours_msgs_per_s']:,.0f} | "
          f"{result['ours_mb_per_s']:.1f} | {ours['file_bytes'] / 1e6:.2f} MB | "
          f"{result['ours_to_floor']:.2f} |")
    print(f"| mcap Writer alone (floor) | {result['floor_msgs_per_s']:,.0f} | "
          f"{result['floor_mb_per_s']:.1f} | "
          f"{floor['file_bytes'] / 1e6:.2f} MB | 1.00 |")
    if loss is not None:
        print(f"\nRecorder node at the machine's rates for {loss['seconds']:.0f} s: "
              f"{loss['sent']} messages sent, "
              f"{loss['lost']} lost ({loss['per_topic_lost']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
