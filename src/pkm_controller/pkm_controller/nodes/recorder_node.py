"""pkm_recorder: records topics as raw CDR into a rosbag2-compatible MCAP bag.

Subscribes with `raw=True` (no deserialisation on the hot path) and with a QoS compatible with
every publisher found (rosbag2's adaptation: reliable only if all publishers are, transient local
only if all are), records the publishers' offered QoS in the channel's `offered_qos_profiles`,
polls the graph every 0.5 s for topics that appear later, and flushes + fsyncs the bag every
`flush_period_s` from a background thread. SIGINT and SIGTERM finalise an indexed file.

Hot path: rclpy's executor costs tens of microseconds per callback, too much for the ~6 kHz of
the machine's streams on a shared 2-core machine (it fell behind and lost messages here). So the
recording subscriptions sit in a callback group that the executor never executes, and a drain
thread takes their raw CDR samples directly (`take_message`) in a tight loop, a few microseconds
each; the executor only runs the graph poll and the parameter services.

Parameters (parameters.RECORDER, all read-only): output_path (""), run_name ("run"), topics ([] =
topics.MACHINE_TOPICS, ["*"] = every topic), flush_period_s (0.2 s), chunk_size (262144 bytes).
Prints `recording to <path>` on stdout once the bag is open (the launcher of `./pkm up` reads it).
"""

from __future__ import annotations

import datetime
import os
import sys
import threading
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import ok, try_shutdown

from pkm_controller import conversions, errors, parameters, topics
from pkm_controller.bag import qos as bag_qos
from pkm_controller.bag import schemas
from pkm_controller.bag.writer import BagWriter
from pkm_controller.nodes._realtime import TakenByLoop, never_called, take_each
from pkm_controller.nodes._runner import PkmNode, declare_parameters, ignore_stop_signals, record_stop_signals

GRAPH_POLL_PERIOD_S = 0.5
DRAIN_IDLE_SLEEP_S = 0.005
"""Sleep of the drain thread when every queue was empty (s): ~18 samples of backlog at the
machine's 3.6 kHz (the reader queues hold 5000 each), ~1 % of a core when idle."""
SUBSCRIPTION_DEPTH = 5000
"""Reader queue depth (messages): 5 s at 1 kHz, so that a descheduled drain thread loses nothing
(a depth of 10 lost up to 2 % of a 1 kHz stream here; 1000 lost samples under a load of 9 on
2 cores). Memory: depth x message size, a few MB per stream at most."""
# Topics never recorded with "*": the parameter service plumbing of every node.
_SKIPPED_WITH_ALL = ("/parameter_events",)


def repository_root() -> Path:
    """The repository root: $PKM_ROOT, else four levels above this file's package."""
    env = os.environ.get("PKM_ROOT")
    return Path(env) if env else Path(__file__).resolve().parents[4]


def default_bag_path(run_name: str, now: datetime.datetime | None = None) -> Path:
    """bags/<UTC time>_<run name>.mcap under the repository root (e.g. 20261214T221500Z_demo.mcap)."""
    stamp = (now or datetime.datetime.now(datetime.UTC)).strftime("%Y%m%dT%H%M%SZ")
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in run_name) or "run"
    return repository_root() / "bags" / f"{stamp}_{safe}.mcap"




def _hash_text(type_hash: Any) -> str:
    """RIHS01_<hex> of an rclpy TypeHash (version 1), or "" when it is unset."""
    version = int(getattr(type_hash, "version", 0))
    value = bytes(getattr(type_hash, "value", b""))
    if version != 1 or not any(value):
        return ""
    return "RIHS01_" + value.hex()


