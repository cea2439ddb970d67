"""No command is lost (issue 9): a burst of setpoints from one client reaches the controller and
the bag, every one of them, with the recorder on (`./pkm up` as a user runs it)."""

from __future__ import annotations

import signal
import sys

import pytest

from conftest import FAST_DISCOVERY, wait_for
from pkm_controller import conversions, topics
from pkm_controller.machine import load_machine
from ros_client import MachineClient, stall_tolerant_up_args
from test_recorder_support import decode_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]

UP = [sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY, *stall_tolerant_up_args()]
BURST = 10_000  # the burst: 7 577 and 8 740 of 10 000 were recorded before


def _diagnostic_value(client: MachineClient, name: str, key: str) -> str | None:
    status = client.diagnostic(name)
    if status is None:
        return None
    return next((kv.value for kv in status.values if kv.key == key), None)


def test_a_burst_of_setpoints_reaches_the_controller_and_the_bag(spawn, tmp_path):
    bag = tmp_path / "burst.mcap"
    up = spawn([*UP, "--bag", str(bag)], timeout_s=240, name="up_burst")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 60.0), up.output()
    centre = load_machine(None).workspace.center
    with MachineClient("burst_client", streams=("state",)) as client:
        assert client.wait_ready(30.0, keys=("state",))
        # The recorder too subscribes (the client then waits for every subscriber the graph knows of).
        assert client.wait_for(lambda: client.node.count_subscribers(topics.TOOL_SETPOINT.name) >= 2, 30.0)
        stamps = [client.send_setpoint(centre[0] + 1e-6 * (i % 100), centre[1], 0.0, feed=0.05)
                  for i in range(BURST)]
        assert len({conversions.time_to_ns(s) for s in stamps}) == BURST  # each one distinct
        assert client.wait_for(lambda: client.get("state") is not None and conversions.same_stamp(
            client.get("state").last_command_stamp, stamps[-1]), 60.0), (client.get("state"), stamps[-1])
        # The controller counted every command it was handed (diagnostics at 1 Hz).
        command_status = topics.CONTROLLER_COMMAND_STATUS
        assert client.wait_for(lambda: _diagnostic_value(client, command_status, "commands received [-]")
                               == str(BURST), 10.0), client.diagnostic(command_status)
    up.send_signal(signal.SIGINT)
    up.popen.wait(60)
    assert up.popen.returncode == 0, up.output()[-2000:]
    setpoints = decode_bag(bag)[topics.TOOL_SETPOINT.name]
    assert len(setpoints) == BURST
    recorded = sorted(m["header"]["stamp"]["sec"] * 10**9 + m["header"]["stamp"]["nanosec"]
                      for _, _, m in setpoints)
    assert recorded == sorted(conversions.time_to_ns(s) for s in stamps)


def test_a_superseded_command_is_reported_to_its_sender_with_the_reason(spawn, tmp_path):
    """Issue 9: a client whose command another client replaced ended after its timeout with an
    empty reason (`no arrival within the timeout ()`)."""
    up = spawn([*UP, "--no-record"], timeout_s=180, name="up_superseded")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 60.0), up.output()
    ws = load_machine(None).workspace
    with MachineClient("first_client", streams=("state",)) as first, \
            MachineClient("second_client", streams=("state",)) as second:
        assert first.wait_ready(30.0, keys=("state",)) and second.wait_ready(30.0, keys=("state",))
        slow = first.send_setpoint(ws.center[0] + 0.3 * ws.side, ws.center[1], 0.0, feed=0.01)
        assert first.wait_for(lambda: conversions.same_stamp(first.get("state").last_command_stamp,
                                                             slow), 10.0)
        later = second.send_setpoint(ws.center[0], ws.center[1] + 0.05 * ws.side, 0.0, feed=0.05)
        result = first.wait_result(slow, timeout_s=20.0)
        assert result.outcome == "superseded", result
        assert result.reason.startswith("superseded by another command")
        assert second.wait_result(later, timeout_s=30.0).outcome == "arrived"
        # A command the controller never names ends with a reason too, not an empty one.
        from builtin_interfaces.msg import Time
        never = first.wait_result(Time(sec=1, nanosec=0), timeout_s=1.0)
        assert never.outcome == "timeout" and never.reason.startswith("the controller never reported")
    up.send_signal(signal.SIGINT)
    up.popen.wait(60)


FRESH_CLIENTS = 8


def test_the_first_command_of_every_fresh_client_is_in_the_bag(spawn, tmp_path):
    """A new `./pkm move` process found the controller before the recorder (its view of the graph
    listed only the controller) and published: 6 of 20 such setpoints were missing from the bag
    while every move arrived. Each client now also waits for the subscribers the controller sees."""
    bag = tmp_path / "fresh.mcap"
    up = spawn([*UP, "--bag", str(bag)], timeout_s=240, name="up_fresh")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 60.0), up.output()
    centre = load_machine(None).workspace.center
    for i in range(FRESH_CLIENTS):
        x = centre[0] + (0.01 if i % 2 else -0.01)
        move = spawn([sys.executable, "-m", "pkm_controller.cli.main", "move", f"{x}", f"{centre[1]}", "0",
                      "--feed", "0.2", "--timeout", "30"], timeout_s=60, name=f"move{i}")
        assert move.popen.wait(60) == 0, move.output()
        assert "arrived" in move.output(), move.output()
    up.send_signal(signal.SIGINT)
    up.popen.wait(60)
    assert up.popen.returncode == 0, up.output()[-2000:]
    setpoints = decode_bag(bag)[topics.TOOL_SETPOINT.name]
    assert len(setpoints) == FRESH_CLIENTS, f"{len(setpoints)} of {FRESH_CLIENTS} setpoints in the bag"
