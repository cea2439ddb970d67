"""A small diagnostic_updater for rclpy (diagnostic_updater is not available as a wheel).

Publishes diagnostic_msgs/DiagnosticArray on /diagnostics at about 1 Hz, one DiagnosticStatus per
task, named "<node>: <task>", with the node's hardware_id and key-values whose keys carry their
units ("following error rho1 [m]"). Levels OK/WARN/ERROR/STALE as in diagnostic_msgs.
`FrequencyStatus` and `TimeStampStatus` mirror diagnostic_updater's checks of the same names.
"""

from __future__ import annotations

import collections
import time
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from pkm_controller import topics

OK = 0
WARN = 1
ERROR = 2
STALE = 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}


class StatusBuilder:
    """Collects one task's level, message and key-values (like DiagnosticStatusWrapper)."""

    def __init__(self) -> None:
        self.level = OK
        self.message = ""
        self.values: list[tuple[str, str]] = []

    def summary(self, level: int, message: str) -> None:
        """Set the level and message."""
        self.level = level
        self.message = message

    def merge_summary(self, level: int, message: str) -> None:
        """Raise the level to `level` if higher; messages of the worst level are joined."""
        if level > self.level:
            self.level, self.message = level, message
        elif level == self.level and level != OK and message:
            self.message = f"{self.message}; {message}" if self.message else message

    def add(self, key: str, value: object) -> None:
        """Add a key-value; put the unit in the key, e.g. "margin [-]", "age [s]"."""
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        self.values.append((key, text))


Task = Callable[[StatusBuilder], None]


class FrequencyStatus:
    """Checks that an event (a callback, a message) happens between min_hz and max_hz, over a
    sliding window of publication periods (diagnostic_updater.FrequencyStatus)."""

    def __init__(self, min_hz: float, max_hz: float, tolerance: float = 0.1, window: int = 5) -> None:
        self.min_hz, self.max_hz, self.tolerance = min_hz, max_hz, tolerance
        self._count = 0
        self._history: collections.deque[tuple[float, int]] = collections.deque(maxlen=window)
        self._history.append((time.monotonic(), 0))

    def tick(self) -> None:
        """Count one event."""
        self._count += 1

    def run(self, status: StatusBuilder) -> None:
        now = time.monotonic()
        t0, c0 = self._history[0]
        self._history.append((now, self._count))
        window_s = now - t0
        events = self._count - c0
        hz = events / window_s if window_s > 0 else 0.0
        if events == 0:
            status.merge_summary(ERROR, "no events recorded")
        elif hz < self.min_hz * (1 - self.tolerance):
            status.merge_summary(WARN, "frequency too low")
        elif hz > self.max_hz * (1 + self.tolerance):
            status.merge_summary(WARN, "frequency too high")
        status.add("events in window [-]", events)
        status.add("window [s]", round(window_s, 3))
        status.add("actual frequency [Hz]", round(hz, 1))
        status.add("target frequency [Hz]", f"{self.min_hz:g} to {self.max_hz:g}")


class TimeStampStatus:
    """Checks that message stamps are not too old or in the future: the age (receipt time minus
    stamp, s) must lie in [min_age_s, max_age_s] (diagnostic_updater.TimeStampStatus)."""

    def __init__(self, min_age_s: float = -1.0, max_age_s: float = 5.0) -> None:
        self.min_age_s, self.max_age_s = min_age_s, max_age_s
        self._worst_high = float("-inf")
        self._worst_low = float("inf")
        self._count = 0

    def tick(self, age_s: float) -> None:
        """Record the age of one stamp (s)."""
        self._count += 1
        self._worst_high = max(self._worst_high, age_s)
        self._worst_low = min(self._worst_low, age_s)

    def run(self, status: StatusBuilder) -> None:
        if self._count == 0:
            status.merge_summary(WARN, "no data since last update")
        else:
            if self._worst_high > self.max_age_s:
                status.merge_summary(ERROR, "timestamps too far in the past")
            if self._worst_low < self.min_age_s:
                status.merge_summary(ERROR, "timestamps too far in the future")
            status.add("earliest timestamp delay [s]", self._worst_low)
            status.add("latest timestamp delay [s]", self._worst_high)
        self._worst_high, self._worst_low, self._count = float("-inf"), float("inf"), 0


class Updater:
    """Publishes the node's diagnostic tasks on /diagnostics every `period_s` (default 1 s)."""

    def __init__(self, node: object, hardware_id: str, period_s: float = 1.0) -> None:
        from pkm_controller.conversions import qos_profile

        self._node = node
        self.hardware_id = hardware_id
        self._tasks: list[tuple[str, Task]] = []
        # diagnostic_updater's QoS: reliable, depth 10.
        self._publisher = node.create_publisher(  # type: ignore[attr-defined]
            DiagnosticArray, topics.DIAGNOSTICS.name, qos_profile(topics.DIAGNOSTICS.qos))
        self._timer = node.create_timer(period_s, self.update)  # type: ignore[attr-defined]

    def add(self, task_name: str, task: Task) -> None:
        """Register a task; its status is named "<node name>: <task_name>"."""
        self._tasks.append((task_name, task))

    def force_update(self) -> None:
        """Publish now (e.g. on a fault) as well as on the timer."""
        self.update()

    def update(self) -> None:
        node_name = self._node.get_name()  # type: ignore[attr-defined]
        array = DiagnosticArray()
        array.header.stamp = self._node.get_clock().now().to_msg()  # type: ignore[attr-defined]
        for task_name, task in self._tasks:
            builder = StatusBuilder()
            try:
                task(builder)
            except Exception as error:  # a diagnostic task must not kill the node: report it
                builder.summary(ERROR, f"diagnostic task failed: {error!r}")
            status = DiagnosticStatus()
            status.level = bytes([builder.level])
            status.name = f"{node_name}: {task_name}"
            status.message = builder.message or LEVEL_NAMES[builder.level]
            status.hardware_id = self.hardware_id
            status.values = [KeyValue(key=k, value=v) for k, v in builder.values]
            array.status.append(status)
        self._publisher.publish(array)
