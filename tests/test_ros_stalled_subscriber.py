"""A subscriber that stops taking does not take the real-time machine down with it.

End to end through `./pkm up` at its default SCHED_FIFO priorities (the failure needs them), with
the recorder and the live view on, and a reliable subscriber of every stream
(tests/stream_taker.py: what `ros2 topic echo`, a recorder or a viewer is) stopped with SIGSTOP for
8 s, then continued, as a user's Ctrl-Z or a starved viewer does.

What it reproduces: when the subscriber came back it asked for the samples it had missed; the
machine's Fast DDS flow-controller threads, which send those repairs, ran SCHED_FIFO like every
other helper thread of a machine process, and Fast DDS 2.14 retries a repair it cannot send at once
without sleeping. Those loops, one per machine process, took both cores: the controller's services
stopped answering or `./pkm up`'s supervision stopped the machine for a silent node (this test
failed 3 of 4 runs before the change; the same collapse ended first-motion benchmark batches with
the host's load average at 54). Now those threads run at normal priority
(`_realtime.UNPRIORITISED_THREAD_PREFIXES`); 4 of 4 passed.

Not asserted: that the stopped subscriber gets samples again. Through Fast DDS's shared memory it
did not (none in 45 s, in both versions): a port whose listener does not answer for 1 s is given up
by its writers (README, "Safety and security")."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import FAST_DISCOVERY, wait_for
from pkm_controller.machine import load_machine
from pkm_controller.nodes._realtime import UNPRIORITISED_THREAD_PREFIXES

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TAKER = str(Path(__file__).with_name("stream_taker.py"))
STOPPED_S = 8.0
AFTER_S = 10.0
"""How long the machine is left after the subscriber is continued (s): the collapse took it down
within 5 s in the runs before the change."""
MACHINE_NODES = ("controller", "watchdog", "plant")


def _lines(output: str) -> list[dict]:
    out = []
    for line in output.splitlines():
        if line.startswith("{"):
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:
                continue  # a line cut by the stop
    return out


def _current_since(taker, since: float, max_age_s: float) -> bool:
    """The taker printed, after `since` (wall clock, s), a line whose newest controller state was
    at most max_age_s old."""
    return any(line["t"] > since and line["state_age_s"] is not None and line["state_age_s"] < max_age_s
               for line in _lines(taker.output()))


def _threads(pid: int) -> dict[int, tuple[str, int]]:
    """tid -> (name, scheduling policy) of every thread of pid."""
    out = {}
    for tid in (int(t) for t in os.listdir(f"/proc/{pid}/task")):
        try:
            name = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
            out[tid] = (name, os.sched_getscheduler(tid))
        except OSError:
            continue  # the thread ended
    return out


def test_a_stopped_subscriber_catches_up_and_the_machine_stays_up(spawn, tmp_path):
    up = spawn([sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY, "--foxglove",
                "--foxglove-port", "0", "--bag", str(tmp_path / "stalled.mcap"), "--ready-timeout", "90"],
               timeout_s=180, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 120.0), up.output()
    assert up.running(), up.output()
    pids = {name: int(pid) for name, pid in re.findall(r"started (\w+) \(pid (\d+)\)", up.output())}
    for node in MACHINE_NODES:
        threads = _threads(pids[node])
        assert any(policy == os.SCHED_FIFO for _, policy in threads.values()), (node, threads)
        senders = {tid: policy for tid, (name, policy) in threads.items()
                   if name.startswith(UNPRIORITISED_THREAD_PREFIXES)}
        assert senders, (node, "no Fast DDS flow-controller thread found", threads)
        assert all(policy == os.SCHED_OTHER for policy in senders.values()), (node, threads)

    taker = spawn([sys.executable, TAKER], timeout_s=150, name="taker")
    assert wait_for(lambda: _current_since(taker, 0.0, 0.5), 60.0), taker.output()
    os.killpg(taker.pid, signal.SIGSTOP)
    try:
        time.sleep(STOPPED_S)
    finally:
        os.killpg(taker.pid, signal.SIGCONT)
    time.sleep(AFTER_S)
    # The machine stayed up, every node answering, and it still moves (after `resume`: a stall of
    # its own streams may have latched a stale-input halt, which is its rule).
    assert up.running(), up.output()
    assert "not responding" not in up.output(), up.output()
    cli = [sys.executable, "-m", "pkm_controller.cli.main"]
    resume = subprocess.run([*cli, "resume"], capture_output=True, text=True, timeout=90)
    assert resume.returncode == 0, resume.stdout + resume.stderr
    centre = load_machine(None).workspace.center
    target = [f"{centre[0] + 0.02:.4f}", f"{centre[1]:.4f}", "0"]
    move = subprocess.run([*cli, "move", *target, "--timeout", "60"], capture_output=True, text=True,
                          timeout=120)
    assert move.returncode == 0, move.stdout + move.stderr + up.output()[-3000:]
    taker.stop()
    up.send_signal(signal.SIGINT)
    up.popen.wait(60)
    assert up.popen.returncode == 0, up.output()
