"""Issue 9: one machine per DDS domain, a node that stops responding, clean stops every time.

End to end through `./pkm up` (real processes, real DDS on the test's domain): a second `./pkm up`
is refused and leaves the first machine moving; a SIGSTOPped node is named and the machine
stopped; repeated starts and stops all exit 0 without a traceback."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import sys
import time

import pytest

from conftest import FAST_DISCOVERY, wait_for
from pkm_controller import topics
from pkm_controller.cli.api.exit_codes import EXIT_MACHINE_UP, EXIT_NODE_SILENT
from pkm_controller.machine import load_machine
from ros_client import MachineClient

pytestmark = [pytest.mark.ros, pytest.mark.slow]

# Without SCHED_FIFO: what is tested does not need it, and on a shared 2-core host real-time
# loops of several machines leave normal processes (the launcher, the test) starved.
UP = [sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY,
      "--realtime-priority", "0", "--ready-timeout", "90"]


def _pids(output: str) -> dict[str, int]:
    return {name: int(pid) for name, pid in re.findall(r"started (\w+) \(pid (\d+)\)", output)}


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _machine_up(proc) -> bool:
    return wait_for(lambda: "machine up" in proc.output() or not proc.running(), 120.0)


def test_a_second_up_is_refused_and_the_first_machine_still_moves(spawn):
    first = spawn([*UP, "--no-record"], timeout_s=240, name="up-first")
    assert _machine_up(first), first.output()
    # The default look at the graph (3.5 s) or longer, not the tests' 0.5 s: the first announcements can
    # be missed, and the next come seconds later (the limit the README states).
    second = spawn([*UP, "--no-record", "--discovery-wait", "4"], timeout_s=90, name="up-second")
    assert wait_for(lambda: not second.running(), 75.0), second.output()
    out = second.output()
    assert second.popen.returncode == EXIT_MACHINE_UP, out
    assert "a machine is already up" in out, out
    # Evidence of each role: the node by name, or a publisher of its topic (whichever the probe
    # discovered first: node names come with the graph's later announcements).
    for role, topic in (("controller", topics.JOINT_COMMANDS.name), ("plant", topics.JOINT_STATES.name)):
        assert re.search(rf"{role}: (node pkm_{role} is up|(pkm_{role}|a node) publishes {topic})", out), out
    assert "started " not in out, out  # refused before any node was started
    # A partial machine of the roles that are up is refused too; the first is still whole.
    plant_again = spawn([*UP, "--only", "plant", "--discovery-wait", "4"], timeout_s=90,
                        name="up-plant-again")
    assert wait_for(lambda: not plant_again.running(), 75.0), plant_again.output()
    assert plant_again.popen.returncode == EXIT_MACHINE_UP, plant_again.output()
    # The evidence: the node by name, or its publisher on /joint_states (whichever was discovered).
    assert re.search(r"plant: (node pkm_plant is up|(pkm_plant|a node) publishes /joint_states)",
                     plant_again.output()), plant_again.output()
    assert first.running(), first.output()
    ws = load_machine(None).workspace
    with MachineClient("second_up_test_client") as client:
        assert client.wait_ready(15.0)
        result = client.move(ws.center[0] + 0.1 * ws.side, ws.center[1], 0.0, feed=0.1, timeout_s=30.0)
    assert result.outcome == "arrived", result
    first.send_signal(signal.SIGINT)
    first.popen.wait(40)
    assert first.popen.returncode == 0, first.output()


@pytest.mark.parametrize("frozen", ["plant", "controller"])
def test_a_frozen_node_is_named_and_the_machine_stopped(spawn, frozen):
    bound_s = 3.0
    up = spawn([*UP, "--no-record", "--silence-timeout", str(bound_s)], timeout_s=180, name=f"up-{frozen}")
    assert _machine_up(up), up.output()
    pids = _pids(up.output())
    node_name = {"plant": "pkm_plant", "controller": "pkm_controller"}[frozen]
    with MachineClient("frozen_test_client", streams=()) as client:
        assert client.wait_for(lambda: client.diagnostic(f"{node_name}: control loop") is not None
                               or any(n.startswith(node_name) for n in client.diagnostics), 15.0)
        os.kill(pids[frozen], signal.SIGSTOP)
        stopped_at = time.monotonic()
        try:
            # Within the bound plus a diagnostics period and the stop of the other nodes.
            assert wait_for(lambda: not up.running(), bound_s + 1.5 + 25.0), up.output()
            took = time.monotonic() - stopped_at
            assert client.wait_for(lambda: client.diagnostic("pkm_launcher: supervision") is not None, 2.0)
            report = client.diagnostic("pkm_launcher: supervision")
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pids[frozen], signal.SIGKILL)  # the launcher's job; by PID if it failed
    out = up.output()
    assert up.popen.returncode == EXIT_NODE_SILENT, out
    assert f"{node_name} is not responding" in out, out
    from diagnostic_msgs.msg import DiagnosticStatus

    assert node_name in report.message and report.level == DiagnosticStatus.ERROR, report
    # Noticed after the bound, not before (diagnostics come at 1 Hz).
    assert took >= bound_s, took
    assert not [name for name, pid in pids.items() if _alive(pid)], out


def test_repeated_clean_stops_all_exit_0_without_a_traceback(spawn):
    # Three whole machines; the shutdown race itself is reproduced node by node in
    # test_node_shutdown.py (it failed 2 of 3 stops before the fix).
    for attempt in range(3):
        up = spawn([*UP, "--no-record"], timeout_s=150, name=f"up-clean-{attempt}")
        assert _machine_up(up), up.output()
        time.sleep(0.5)  # the loops are running at the signal
        up.send_signal(signal.SIGINT)
        up.popen.wait(40)
        out = up.output()
        assert up.popen.returncode == 0, out
        assert "Traceback" not in out and "exited with code" not in out, out
        codes = re.search(r"stopped: (.*)", out)
        assert codes and set(re.findall(r"\(exit (-?\d+|None)\)", codes.group(1))) == {"0"}, out
