"""diagnostics.py's FrequencyStatus and TimeStampStatus (diagnostic_updater's keys and messages,
plus what to do), and the aggregator's YAML loader, without a ROS graph. The clock is replaced
by a controlled one (time.monotonic in the module)."""

from __future__ import annotations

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
