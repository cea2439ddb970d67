"""Repair of a bag left behind by a killed recorder (like `mcap recover`).

`bag.reader` keeps every whole record up to the first one that is cut off or damaged (a linear
scan with `mcap`'s StreamReader, or the indexes of a finished bag); the messages are rewritten,
sorted by receive time, into a new fully indexed rosbag2 bag (summary, chunk and message indexes,
`rosbag2` metadata record) with the same schemas, channels and channel metadata.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from pkm_controller import errors
from pkm_controller.bag import qos as bag_qos
from pkm_controller.bag.reader import BagScanner
from pkm_controller.bag.schemas import MessageDefinition
from pkm_controller.bag.writer import DEFAULT_CHUNK_SIZE, BagWriter


class RepairStatus(Enum):
    ALREADY_COMPLETE = "already_complete"
    REPAIRED = "repaired"
    NOTHING_RECOVERED = "nothing_recovered"


@dataclass(frozen=True)
class RepairResult:
    status: RepairStatus
    source: Path
    output: Path | None
    kept_messages: int
    topics: dict[str, int]
    dropped_bytes: int
    reason: str

    @property
    def ok(self) -> bool:
        return self.status is not RepairStatus.NOTHING_RECOVERED


def default_output(source: Path) -> Path:
    """`<stem>.repaired.mcap` next to the source (keeps the `.mcap` suffix readers look for)."""
    return source.with_name(f"{source.stem}.repaired.mcap")


def repair(source: str | Path, output: str | Path | None = None, *, in_place: bool = False,
           chunk_size: int = DEFAULT_CHUNK_SIZE) -> RepairResult:
    """Rewrite `source` into a fully indexed bag at `output` (or over `source` if in_place).

    Raises BagError when `source` cannot be read as MCAP or the output cannot be written.
    """
    source = Path(source)
    scanner = BagScanner(source)
    messages = sorted(scanner.messages(), key=lambda m: m.log_time)
    report = scanner.report
    consumed = report.truncated_at if report.truncated_at is not None else report.size
    dropped = max(0, report.size - consumed) if report.truncated_at is not None else 0
    if not messages and not report.channels:
        return RepairResult(RepairStatus.NOTHING_RECOVERED, source, None, 0, {}, dropped,
                            report.problem or "no channel and no message in the file")
    if in_place:
        target = source.with_name(f".{source.name}.repair-tmp")
        if target.exists():
            target.unlink()
    else:
        target = Path(output) if output is not None else default_output(source)
    counts: dict[str, int] = {}
    # The output gets the same channels (ids may change) with the same metadata.
    with BagWriter(target, chunk_size=chunk_size, min_free_bytes=0, fsync=False) as writer:
        channel_map: dict[int, int] = {}
        for channel in sorted(report.channels.values(), key=lambda c: c.channel_id):
            definition = MessageDefinition(channel.type_name, channel.schema_encoding or "ros2msg",
                                           channel.definition)
            try:
                offered = bag_qos.parse_profiles(channel.metadata.get("offered_qos_profiles", ""))
            except errors.BagError:
                offered = []
            channel_map[channel.channel_id] = writer.add_topic(
                channel.topic, definition, offered, channel.metadata.get("topic_type_hash", ""))
            counts[channel.topic] = 0
        for message in messages:
            writer.write(channel_map[message.channel.channel_id], message.data, message.log_time,
                         message.publish_time)
            counts[message.channel.topic] += 1
            if writer.pending >= 4096:  # bound memory on big bags
                writer.flush()
    if in_place:
        os.replace(target, source)
        target = source
    status = RepairStatus.REPAIRED if not report.complete else RepairStatus.ALREADY_COMPLETE
    reason = (f"kept {len(messages)} messages; dropped {dropped} bytes after offset "
              f"{report.truncated_at} ({report.problem})" if report.truncated_at is not None
              else f"kept {len(messages)} messages; the file was "
              + ("complete" if report.complete else "whole but unfinished (no summary)"))
    return RepairResult(status, source, target, len(messages), counts, dropped, reason)