class RecorderNode(PkmNode):
    """Records topics into one bag; `close()` finalises it."""

    def __init__(self) -> None:
        super().__init__(topics.RECORDER_NODE)
        declared = declare_parameters(self, parameters.RECORDER)  # all fixed for the run
        requested = [t for t in declared["topics"] if t]
        self._record_all = requested == ["*"]
        self._wanted = ([] if self._record_all else
                        [(t if t.startswith("/") else "/" + t) for t in requested]
                        or [spec.name for spec in topics.MACHINE_TOPICS])
        self._known_types = {spec.name: spec.type for spec in topics.MACHINE_TOPICS}
        output = declared["output_path"]
        self.path = Path(output) if output else default_bag_path(declared["run_name"])
        self.writer = BagWriter(self.path, chunk_size=declared["chunk_size"])
        self.writer.start_periodic_flush(declared["flush_period_s"])
        self._recording: dict[str, Any] = {}
        self._drain_group = TakenByLoop()
        # (subscription, channel id) pairs; replaced, never mutated, so the drain thread can
        # iterate its own reference while the graph poll adds topics.
        self._drain_targets: tuple[tuple[Any, int], ...] = ()
        self._stop_draining = threading.Event()
        self._drain_thread = threading.Thread(target=self._drain_loop, name="bag-drain", daemon=True)
        self._drain_thread.start()
        self.get_logger().info(f"recording to {self.path}")
        print(f"recording to {self.path}", flush=True)
        self._subscribe_known_topics()
        self._poll_graph()
        self._graph_timer = self.create_timer(GRAPH_POLL_PERIOD_S, self._poll_graph)

    # --- graph ----------------------------------------------------------------------------

    def _candidates(self) -> list[str]:
        if not self._record_all:
            return [t for t in self._wanted if t not in self._recording]
        return [name for name, _ in self.get_topic_names_and_types()
                if name not in self._recording and name not in _SKIPPED_WITH_ALL]

    def _subscribe_known_topics(self) -> None:
        """Subscribe at once to the wanted machine topics, publishers or not.

        A short-lived publisher (`./pkm move` sends one setpoint) would be gone before the next
        graph poll; the machine's types and QoS are known from topics.py, so there is no need to
        wait for discovery. Without publishers yet, the channel records the contract's QoS.
        """
        specs = {spec.name: spec for spec in topics.MACHINE_TOPICS}
        for topic in self._wanted:
            spec = specs.get(topic)
            if spec is None or topic in self._recording:
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            try:
                self._subscribe(topic, spec.type, publishers, contract=spec.qos)
            except (errors.PkmError, AttributeError, ModuleNotFoundError, ValueError) as error:
                self.get_logger().error(f"cannot record {topic} ({spec.type}): {error}")

    def _poll_graph(self) -> None:
        if self.writer.flush_error is not None:
            self.get_logger().fatal(f"bag writing failed: {self.writer.flush_error}")
            raise errors.BagError(str(self.writer.flush_error))
        for topic in self._candidates():
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue
            type_name = publishers[0].topic_type or self._known_types.get(topic, "")
            try:
                self._subscribe(topic, type_name, publishers)
            except (errors.PkmError, AttributeError, ModuleNotFoundError, ValueError) as error:
                self.get_logger().error(f"cannot record {topic} ({type_name}): {error}")
                self._recording[topic] = None  # do not retry every poll

    def _subscribe(self, topic: str, type_name: str, publishers: list[Any],
                   contract: topics.QosSpec | None = None) -> None:
        same_type = [p for p in publishers if p.topic_type == type_name]
        offered = [bag_qos.from_rclpy_profile(p.qos_profile) for p in same_type]
        if not offered and contract is not None:
            offered = [bag_qos.QosProfileData(
                depth=contract.depth, reliability="reliable" if contract.reliable else "best_effort",
                durability="transient_local" if contract.transient_local else "volatile")]
        type_hash = next((h for h in (_hash_text(p.topic_type_hash) for p in same_type) if h), "")
        type_hash = type_hash or schemas.type_hash(type_name)
        definition = schemas.full_definition(type_name)
        channel_id = self.writer.add_topic(topic, definition, offered, type_hash)
        message_type = schemas.message_class(type_name)
        request = bag_qos.request_for_offers(offered, SUBSCRIPTION_DEPTH)
        subscription = self.create_subscription(
            message_type, topic, never_called, conversions.qos_from_profile_data(request), raw=True,
            callback_group=self._drain_group)
        self._recording[topic] = subscription
        self._drain_targets = (*self._drain_targets, (subscription, channel_id))
        self.get_logger().info(
            f"recording {topic} [{type_name}] from {len(same_type)} publisher(s), "
            f"{request.reliability}/{request.durability}")

    # --- hot path -------------------------------------------------------------------------

    def _drain_once(self) -> int:
        """Take every sample waiting in every recording subscription; returns how many."""
        write = self.writer.write
        taken = 0
        for subscription, channel_id in self._drain_targets:
            def record(data: bytes, info: dict[str, Any], channel: int = channel_id) -> None:
                received = info.get("received_timestamp") or time.time_ns()
                write(channel, data, received, info.get("source_timestamp") or received)
            try:
                taken += take_each(subscription, record)
            except Exception as error:  # a destroyed handle at shutdown ends this subscription
                if not self._stop_draining.is_set():
                    self.get_logger().error(f"taking from {subscription.topic_name} failed: {error}")
        return taken

    def _drain_loop(self) -> None:
        while not self._stop_draining.is_set():
            if self._drain_once() == 0:
                time.sleep(DRAIN_IDLE_SLEEP_S)

    # --- shutdown -------------------------------------------------------------------------

    def close(self) -> None:
        """Stop taking, record what is still queued, finalise the bag (idempotent), report."""
        if self.writer.closed:
            return
        self._stop_draining.set()
        self._drain_thread.join(timeout=5.0)
        self._drain_once()  # samples that arrived before the signal are not lost
        self.writer.close()
        counts = self.writer.stats.per_topic
        total = sum(counts.values())
        print(f"bag closed: {self.path} ({total} messages)", flush=True)
        for topic, count in sorted(counts.items()):
            print(f"  {topic}: {count}", flush=True)


def main(args: list[str] | None = None, *, duration_s: float = 0.0, raise_errors: bool = False) -> int:
    """Run the recorder until SIGINT/SIGTERM (or for duration_s > 0 seconds); 0 when the bag
    was finalised. With raise_errors (the CLI), PkmError propagates instead of exit code 2.

    The signals are only recorded (`_runner.record_stop_signals`, as `run_nodes` does): with
    rclpy's own handlers the second SIGINT that a process manager and `timeout` both send could
    land before the clean-up began, and `./pkm record` ended "interrupted" (130)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop_requested = record_stop_signals()
    node: RecorderNode | None = None
    code = 0
    try:
        node = RecorderNode()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + duration_s if duration_s > 0 else None
        while not stop_requested and ok() and (deadline is None or time.monotonic() < deadline):
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError as error:
        # SIGTERM can shut the context down while the executor builds its wait set (RCLError,
        # a RuntimeError): that is a shutdown like any other, unless the context is still valid.
        if ok():
            raise
        del error
    except errors.PkmError as error:
        if raise_errors:
            raise
        print(f"pkm_recorder: error: {error}", file=sys.stderr, flush=True)
        code = 2
    finally:
        ignore_stop_signals()  # from here on the bag is closed whatever arrives
        if node is not None:
            try:
                node.close()
            except errors.PkmError as error:
                print(f"pkm_recorder: error while closing: {error}", file=sys.stderr, flush=True)
                code = 2
            node.destroy_node()
        try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
