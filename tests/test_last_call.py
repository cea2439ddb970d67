"""kinematics.LastCall: the cores' memo of their last evaluation (a machine at rest evaluates the
same joints and poses every period). It must never change a result: same bits in, same result
out, and anything else is computed."""

from __future__ import annotations

import math

import pytest

from pkm_controller import safety
from pkm_controller.kinematics import LastCall
from sim_machine import SimulatedMachine, setpoint, trajectory_command


def test_the_same_three_values_are_computed_once_and_any_other_again() -> None:
    calls: list[tuple[float, float, float]] = []

    def total(a: float, b: float, c: float) -> tuple[float]:
        calls.append((a, b, c))
        return (a + b + c,)

    memo = LastCall(total)
    first = memo(1.0, 2.0, 3.0)
    assert first == (6.0,) and memo(1.0, 2.0, 3.0) is first
    assert len(calls) == 1
    memo(1.0, 2.0, math.nextafter(3.0, 4.0))  # one bit apart
    assert len(calls) == 2
    # 0.0 == -0.0, but atan2 tells them apart: the memo compares bits, not values.
    memo(0.0, 0.0, 0.0)
    memo(-0.0, 0.0, 0.0)
    assert len(calls) == 4
    memo(1.0, 2.0, 3.0)  # only the last call is kept
    assert len(calls) == 5


def test_a_none_result_is_not_taken_for_a_kept_one() -> None:
    calls = []

    def unreachable(a: float, b: float, c: float) -> None:
        calls.append(a)

    memo = LastCall(unreachable)
    assert memo(9.0, 9.0, 9.0) is None and memo(9.0, 9.0, 9.0) is None
    assert len(calls) == 2


def _script(machine: SimulatedMachine) -> list[str]:
    """Rest, a move at full feed, rest, a trajectory, a move into the watchdog's band: every state
    and every margin report, as text (NaN compares equal as text, bit-exact floats)."""
    machine.run(0.2)
    machine.send(setpoint(0.15, -0.1, 0.2, feed=0.2, stamp_ns=machine.now_ns))
    machine.run(1.5)
    machine.send(trajectory_command([(0.0, 0.15, -0.1, 0.2, 0.0), (0.4, 0.0, 0.05, -0.1, 0.0),
                                     (0.9, -0.1, 0.0, 0.0, 0.0)], stamp_ns=machine.now_ns))
    machine.run(1.5)
    machine.send(setpoint(0.55, 0.0, 0.0, feed=0.2, stamp_ns=machine.now_ns))
    machine.run(2.0)
    return [repr(s) for s in machine.states] + [repr(r) for r in machine.reports]


def test_a_machine_with_the_memos_runs_exactly_as_one_that_computes_every_call(
        monkeypatch: pytest.MonkeyPatch) -> None:
    strict = safety.WatchdogConfig(decelerate_threshold=0.6, halt_threshold=0.45)
    with_memos = _script(SimulatedMachine(watchdog=strict))
    monkeypatch.setattr(LastCall, "__call__", lambda self, a, b, c: self._fn(a, b, c))
    computing_every_call = _script(SimulatedMachine(watchdog=strict))
    assert len(with_memos) == len(computing_every_call) > 2000
    assert with_memos == computing_every_call


def test_at_rest_the_controller_evaluates_its_feedback_once() -> None:
    machine = SimulatedMachine()
    machine.run(0.5)  # settled: the same joints come every period
    calls = 0
    fk = machine.controller._feedback_fk
    inner = fk._fn

    def counting(a: float, b: float, c: float):  # type: ignore[no-untyped-def]
        nonlocal calls
        calls += 1
        return inner(a, b, c)

    fk._fn = counting
    machine.run(0.5)
    assert calls <= 1
