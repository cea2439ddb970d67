"""pkm_player: republishes a recorded bag with its timing and QoS (like `ros2 bag play`).

Raw CDR is published as recorded (no deserialisation), each topic with the QoS its publishers
offered when it was recorded (rosbag2's rule: the recorded profile if all publishers agreed,
reliable/volatile otherwise; history keep_last with a deep queue). Timing: a message recorded at
log time t is published at start + (t - t_first - start_offset) / rate.

Restamping: the controller refuses a setpoint whose header.stamp is older than its command
timeout, so replaying the setpoints of an old run would be refused as stale. With
`restamp:=auto` (default) the header.stamp of pkm_interfaces ToolSetpoint and ToolTrajectory
messages is rewritten to the time of publication (a trajectory's waypoints are relative to it, so
the whole trajectory moves with it); `restamp:=all` does it for every type that begins with a
std_msgs/Header, `restamp:=none` republishes the bytes untouched as `ros2 bag play` does. The
stamp is patched in the CDR bytes (bytes 4-11 after the encapsulation header), not deserialised.

Parameters (parameters.PLAYER, all read-only): bag, rate (1.0), start_offset_s (0), loop (false),
topics ([] = all), remap (["OLD:=NEW", ...]), restamp ("auto"), wait_for_subscribers_s (5 s: wait
until every topic has a subscriber, since volatile samples sent before matching are lost), delay_s
(0.5 s after that), min_subscribers (1).
"""

from __future__ import annotations

import struct
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.utilities import ok, try_shutdown

from pkm_controller import conversions, errors, parameters, topics
from pkm_controller.bag import qos as bag_qos
from pkm_controller.bag import schemas
from pkm_controller.bag.reader import RawMessage, read_bag
from pkm_controller.nodes._runner import PkmNode, declare_parameters

RESTAMP_AUTO_TYPES = frozenset({"pkm_interfaces/msg/ToolSetpoint", "pkm_interfaces/msg/ToolTrajectory"})
REPLAY_DEPTH = 1000
_CDR_LE = b"\x00\x01"
_CDR_BE = b"\x00\x00"


def parse_remaps(entries: list[str]) -> dict[str, str]:
    """{"/old": "/new"} of ["/old:=/new", ...]; InputError on a malformed entry."""
    remaps: dict[str, str] = {}
    for entry in entries:
        if not entry:
            continue
        old, sep, new = entry.partition(":=")
        if not sep or not old or not new:
            raise errors.InputError(f"remap {entry!r}: expected OLD:=NEW")
        remaps["/" + old.lstrip("/")] = "/" + new.lstrip("/")
    return remaps


def starts_with_header(definition: str) -> bool:
    """True when the root type's first field is a std_msgs/Header."""
    root = schemas.split_definition(definition)[0][1]
    for line in root.split("\n"):
        text = line.split("#", 1)[0].strip()
        if not text or "=" in text:  # blank, comment or constant
            continue
        return text.split()[0] in ("std_msgs/Header", "Header")
    return False


def restamp(data: bytes, now_ns: int) -> bytes:
    """CDR bytes with the leading header.stamp set to now_ns (unchanged if not plain CDR)."""
    encapsulation = data[:2]
    if encapsulation == _CDR_LE:
        layout = "<iI"
    elif encapsulation == _CDR_BE:
        layout = ">iI"
    else:
        return data
    sec, nanosec = divmod(now_ns, 1_000_000_000)
    return data[:4] + struct.pack(layout, sec, nanosec) + data[12:]


@dataclass(frozen=True)
class PlayPlan:
    """Which messages go out when, on which topic."""

    messages: list[RawMessage]
    first_ns: int
    out_topic: dict[str, str]
    restamped: frozenset[str]


def make_plan(bag: Path, selected: list[str], remaps: dict[str, str], start_offset_s: float,
              restamp_mode: str) -> PlayPlan:
    """Read the bag and decide what to play. Raises BagError/InputError on bad input."""
    wanted = {"/" + t.lstrip("/") for t in selected if t} or None
    messages, report = read_bag(bag, wanted)
    if wanted:
        missing = wanted - {c.topic for c in report.channels.values()}
        if missing:
            raise errors.InputError(f"topics not in {bag}: {', '.join(sorted(missing))}")
    if not messages:
        raise errors.BagError(f"{bag} holds no message to play" + (f" on {sorted(wanted)}" if wanted else ""))
    first = messages[0].log_time
    start_ns = first + int(start_offset_s * 1e9)
    messages = [m for m in messages if m.log_time >= start_ns]
    channels = {m.channel.topic: m.channel for m in messages}
    restamped = frozenset(
        topic for topic, channel in channels.items()
        if restamp_mode != "none" and starts_with_header(channel.definition)
        and (restamp_mode == "all" or channel.type_name in RESTAMP_AUTO_TYPES))
    return PlayPlan(messages, start_ns, {t: remaps.get(t, t) for t in channels}, restamped)




