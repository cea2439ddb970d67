"""`ros2 bag info`-like summary of a bag: topics, types, counts, frequencies, duration, size."""

from __future__ import annotations

import datetime
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from pkm_controller.bag.reader import BagScanner


@dataclass
class TopicInfo:
    name: str
    type: str
    serialization_format: str
    count: int
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def frequency_hz(self) -> float:
        """Mean rate (Hz) between the first and the last message; 0 with fewer than two."""
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return 0.0
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class BagInfo:
    path: str
    size_bytes: int
    storage_id: str
    ros_distro: str
    profile: str
    start_ns: int
    end_ns: int
    message_count: int
    complete: bool
    problem: str
    chunks: int
    compression: list[str]
    topics: list[TopicInfo] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (times in ns since the epoch, durations in s, rates in Hz)."""
        out = asdict(self)
        out["duration_s"] = self.duration_s
        out["topics"] = [{**asdict(t), "frequency_hz": t.frequency_hz} for t in self.topics]
        return out


def bag_info(path: str | Path) -> BagInfo:
    """Scan a bag (indexed or not) and summarise it. Raises BagError if it is not MCAP."""
    scanner = BagScanner(path)
    topics: dict[int, TopicInfo] = {}
    start: int | None = None
    end = 0
    count = 0
    for message in scanner.messages():
        channel = message.channel
        info = topics.get(channel.channel_id)
        if info is None:
            info = topics[channel.channel_id] = TopicInfo(channel.topic, channel.type_name,
                                                          channel.message_encoding, 0)
        info.count += 1
        t = message.log_time
        info.first_ns = t if info.first_ns is None else min(info.first_ns, t)
        info.last_ns = t if info.last_ns is None else max(info.last_ns, t)
        start = t if start is None else min(start, t)
        end = max(end, t)
        count += 1
    report = scanner.report
    for channel in report.channels.values():  # topics without messages are listed too
        topics.setdefault(channel.channel_id, TopicInfo(channel.topic, channel.type_name,
                                                        channel.message_encoding, 0))
    distro = report.metadata.get("rosbag2", {}).get("ROS_DISTRO", "")
    return BagInfo(str(path), report.size, "mcap", distro, report.profile, start or 0,
                   end if start is not None else 0, count, report.complete, report.problem,
                   report.chunks, sorted(c or "none" for c in report.compression),
                   sorted(topics.values(), key=lambda t: t.name))


def _size_text(size: int) -> str:
    value = float(size)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024 or unit == "GiB":
            return f"{value:.1f} {unit}" if unit != "B" else f"{size} B"
        value /= 1024
    return f"{size} B"


def _time_text(ns: int) -> str:
    moment = datetime.datetime.fromtimestamp(ns / 1e9, datetime.UTC)
    return f"{moment.strftime('%b %d %Y %H:%M:%S')}.{ns % 1_000_000_000:09d} ({ns / 1e9:.9f})"


def format_info(info: BagInfo) -> str:
    """Text in the layout of `ros2 bag info`, plus each topic's mean frequency."""
    lines = [
        f"Files:             {Path(info.path).name}",
        f"Bag size:          {_size_text(info.size_bytes)}",
        f"Storage id:        {info.storage_id}",
        f"ROS Distro:        {info.ros_distro or 'unknown'}",
        f"Duration:          {info.duration_s:.9f}s",
        f"Start:             {_time_text(info.start_ns)}",
        f"End:               {_time_text(info.end_ns)}",
        f"Messages:          {info.message_count}",
        f"Chunks:            {info.chunks} ({', '.join(info.compression) or 'none'})",
        f"Indexed:           {'yes' if info.complete else 'no: ' + (info.problem or 'no summary')}",
    ]
    width = max((len(t.name) for t in info.topics), default=0)
    for number, topic in enumerate(info.topics):
        lead = "Topic information: " if number == 0 else " " * 19
        lines.append(f"{lead}Topic: {topic.name:<{width}} | Type: {topic.type} | Count: {topic.count} | "
                     f"Frequency: {topic.frequency_hz:.1f} Hz | Serialization Format: "
                     f"{topic.serialization_format}")
    if not info.topics:
        lines.append("Topic information: ")
    return "\n".join(lines)
