"""Recorder benchmark: the bag writer on the `mcap` package beside the previous, hand-packed writer
(`bench/legacy_bag_writer.py`, the baseline), in the same run.

1. Writer alone: small messages with zstd, flush + fsync every 0.2 s from the background thread
   as the recorder runs it; messages/s, MB/s, file size and CPU per message (process time of all
   threads / messages). The bare `mcap` Writer without queue, thread or fsync is the floor.
2. End to end at the machine's rates (plant 1 kHz, controller and watchdog 500 Hz, commands
   slower): the recorder node with each writer in turn, fed by the test publisher; per-topic sent
   vs recorded (loss) and the recorder process's CPU (% of one core, us per recorded message).

    python bench/bench_recorder.py [--messages 200000] [--loss-seconds 10] [--no-ros] [--json]

PKM_BENCH_DOMAIN_ID sets the ROS domain of the end-to-end runs (default 150 + pid % 50).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
sys.path.insert(0, str(REPO / "bench"))

WRITERS = ("mcap", "legacy")
"""`mcap`: pkm_controller.bag.writer.BagWriter (the package's writer, on mcap.writer.Writer);
`legacy`: bench/legacy_bag_writer.LegacyBagWriter (the writer before, the baseline)."""
_AS_RECORDER = "--as-recorder"
"""First argument of this script run as the recorder node with a chosen writer (internal)."""


def writer_class(name: str) -> Any:
    if name == "legacy":
        from legacy_bag_writer import LegacyBagWriter

        return LegacyBagWriter
    from pkm_controller.bag.writer import BagWriter

    return BagWriter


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


def bench_writer(name: str, payloads: list[bytes], directory: Path) -> dict[str, float]:
    """One writer as the recorder drives it: write() per message, periodic flush + fsync, close."""
    from pkm_controller.bag import schemas

    path = directory / f"{name}.mcap"
    cls = writer_class(name)  # imports and the definition's files outside the timing
    definition = schemas.full_definition("sensor_msgs/msg/JointState")
    wall, cpu = time.perf_counter(), time.process_time()
    writer = cls(path, min_free_bytes=0)
    channel = writer.add_topic("/joint_states", definition, [], "")
    writer.start_periodic_flush(0.2)  # as the recorder runs: flush + fsync every 0.2 s
    now = time.time_ns()
    for i, data in enumerate(payloads):
        writer.write(channel, data, now + i, now + i)
    writer.close()
    return {"seconds": time.perf_counter() - wall, "cpu_seconds": time.process_time() - cpu,
            "file_bytes": path.stat().st_size}


def bench_floor(payloads: list[bytes], directory: Path) -> dict[str, float]:
    """The bare mcap Writer: add_message per message, no queue, no thread, no fsync."""
    from mcap.writer import CompressionType, Writer

    from pkm_controller.bag import schemas

    path = directory / "floor.mcap"
    definition = schemas.full_definition("sensor_msgs/msg/JointState")
    wall, cpu = time.perf_counter(), time.process_time()
    with open(path, "wb") as stream:
        writer = Writer(stream, chunk_size=256 * 1024, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library="bench")
        schema = writer.register_schema("sensor_msgs/msg/JointState", "ros2msg", definition.text.encode())
        channel = writer.register_channel("/joint_states", "cdr", schema)
        now = time.time_ns()
        for i, data in enumerate(payloads):
            writer.add_message(channel, now + i, data, now + i)
        writer.finish()
    return {"seconds": time.perf_counter() - wall, "cpu_seconds": time.process_time() - cpu,
            "file_bytes": path.stat().st_size}


def process_cpu_s(pid: int) -> float:
    """User + system CPU time of a process and its threads so far (s), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_loss(writer: str, seconds: float, directory: Path) -> dict[str, Any]:
    """Recorder node (with `writer`) + test publisher at the machine's rates; per-topic sent vs
    recorded, and the recorder's CPU while the publisher ran."""
    from pkm_controller.bag.info import bag_info

    env = dict(os.environ, ROS_DOMAIN_ID=os.environ.get("PKM_BENCH_DOMAIN_ID", str(150 + os.getpid() % 50)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)
    bag = directory / f"loss_{writer}.mcap"
    sent_log = directory / f"sent_{writer}.json"
    recorder = subprocess.Popen([sys.executable, __file__, _AS_RECORDER, writer, "--ros-args",
                                 "-p", f"output_path:={bag}"], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, start_new_session=True, text=True)
    try:
        assert recorder.stdout is not None
        deadline = time.monotonic() + 60
        while "recording to" not in recorder.stdout.readline():
            if recorder.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"the recorder ({writer}) did not start")
        samples: list[tuple[int, float]] = []  # (time ns, recorder CPU s so far)
        stop_sampling = threading.Event()

        def sample() -> None:
            while not stop_sampling.wait(0.05):
                samples.append((time.time_ns(), process_cpu_s(recorder.pid)))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        try:
            publisher = subprocess.run(
                [sys.executable, str(REPO / "tests" / "test_recorder_support.py"), "--rate", "1000",
                 "--duration", str(seconds), "--log", str(sent_log)], env=env, capture_output=True,
                timeout=seconds * 10 + 60)
            if publisher.returncode != 0:
                raise RuntimeError(publisher.stderr.decode())
            time.sleep(1.0)  # the last samples are in flight or in the reader queues
        finally:
            stop_sampling.set()
            sampler.join()
    finally:
        os.killpg(recorder.pid, 2)
        recorder.wait(30)
    log = json.loads(sent_log.read_text())
    sent = {k: len(v) for k, v in log.items() if k != "/rosout"}
    # CPU over the publishing window only (first to last send, plus the 1 s of draining after):
    # not the publisher's start-up, during which the recorder idles.
    send_times = [t for k, v in log.items() if k != "/rosout" for _, t in v]
    cpu_s, wall_s = _cpu_between(samples, min(send_times), max(send_times) + 1_000_000_000)
    recorded = {t.name: t.count for t in bag_info(bag).topics}
    lost = {topic: sent[topic] - recorded.get(topic, 0) for topic in sent}
    taken = sum(recorded.get(topic, 0) for topic in sent)
    return {"writer": writer, "seconds": seconds, "sent": sum(sent.values()), "lost": sum(lost.values()),
            "per_topic_lost": {t: n for t, n in lost.items() if n}, "cpu_percent": 100 * cpu_s / wall_s,
            "cpu_us_per_message": 1e6 * cpu_s / max(taken, 1), "file_bytes": bag.stat().st_size}


def _cpu_between(samples: list[tuple[int, float]], start_ns: int, end_ns: int) -> tuple[float, float]:
    """(CPU s, wall s) between the samples nearest to start_ns and end_ns (50 ms apart)."""
    first = min(samples, key=lambda s: abs(s[0] - start_ns))
    last = min(samples, key=lambda s: abs(s[0] - end_ns))
    return last[1] - first[1], max(last[0] - first[0], 1) * 1e-9


def _run_as_recorder(writer: str, ros_args: list[str]) -> int:
    """The recorder node with the chosen writer (the baseline replaces BagWriter in the node)."""
    from pkm_controller.nodes import recorder_node

    recorder_node.BagWriter = writer_class(writer)  # type: ignore[misc]
    return recorder_node.main(["pkm_record", *ros_args])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--messages", type=int, default=200_000)
    parser.add_argument("--loss-seconds", type=float, default=10.0)
    parser.add_argument("--no-ros", action="store_true", help="skip the end-to-end runs")
    parser.add_argument("--json", action="store_true")
    options = parser.parse_args()
    payloads = sample_payloads(options.messages)
    mean_size = sum(len(p) for p in payloads) / len(payloads)
    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(tmp)
        alone = {name: bench_writer(name, payloads, directory) for name in WRITERS}
        alone["floor"] = bench_floor(payloads, directory)
        loss = [] if options.no_ros else [bench_loss(name, options.loss_seconds, directory)
                                          for name in WRITERS]
    n = options.messages
    for figures in alone.values():
        figures["msgs_per_s"] = n / figures["seconds"]
        figures["mb_per_s"] = n * mean_size / 1e6 / figures["seconds"]
        figures["cpu_us_per_message"] = 1e6 * figures["cpu_seconds"] / n
    result = {"messages": n, "mean_payload_bytes": mean_size, "writers": alone, "loss": loss}
    if options.json:
        print(json.dumps(result, indent=2))
        return 0
    labels = {"mcap": "BagWriter on the mcap package (flush+fsync every 0.2 s)",
              "legacy": "previous hand-packed writer (baseline, same flushing)",
              "floor": "bare mcap Writer (no queue, thread, fsync)"}
    print(f"Small messages ({mean_size:.0f} B CDR JointState), {n} messages, zstd, 256 KiB chunks\n")
    print("| writer | messages/s | MB/s (payload) | CPU us/message | file size |")
    print("|---|---:|---:|---:|---:|")
    for name, figures in alone.items():
        print(f"| {labels[name]} | {figures['msgs_per_s']:,.0f} | {figures['mb_per_s']:.1f} | "
              f"{figures['cpu_us_per_message']:.2f} | {figures['file_bytes'] / 1e6:.2f} MB |")
    if loss:
        print(f"\nRecorder node at the machine's rates (joint states 1 kHz), "
              f"{options.loss_seconds:g} s per writer\n")
        print("| writer | sent | lost | recorder CPU, % of a core | CPU us/message |")
        print("|---|---:|---:|---:|---:|")
        for run in loss:
            lost = f"{run['lost']} {run['per_topic_lost'] or ''}".strip()
            print(f"| {labels[run['writer']]} | {run['sent']} | {lost} | "
                  f"{run['cpu_percent']:.1f} | {run['cpu_us_per_message']:.1f} |")
    return 0


if __name__ == "__main__":
    if sys.argv[1:2] == [_AS_RECORDER]:
        sys.exit(_run_as_recorder(sys.argv[2], sys.argv[3:]))
    sys.exit(main())
