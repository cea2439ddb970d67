"""diagnostics.py's FrequencyStatus and TimeStampStatus (diagnostic_updater's keys and messages,
plus what to do), and the aggregator's YAML loader, without a ROS graph. The clock is replaced
by a controlled one (time.monotonic in the module)."""

from __future__ import annotations

from pathlib import Path

import pytest

from pkm_controller import diagnostics, errors

UPDATER_KEYS = ["Events in window", "Events since startup", "Duration of window (s)",
                "Actual frequency (Hz)", "Target frequency (Hz)", "Minimum acceptable frequency (Hz)",
                "Maximum acceptable frequency (Hz)"]


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def clock(monkeypatch):
    c = Clock()
    monkeypatch.setattr(diagnostics.time, "monotonic", c)
    return c


def run(check) -> diagnostics.StatusBuilder:
    status = diagnostics.StatusBuilder()
    check.run(status)
    return status


def ticks(freq: diagnostics.FrequencyStatus, clock: Clock, hz: float, seconds: float) -> None:
    for _ in range(round(hz * seconds)):
        clock.t += 1.0 / hz
        freq.tick()


def test_frequency_status_keys_and_messages_are_diagnostic_updaters(clock):
    freq = diagnostics.FrequencyStatus(500.0, 500.0)
    ticks(freq, clock, 500.0, 1.0)
    status = run(freq)
    assert (status.level, status.message) == (diagnostics.OK, "Desired frequency met")
    values = dict(status.values)
    assert [k for k, _ in status.values] == UPDATER_KEYS
    assert values["Events in window"] == "500" and values["Events since startup"] == "500"
    # The window starts at the first event: one event more than a steady window holds.
    assert float(values["Actual frequency (Hz)"]) == pytest.approx(500.0, rel=5e-3)
    assert float(values["Target frequency (Hz)"]) == 500.0
    assert float(values["Minimum acceptable frequency (Hz)"]) == pytest.approx(450.0)
    assert float(values["Maximum acceptable frequency (Hz)"]) == pytest.approx(550.0)
    # Only a lower bound: no target and no maximum, as diagnostic_updater.
    lower = diagnostics.FrequencyStatus(10.0)
    ticks(lower, clock, 100.0, 1.0)
    keys = [k for k, _ in run(lower).values]
    assert "Target frequency (Hz)" not in keys and "Maximum acceptable frequency (Hz)" not in keys


def test_frequency_warnings_say_what_was_measured_and_where_to_look(clock):
    slow = diagnostics.FrequencyStatus(500.0, 500.0)
    ticks(slow, clock, 400.0, 1.0)
    status = run(slow)
    assert status.level == diagnostics.WARN
    assert status.message.startswith("Frequency too low.")
    assert "401.0 Hz" in status.message and "below 450 Hz" in status.message
    assert "target 500 Hz" in status.message
    assert "load" in status.message
    fast = diagnostics.FrequencyStatus(100.0, 100.0)
    ticks(fast, clock, 200.0, 1.0)
    status = run(fast)
    assert status.level == diagnostics.WARN and status.message.startswith("Frequency too high.")
    assert "duplicate" in status.message
    silent = diagnostics.FrequencyStatus(500.0, 500.0)
    clock.t += 1.0
    status = run(silent)
    assert status.level == diagnostics.ERROR and status.message.startswith("No events recorded.")


def test_the_window_starts_at_the_first_event_not_at_construction(clock):
    # A node that takes 0.4 s from construction to its first loop iteration is not slow.
    freq = diagnostics.FrequencyStatus(500.0, 500.0)
    clock.t += 0.4
    ticks(freq, clock, 500.0, 0.6)
    status = run(freq)
    assert status.level == diagnostics.OK, status.message


def test_a_forced_update_does_not_shrink_the_window(clock):
    freq = diagnostics.FrequencyStatus(500.0, 500.0)
    for _ in range(3):
        ticks(freq, clock, 500.0, 1.0)
        assert run(freq).level == diagnostics.OK
    # Forced updates 2 ms apart (a burst of refusals or faults): each reports over the window,
    # none becomes a window of its own that would read as a wild frequency.
    for _ in range(6):
        ticks(freq, clock, 500.0, 0.002)
        status = run(freq)
        assert status.level == diagnostics.OK, status.message
    ticks(freq, clock, 500.0, 1.0)
    assert run(freq).level == diagnostics.OK


def test_the_window_is_the_last_five_updates(clock):
    freq = diagnostics.FrequencyStatus(500.0, 500.0)
    for _ in range(5):
        ticks(freq, clock, 500.0, 1.0)
        run(freq)
    ticks(freq, clock, 500.0, 1.0)
    values = dict(run(freq).values)
    assert float(values["Duration of window (s)"]) == pytest.approx(5.0, rel=1e-6)
    assert values["Events in window"] == "2500"


