"""The summary of a recorded run, as `./pkm demo` prints it: tracking error, margin minima, events.

Read from the bag's /pkm_controller/controller_state and /pkm/margins/{commanded,measured}
messages, decoded with `pkm_controller.cdr` (standard library only, byte-exact with rclpy), so
that a bag is summarised without ROS.

- `summarise_bag(bag) -> dict`: the numbers (lengths in m, angles in rad, times in s; margins
  dimensionless) and the events, each (t s from the first message's stamp, text).
- `format_summary(summary) -> str`: the text block of `./pkm demo` (lengths in mm, angles in mrad).

Times are the messages' header stamps, as the figures of `bag/plot.py` use (the recorder's receipt
time lags when it stalls); a zero stamp falls back to the receipt time.
"""

from __future__ import annotations

import math
from typing import Any

from pkm_controller import cdr, errors, topics
from pkm_controller.bag.reader import RawMessage, read_bag
from pkm_controller.controller_core import ControllerMode
from pkm_controller.safety import CommandStatus, WatchdogStatus

FLICKER_S = 0.2
"""A watchdog status change undone within this many seconds (the measured margin dithering at a
threshold) is counted, not listed as an event."""

_NO_MARGINS = (WatchdogStatus.STALE_INPUT, WatchdogStatus.INVALID_INPUT)
"""Watchdog statuses whose message carries no margins to take the minimum of."""

_MARGIN_MINIMA = ("margin", "lambda_1", "det_a", "m_a", "m_b")
"""Fields of SingularityMargins whose minimum over the run is reported (lambda_2: its maximum)."""


def _decode(message: RawMessage) -> cdr.ControllerStateData | cdr.SingularityMarginsData:
    topic = message.channel.topic
    try:
        if topic == topics.CONTROLLER_STATE.name:
            return cdr.decode_controller_state(message.data)
        return cdr.decode_singularity_margins(message.data)
    except cdr.CdrError as error:
        raise errors.BagError(f"{topic}: message {message.sequence} (log time {message.log_time} ns) "
                              f"cannot be decoded: {error}") from None


