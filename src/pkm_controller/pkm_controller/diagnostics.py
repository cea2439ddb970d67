"""A small diagnostic_updater for rclpy (diagnostic_updater is not available as a wheel).

It follows diagnostic_updater of ROS 2 Jazzy (its Python implementation, _diagnostic_updater.py
and _update_functions.py): one DiagnosticArray on /diagnostics per update, one DiagnosticStatus
per task, named "<node>: <task>", with the node's hardware_id; the publisher's QoS is keep last 1,
reliable, volatile (`create_publisher(DiagnosticArray, '/diagnostics', 1)`, topics.
DIAGNOSTIC_UPDATER_QOS); the update period is the node parameter `diagnostic_updater.period`
(s, default 1.0, read at start; parameters.DIAGNOSTIC_PERIOD, in each pkm node's table, declared
here on a node that has not); each task publishes "Node starting up" (OK) when it is added, until
the first update; a task that sets no summary reports ERROR "No message was set".
`FrequencyStatus` and `TimeStampStatus` use diagnostic_updater's key names and messages.
Unlike diagnostic_updater, an update is also published when a new subscriber matches (it need
not wait for the next period).
This project adds the units to the keys of its own values ("following error rho1 [m]").
Levels OK/WARN/ERROR/STALE as in diagnostic_msgs.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import PublisherEventCallbacks, UnsupportedEventTypeError
from rclpy.node import Node

from pkm_controller import topics
from pkm_controller.conversions import qos_profile
from pkm_controller.errors import ConfigError
from pkm_controller.nodes._runner import declare_spec
from pkm_controller.parameters import DIAGNOSTIC_PERIOD, DIAGNOSTIC_PERIOD_S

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
        self.summarized = False  # diagnostic_updater reports ERROR "No message was set" otherwise

    def summary(self, level: int, message: str) -> None:
        """Set the level and message."""
        self.level = level
        self.message = message
        self.summarized = True

    def merge_summary(self, level: int, message: str) -> None:
        """Raise the level to `level` if higher; messages of the worst level are joined (an OK
        message only fills an empty one)."""
        self.summarized = True
        if level > self.level:
            self.level, self.message = level, message
        elif level == self.level and message:
            if not self.message:
                self.message = message
            elif level != OK:
                self.message = f"{self.message}; {message}"

    def add(self, key: str, value: object) -> None:
        """Add a key-value; put the unit in the key, e.g. "margin [-]", "age [s]"."""
        text = f"{value:.6g}" if isinstance(value, float) else str(value)
        self.values.append((key, text))


Task = Callable[[StatusBuilder], None]


class FrequencyStatus:
    """Checks that an event (a loop iteration, a message) happens between min_hz and max_hz, over a
    sliding window of the last `window` updates, as diagnostic_updater.FrequencyStatus does, with
    its key names and messages ("Events in window", ..., "Frequency too low."). Each WARN and
    ERROR message also says what was measured against what, and where to look.

    tick() may be called from one other thread (a real-time loop) than run(); it only counts.
    Differences from diagnostic_updater, both against false alarms: the window starts at the first
    event, not at construction (the time a node takes to start is not a low frequency), and an
    update sooner than min_interval_s after the previous one (a forced update) reports without
    moving the window (a window of a few milliseconds would read as a wild frequency)."""

    def __init__(self, min_hz: float, max_hz: float = math.inf, tolerance: float = 0.1, window: int = 5,
                 min_interval_s: float = 0.5) -> None:
        if not (math.isfinite(min_hz) and min_hz >= 0 and max_hz >= min_hz and 0 <= tolerance < 1
                and window >= 1):
            raise ConfigError(f"FrequencyStatus({min_hz!r}, {max_hz!r}, tolerance={tolerance!r}, "
                              f"window={window!r}): need 0 <= min_hz <= max_hz, 0 <= tolerance < 1, "
                              "window >= 1")
        self.min_hz, self.max_hz, self.tolerance = min_hz, max_hz, tolerance
        self.min_interval_s = min_interval_s
        self._count = 0
        self._first_s: float | None = None
        now = time.monotonic()
        self._history: collections.deque[tuple[float, int]] = collections.deque([(now, 0)] * window,
                                                                               maxlen=window)

    def tick(self) -> None:
        """Count one event."""
        if self._first_s is None:
            self._first_s = time.monotonic()
        self._count += 1

    def run(self, status: StatusBuilder) -> None:
        now = time.monotonic()
        count = self._count
        t0, c0 = self._history[0]
        if c0 == 0 and self._first_s is not None:
            t0 = max(t0, self._first_s)  # no event before the first one
        if now - self._history[-1][0] >= self.min_interval_s:
            self._history.append((now, count))
        window_s = now - t0
        events = count - c0
        hz = events / window_s if window_s > 0 else 0.0
        low = self.min_hz * (1 - self.tolerance)
        high = self.max_hz * (1 + self.tolerance)
        if events == 0:
            status.merge_summary(ERROR, f"No events recorded. None in the last {window_s:.1f} s "
                                        f"(expected {self.min_hz:g} Hz): the loop or its source has "
                                        "stopped; check that the node is spinning and its input "
                                        "publisher runs")
        elif hz < low:
            status.merge_summary(WARN, f"Frequency too low. {hz:.1f} Hz, below {low:g} Hz "
                                       f"(target {self.min_hz:g} Hz): the process gets too little CPU "
                                       "or a callback blocks it; check the host's load (top) and "
                                       "close other programs, or lower the rate")
        elif hz > high:
            status.merge_summary(WARN, f"Frequency too high. {hz:.1f} Hz, above {high:g} Hz "
                                       f"(target {self.max_hz:g} Hz): a second source runs or the "
                                       "rate parameter is wrong; check for a duplicate node")
        else:
            status.merge_summary(OK, "Desired frequency met")
        status.add("Events in window", f"{events:d}")
        status.add("Events since startup", f"{count:d}")
        status.add("Duration of window (s)", f"{window_s:f}")
        status.add("Actual frequency (Hz)", f"{hz:f}")
        if self.min_hz == self.max_hz:
            status.add("Target frequency (Hz)", f"{self.min_hz:f}")
        if self.min_hz > 0:
            status.add("Minimum acceptable frequency (Hz)", f"{low:f}")
        if math.isfinite(self.max_hz):
            status.add("Maximum acceptable frequency (Hz)", f"{high:f}")


class TimeStampStatus:
    """Checks that message stamps are neither too old nor in the future: the delay (receipt time
    minus stamp, s) of every stamp since the last update must lie in [min_age_s, max_age_s], as
    diagnostic_updater.TimeStampStatus does, with its key names and messages. A zero stamp is an
    error ("Zero timestamp seen."). tick() and run() may run in different threads."""

    def __init__(self, min_age_s: float = -1.0, max_age_s: float = 5.0) -> None:
        self.min_age_s, self.max_age_s = min_age_s, max_age_s
        self._lock = threading.Lock()
        self._max_delay = 0.0
        self._min_delay = 0.0
        self._valid = False
        self._zero_seen = False
        self._early = self._late = self._zero = 0

    def tick(self, age_s: float | None) -> None:
        """Record the delay of one stamp (s); None for a zero stamp."""
        with self._lock:
            if age_s is None:
                self._zero_seen = True
                return
            if not self._valid or age_s > self._max_delay:
                self._max_delay = age_s
            if not self._valid or age_s < self._min_delay:
                self._min_delay = age_s
            self._valid = True

    def run(self, status: StatusBuilder) -> None:
        with self._lock:
            level, message = OK, "Timestamps are reasonable."
            if not self._valid and not self._zero_seen:
                level, message = WARN, ("No data since last update. No stamped message arrived: "
                                        "check that the publisher runs")
            else:
                if self._valid and self._min_delay < self.min_age_s:
                    self._early += 1
                    level, message = ERROR, (
                        f"Timestamps too far in future seen. Up to {-self._min_delay:.3f} s ahead "
                        f"(limit {-self.min_age_s:g} s): the publisher's clock runs ahead of this "
                        "host's; check time synchronisation (NTP/chrony)")
                if self._valid and self._max_delay > self.max_age_s:
                    self._late += 1
                    level, message = ERROR, (
                        f"Timestamps too far in past seen. Up to {self._max_delay:.3f} s old "
                        f"(limit {self.max_age_s:g} s): messages arrive late (a stalled publisher "
                        "or a backlog) or the clocks differ; check the load and time synchronisation")
                if self._zero_seen:
                    self._zero += 1
                    level, message = ERROR, ("Zero timestamp seen. A message carried a zero "
                                             "header.stamp: the publisher must stamp its messages")
            status.merge_summary(level, message)
            status.add("Earliest timestamp delay:", f"{self._min_delay:f}")
            status.add("Latest timestamp delay:", f"{self._max_delay:f}")
            status.add("Earliest acceptable timestamp delay:", f"{self.min_age_s:f}")
            status.add("Latest acceptable timestamp delay:", f"{self.max_age_s:f}")
            status.add("Late diagnostic update count:", f"{self._late:d}")
            status.add("Early diagnostic update count:", f"{self._early:d}")
            status.add("Zero seen diagnostic update count:", f"{self._zero:d}")
            self._valid = self._zero_seen = False
            self._min_delay = self._max_delay = 0.0


class Updater:
    """Publishes the node's diagnostic tasks on /diagnostics every `diagnostic_updater.period`
    seconds (the node parameter, parameters.DIAGNOSTIC_PERIOD: the pkm nodes declare it with their
    table; on another node the Updater declares it, `period_s` its default)."""

    PERIOD_PARAMETER = DIAGNOSTIC_PERIOD.name

    def __init__(self, node: Node, hardware_id: str, period_s: float = DIAGNOSTIC_PERIOD_S) -> None:
        self._node = node
        self.hardware_id = hardware_id
        self._tasks: list[tuple[str, Task]] = []
        self._lock = threading.Lock()  # force_update may come from another thread than the timer
        self.period_s = self._declare_period(period_s)
        # diagnostic_updater's publisher QoS: keep last 1, reliable, volatile. A new subscriber
        # gets the node's statuses at once instead of at the next period (a `./pkm` command
        # waits for the controller's view of the graph in them: half a period on average).
        qos = qos_profile(topics.DIAGNOSTIC_UPDATER_QOS)
        try:
            self._publisher = node.create_publisher(
                DiagnosticArray, topics.DIAGNOSTICS.name, qos,
                event_callbacks=PublisherEventCallbacks(matched=self._on_matched))
        except UnsupportedEventTypeError:  # an RMW without matched events: the period only
            self._publisher = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS.name, qos)
        self._timer = node.create_timer(self.period_s, self.update)

    def _on_matched(self, status: object) -> None:
        """Executor thread: a subscriber matched or left; publish now for a new one."""
        with self._lock:
            has_tasks = bool(self._tasks)
        if has_tasks and getattr(status, "current_count_change", 0) > 0:
            self.update()

    def _declare_period(self, default_s: float) -> float:
        node = self._node
        spec = DIAGNOSTIC_PERIOD
        if node.has_parameter(spec.name):  # declared with the node's table (or by a first Updater)
            value = node.get_parameter(spec.name).value
            problem = spec.problem(value)
            if problem:
                raise ConfigError(f"{node.get_name()}: {problem}")
            return float(value)
        try:
            return float(declare_spec(node, spec, float(default_s)))
        except ConfigError:
            raise
        except Exception as error:  # never let diagnostics stop a node: default period
            node.get_logger().warning(f"{spec.name} not declared ({error}); period {default_s:g} s")
            return float(default_s)

    def add(self, task_name: str, task: Task) -> None:
        """Register a task; its status is named "<node name>: <task_name>". As diagnostic_updater,
        publish it at once as OK "Node starting up" (until the first update)."""
        with self._lock:
            self._tasks.append((task_name, task))
        starting = StatusBuilder()
        starting.summary(OK, "Node starting up")
        self._publish([(task_name, starting)])

    def force_update(self) -> None:
        """Publish now (e.g. on a fault) as well as on the timer."""
        self.update()

    def update(self) -> None:
        with self._lock:
            tasks = list(self._tasks)
        results = []
        for task_name, task in tasks:
            builder = StatusBuilder()
            try:
                task(builder)
                if not builder.summarized:
                    builder.summary(ERROR, "No message was set")
            except Exception as error:  # a diagnostic task must not kill the node: report it
                builder.summary(ERROR, f"diagnostic task failed: {error!r}")
            results.append((task_name, builder))
        self._publish(results)

    def _publish(self, results: list[tuple[str, StatusBuilder]]) -> None:
        node = self._node
        node_name = node.get_name()
        array = DiagnosticArray()
        array.header.stamp = node.get_clock().now().to_msg()
        for task_name, builder in results:
            status = DiagnosticStatus()
            status.level = bytes([builder.level])
            status.name = f"{node_name}: {task_name}"
            status.message = builder.message or LEVEL_NAMES[builder.level]
            status.hardware_id = self.hardware_id
            status.values = [KeyValue(key=k, value=v) for k, v in builder.values]
            array.status.append(status)
        self._publisher.publish(array)