def test_a_bad_frequency_bound_is_a_config_error():
    with pytest.raises(errors.ConfigError, match="min_hz <= max_hz"):
        diagnostics.FrequencyStatus(500.0, 100.0)


def test_timestamp_status_keys_and_messages_are_diagnostic_updaters():
    stamps = diagnostics.TimeStampStatus(min_age_s=-1.0, max_age_s=0.5)
    assert run(stamps).message.startswith("No data since last update.")
    stamps.tick(0.1)
    status = run(stamps)
    assert (status.level, status.message) == (diagnostics.OK, "Timestamps are reasonable.")
    assert [k for k, _ in status.values] == [
        "Earliest timestamp delay:", "Latest timestamp delay:", "Earliest acceptable timestamp delay:",
        "Latest acceptable timestamp delay:", "Late diagnostic update count:",
        "Early diagnostic update count:", "Zero seen diagnostic update count:"]
    stamps.tick(0.9)
    status = run(stamps)
    assert status.level == diagnostics.ERROR and status.message.startswith("Timestamps too far in past seen.")
    assert "0.900 s" in status.message and "synchronisation" in status.message
    assert dict(status.values)["Late diagnostic update count:"] == "1"
    stamps.tick(-2.0)
    assert run(stamps).message.startswith("Timestamps too far in future seen.")
    stamps.tick(None)
    assert run(stamps).message.startswith("Zero timestamp seen.")


def test_status_builder_summary_tracking():
    status = diagnostics.StatusBuilder()
    assert not status.summarized
    status.merge_summary(diagnostics.OK, "Desired frequency met")  # fills an empty OK message
    assert status.summarized and status.message == "Desired frequency met"
    status.merge_summary(diagnostics.OK, "other")
    assert status.message == "Desired frequency met"
    status.merge_summary(diagnostics.WARN, "halted")
    assert (status.level, status.message) == (diagnostics.WARN, "halted")