class PlayerNode(PkmNode):
    """Plays one bag; `play()` returns the number of messages published."""

    def __init__(self, name: str = "pkm_player") -> None:
        super().__init__(name)
        value = declare_parameters(self, parameters.PLAYER)  # every parameter fixed for the run
        self.rate: float = value["rate"]
        self.loop: bool = value["loop"]
        self.delay_s: float = value["delay_s"]
        self.wait_for_subscribers_s: float = value["wait_for_subscribers_s"]
        self.min_subscribers: int = value["min_subscribers"]
        self.plan = make_plan(Path(value["bag"]), list(value["topics"]), parse_remaps(list(value["remap"])),
                              value["start_offset_s"], value["restamp"])
        recorded = {m.channel.topic: m.channel for m in self.plan.messages}
        depth_of = {spec.name: spec.qos.depth for spec in topics.MACHINE_TOPICS}
        self._publishers_by_topic: dict[str, Any] = {}
        for topic, channel in recorded.items():
            try:
                offered = bag_qos.parse_profiles(channel.metadata.get("offered_qos_profiles", ""))
            except errors.BagError:
                offered = []
            qos = bag_qos.offer_for_replay(offered, max(depth_of.get(topic, 0), REPLAY_DEPTH))
            out = self.plan.out_topic[topic]
            self._publishers_by_topic[topic] = self.create_publisher(
                schemas.message_class(channel.type_name), out, conversions.qos_from_profile_data(qos))
            self.get_logger().info(
                f"playing {topic} -> {out} [{channel.type_name}] {qos.reliability}/{qos.durability}"
                + (" (restamped)" if topic in self.plan.restamped else ""))

    def play(self, keep_going: Callable[[], bool]) -> int:
        """Publish the plan (again and again with loop) while keep_going(); returns the count."""
        published = 0
        # Volatile topics: a message published before discovery matched a subscriber is gone for
        # it. Wait (bounded) until every publisher has min_subscribers subscribers, then the delay.
        deadline = time.monotonic() + self.wait_for_subscribers_s
        wanted = self.min_subscribers
        while keep_going() and time.monotonic() < deadline and not all(
                p.get_subscription_count() >= wanted for p in self._publishers_by_topic.values()):
            time.sleep(0.02)
        unmatched = [t for t, p in self._publishers_by_topic.items()
                     if p.get_subscription_count() < wanted]
        if unmatched and self.wait_for_subscribers_s > 0:
            self.get_logger().warn(f"no subscriber yet on {', '.join(unmatched)}: playing anyway")
        if self.delay_s > 0:
            time.sleep(self.delay_s)
        while keep_going():
            start = time.monotonic()
            for message in self.plan.messages:
                due = start + (message.log_time - self.plan.first_ns) * 1e-9 / self.rate
                while True:
                    wait = due - time.monotonic()
                    if wait <= 0 or not keep_going():
                        break
                    time.sleep(min(wait, 0.05))
                if not keep_going() or not ok():
                    return published
                topic = message.channel.topic
                data = message.data
                if topic in self.plan.restamped:
                    data = restamp(data, time.time_ns())
                self._publishers_by_topic[topic].publish(data)
                published += 1
            if not self.loop:
                break
        return published


def main(args: list[str] | None = None, *, raise_errors: bool = False) -> int:
    """Play the bag named by the `bag` parameter; 0 when done. With raise_errors (the CLI),
    PkmError propagates instead of exit code 2."""
    rclpy.init(args=args)
    node: PlayerNode | None = None
    code = 0
    try:
        node = PlayerNode()
        count = node.play(ok)
        time.sleep(0.3)  # let reliable samples reach late acknowledgers before the writers go
        print(f"replayed {count} messages from {node.get_parameter('bag').value}", flush=True)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except errors.PkmError as error:
        if raise_errors:
            raise
        print(f"pkm_player: error: {error}", file=sys.stderr, flush=True)
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