def summarise_bag(bag: str) -> dict[str, Any]:
    """Tracking error, margin minima and watchdog/controller events of a recorded run.

    Keys: bag, complete (the bag was finalised), duration_s (first to last receipt time, s),
    counts (messages per topic), xy_error_max and xy_error_rms (m), beta_error_max and
    beta_error_rms (rad), joint_error_max (m), minima ({"commanded": {...}, "measured": {...}},
    dimensionless; "lambda_2 (max)" is a maximum), events ([(t s, text)]), flickers (changes undone
    within FLICKER_S, per watchdog source).
    """
    wanted = {topics.CONTROLLER_STATE.name, topics.MARGINS_COMMANDED.name, topics.MARGINS_MEASURED.name}
    raw, report = read_bag(bag, wanted)
    t0: int | None = None
    xy_errors: list[float] = []
    beta_errors: list[float] = []
    joint_errors: list[float] = []
    events: list[tuple[float, str] | None] = []
    flickers: dict[str, int] = {}
    last_change: dict[str, tuple[float, int | None, int]] = {}
    minima: dict[str, dict[str, float]] = {"commanded": {}, "measured": {}}
    last_status: dict[str, int] = {}
    last_controller: tuple[int, int, str] | None = None
    counts = {name: 0 for name in wanted}
    for message in raw:
        topic = message.channel.topic
        msg = _decode(message)
        counts[topic] += 1
        stamp_ns = msg.stamp_ns or message.log_time
        t0 = stamp_ns if t0 is None else t0
        t = (stamp_ns - t0) * 1e-9
        if isinstance(msg, cdr.ControllerStateData):
            ex, ey, eb = msg.error_tool
            if all(math.isfinite(v) for v in (ex, ey, eb)):
                xy_errors.append(math.hypot(ex, ey))
                beta_errors.append(abs(eb))
            joint_errors.extend(abs(v) for v in msg.error_positions if math.isfinite(v))
            key = (msg.mode, msg.status, msg.reason)
            changed = last_controller is None or key[1] != last_controller[1]
            if changed and (last_controller is not None or key[1] != CommandStatus.OK):
                why = f": {key[2]}" if key[2] else ""
                events.append((t, f"controller: {CommandStatus.label_of(key[1])} "
                                  f"(mode {ControllerMode.label_of(key[0])}){why}"))
            last_controller = key
            continue
        source = msg.source or topic.rsplit("/", 1)[-1]
        status = msg.status
        previous = last_status.get(source)
        if previous != status:
            last = last_change.get(source)
            if last is not None and t - last[0] < FLICKER_S and status == last[1]:
                # A change undone within FLICKER_S (the measured margin dithering at a
                # threshold): counted, not listed.
                events[last[2]] = None
                flickers[source] = flickers.get(source, 0) + 1
                last_change.pop(source)
            elif previous is not None or status != WatchdogStatus.OK:
                events.append((t, f"watchdog {source}: {WatchdogStatus.label_of(status)}: {msg.reason}"))
                last_change[source] = (t, previous, len(events) - 1)
            last_status[source] = status
        if status in _NO_MARGINS:
            continue
        table = minima[source]
        for field in _MARGIN_MINIMA:
            value = float(getattr(msg, field))
            if math.isfinite(value):
                table[field] = min(table.get(field, math.inf), value)
        if math.isfinite(msg.lambda_2):
            table["lambda_2 (max)"] = max(table.get("lambda_2 (max)", -math.inf), msg.lambda_2)

    def rms(values: list[float]) -> float:
        return math.sqrt(sum(v * v for v in values) / len(values)) if values else math.nan

    duration = (raw[-1].log_time - raw[0].log_time) * 1e-9 if raw else 0.0
    return {
        "bag": bag, "complete": report.complete, "duration_s": duration, "counts": counts,
        "xy_error_max": max(xy_errors, default=math.nan), "xy_error_rms": rms(xy_errors),
        "beta_error_max": max(beta_errors, default=math.nan), "beta_error_rms": rms(beta_errors),
        "joint_error_max": max(joint_errors, default=math.nan),
        "minima": minima, "events": [e for e in events if e is not None], "flickers": flickers,
    }


def format_summary(summary: dict[str, Any]) -> str:
    """The summary as printed by `./pkm demo` (errors in mm and mrad, margins dimensionless)."""
    c = summary["counts"]
    lines = [
        "== run summary (from the bag)",
        f"duration {summary['duration_s']:.1f} s; messages: " + ", ".join(f"{k} {v}" for k, v in c.items())
        + ("" if summary["complete"] else " (bag not finalised: read by linear scan)"),
        "tracking error (reference in force at each feedback stamp - measured, from ControllerState):",
        f"  tool x-y: max {summary['xy_error_max'] * 1e3:.3f} mm, RMS {summary['xy_error_rms'] * 1e3:.3f} mm",
        f"  beta:     max {summary['beta_error_max'] * 1e3:.3f} mrad, "
        f"RMS {summary['beta_error_rms'] * 1e3:.3f} mrad",
        f"  joints:   max {summary['joint_error_max'] * 1e3:.3f} mm",
        "margins over the run (dimensionless; lambda band [1/3, 3], leg-3 threshold 0.2):",
    ]
    for source, table in summary["minima"].items():
        if table:
            lines.append(f"  {source}: " + ", ".join(
                f"{('min ' + k) if not k.endswith('(max)') else ('max ' + k[:-6])} {v:.4f}"
                for k, v in table.items()))
        else:
            lines.append(f"  {source}: no margins recorded")
    events = summary["events"]
    lines.append(f"events ({len(events)}):" if events else "events: none")
    for t, text in events:
        lines.append(f"  t = {t:7.3f} s  {text}")
    for source, count in summary.get("flickers", {}).items():
        lines.append(f"  watchdog {source}: {count} status change(s) undone within {FLICKER_S:g} s "
                     "(dithering at a threshold), not listed")
    return "\n".join(lines)