def test_aggregator_yaml_loader_errors_name_the_file(tmp_path: Path):
    from pkm_controller.nodes.aggregator_node import DEFAULT_CONFIG, load_analyzers

    assert load_analyzers(DEFAULT_CONFIG)["path"] == "PKM"
    with pytest.raises(errors.ConfigError, match="cannot read"):
        load_analyzers(tmp_path / "none.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("analyzers: [unclosed\n")
    with pytest.raises(errors.ConfigError, match="not valid YAML"):
        load_analyzers(bad)
    wrong = tmp_path / "wrong.yaml"
    wrong.write_text("pkm_diagnostic_aggregator:\n  ros__parameters:\n    path: PKM\n")
    with pytest.raises(errors.ConfigError, match=r"wrong.yaml: expected diagnostic_aggregator's layout"):
        load_analyzers(wrong)


def test_the_launcher_starts_the_aggregator_with_its_own_file_and_stops_it_before_the_recorder():
    from pkm_controller import launcher

    options = launcher.LaunchOptions(machine_file="m.yaml")
    assert "aggregator" in options.selected()
    args = launcher.ros_args("aggregator", options)
    assert args[:3] == ["--ros-args", "-r", "__node:=pkm_diagnostic_aggregator"]
    # Its YAML is diagnostic_aggregator's (keyed `analyzers:`), read by the node, not by rcl;
    # it has no machine.
    assert "--params-file" not in args and not any("machine_file" in a for a in args)
    assert "--params-file" in launcher.ros_args("plant", options)
    order = launcher.STOP_ORDER
    assert order.index("plant") < order.index("aggregator") < order.index("recorder")


class FakeNode:
    """The few node methods the Updater uses (no ROS graph): parameters, a publisher that keeps
    what it is given, a timer that is not run."""

    def __init__(self, overrides: dict | None = None) -> None:
        self.overrides = overrides or {}
        self.parameters: dict = {}
        self.descriptors: dict = {}
        self.published: list = []
        self.qos = None
        self.timer_period = None

    def get_name(self) -> str:
        return "pkm_test"

    def has_parameter(self, name: str) -> bool:
        return name in self.parameters

    def declare_parameter(self, name, default, descriptor):
        self.parameters[name] = self.overrides.get(name, default)
        self.descriptors[name] = descriptor

    def get_parameter(self, name):
        return type("P", (), {"value": self.parameters[name]})()

    def create_publisher(self, msg_type, topic, qos, event_callbacks=None):
        self.qos = (topic, qos)
        self.event_callbacks = event_callbacks
        return type("Pub", (), {"publish": lambda _self, msg: self.published.append(msg)})()

    def create_timer(self, period, callback):
        self.timer_period = period

    def get_clock(self):
        from rclpy.clock import Clock

        return Clock()


def test_updater_conventions_of_diagnostic_updater():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

    node = FakeNode()
    updater = diagnostics.Updater(node, hardware_id="pkm/test")
    # The period parameter, read-only, default 1 s, and the timer at that period.
    assert node.parameters["diagnostic_updater.period"] == 1.0
    assert node.descriptors["diagnostic_updater.period"].read_only
    assert node.timer_period == 1.0
    # diagnostic_updater's publisher QoS: /diagnostics, keep last 1, reliable, volatile.
    topic, qos = node.qos
    assert topic == "/diagnostics" and qos.depth == 1
    assert qos.reliability == ReliabilityPolicy.RELIABLE and qos.durability == DurabilityPolicy.VOLATILE
    # A task added: "Node starting up" (OK) at once; then the task's own status on update.
    updater.add("loop", lambda s: s.summary(diagnostics.WARN, "slow"))
    updater.add("silent", lambda s: s.add("x [-]", 1))
    first = node.published[0].status[0]
    assert (first.name, first.level, first.message) == ("pkm_test: loop", b"\x00", "Node starting up")
    assert first.hardware_id == "pkm/test"
    updater.update()
    loop, silent = node.published[-1].status
    assert (loop.level, loop.message) == (b"\x01", "slow")
    assert (silent.level, silent.message) == (b"\x02", "No message was set")  # as diagnostic_updater


def test_updater_period_from_the_parameter_and_a_bad_one_is_a_config_error():
    node = FakeNode({"diagnostic_updater.period": 0.25})
    assert diagnostics.Updater(node, hardware_id="x").period_s == 0.25 and node.timer_period == 0.25
    with pytest.raises(errors.ConfigError, match=r"diagnostic_updater.period = -1.0"):
        diagnostics.Updater(FakeNode({"diagnostic_updater.period": -1.0}), hardware_id="x")


def test_the_period_is_declared_past_a_node_callback_that_refuses_unknown_parameters():
    # The controller's and the plant's callbacks refuse every name they do not own, and rclpy
    # runs a node's callbacks on declarations too. The period used to be declared with rclpy's
    # private callback list set aside; now it is in each node's parameter table
    # (parameters.DIAGNOSTIC_PERIOD), declared before the node's one callback is installed, and
    # the Updater reads it.
    from rclpy.parameter import Parameter

    from pkm_controller.nodes._runner import declare_parameters
    from pkm_controller.parameters import DIAGNOSTIC_PERIOD, ParameterTable

    class StrictNode(FakeNode):
        def __init__(self) -> None:
            super().__init__()
            self.callbacks: list = []

        def add_on_set_parameters_callback(self, callback) -> None:
            self.callbacks.append(callback)

        def declare_parameter(self, name, default, descriptor):
            for callback in self.callbacks:  # as rclpy does
                result = callback([Parameter(name, value=default)])
                if not result.successful:
                    raise ValueError(result.reason)
            super().declare_parameter(name, default, descriptor)

    node = StrictNode()
    declare_parameters(node, ParameterTable("pkm_test", (DIAGNOSTIC_PERIOD,)))
    (refuse_unknown,) = node.callbacks
    assert not refuse_unknown([Parameter("other", value=1.0)]).successful
    diagnostics.Updater(node, hardware_id="x")
    assert node.parameters["diagnostic_updater.period"] == 1.0
    assert node.callbacks == [refuse_unknown]  # the node's one callback, untouched
    # A node (not a pkm one) whose callback refuses the period: the default period, and a warning.
    other = StrictNode()
    other.callbacks = [refuse_unknown]
    warnings: list[str] = []
    other.get_logger = lambda: type("L", (), {"warning": lambda _self, text: warnings.append(text)})()
    assert diagnostics.Updater(other, hardware_id="x").period_s == 1.0 and other.timer_period == 1.0
    assert warnings and "diagnostic_updater.period not declared" in warnings[0]


def test_a_new_subscriber_gets_the_statuses_at_once_and_one_that_leaves_nothing():
    """The publisher's matched event publishes an update for a new subscriber (a `./pkm`
    command waited half a period on average for the controller's statuses)."""
    node = FakeNode()
    updater = diagnostics.Updater(node, hardware_id="pkm/test")
    matched = node.event_callbacks.matched
    matched(type("Matched", (), {"current_count_change": 1})())  # no task yet: nothing to say
    assert node.published == []
    updater.add("loop", lambda s: s.summary(diagnostics.OK, "fine"))
    assert len(node.published) == 1  # "Node starting up"
    matched(type("Matched", (), {"current_count_change": 1})())
    assert len(node.published) == 2 and node.published[-1].status[0].message == "fine"
    matched(type("Matched", (), {"current_count_change": -1})())
    assert len(node.published) == 2

