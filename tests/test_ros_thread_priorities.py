"""The machine's Fast DDS sender threads never run at real-time priority.

What it answers: a reliable subscriber of every stream (what `ros2 topic echo`, a recorder or a
viewer is) that stops taking for a while (Ctrl-Z, a starved viewer) asks, when it comes back, for
the samples it missed. The machine's Fast DDS flow-controller threads (`dds.asyn.*`), which send
those repairs, ran SCHED_FIFO like every other helper thread of a machine process, and Fast DDS
2.14 retries a repair it cannot send at once without sleeping: three such loops took both cores
and starved every normally scheduled process, the subscriber they waited for included. By hand
(December 18, `./pkm up --foxglove` with its recorder, such a subscriber SIGSTOPped for 8 s): 2 of
2 runs ended with supervision stopping the machine; first-motion benchmark batches died that way,
the host's load average at 54. With those threads at normal priority: 3 of 3 runs stayed up.

Asserted here on the real machine at its default priorities: every such thread of the controller,
the watchdog and the plant is SCHED_OTHER while the process runs a SCHED_FIFO loop. The stop-and-
continue scenario itself is not asserted: a subscriber silent for more than 1 s also makes Fast
DDS's shared-memory transport give its port up and reopen it, and a publish can wait up to 2 s in
that (README, "Safety and security"), which on a slow host still made a node miss its heartbeat
(one CI run of such a test with this change: supervision stopped the machine)."""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

import pytest

from conftest import FAST_DISCOVERY, wait_for
from pkm_controller.nodes._realtime import UNPRIORITISED_THREAD_PREFIXES

pytestmark = [pytest.mark.ros, pytest.mark.slow]

MACHINE_NODES = ("controller", "watchdog", "plant")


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


def test_the_fast_dds_sender_threads_of_the_machine_run_at_normal_priority(spawn, tmp_path):
    up = spawn([sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY, "--foxglove",
                "--foxglove-port", "0", "--bag", str(tmp_path / "priorities.mcap"), "--ready-timeout", "90"],
               timeout_s=150, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 120.0), up.output()
    assert up.running(), up.output()
    pids = {name: int(pid) for name, pid in re.findall(r"started (\w+) \(pid (\d+)\)", up.output())}
    for node in MACHINE_NODES:
        # A node is "up" at its first diagnostics, which can come just before it starts its loop
        # and prioritises its threads (a CI run: the plant's threads all SCHED_OTHER right then).
        assert wait_for(lambda: any(policy == os.SCHED_FIFO for _, policy in _threads(pids[node]).values()),  # noqa: B023
                        10.0), (node, _threads(pids[node]))
        threads = _threads(pids[node])
        senders = [policy for name, policy in threads.values()
                   if name.startswith(UNPRIORITISED_THREAD_PREFIXES)]
        assert senders, (node, "no Fast DDS flow-controller thread found", threads)
        assert all(policy == os.SCHED_OTHER for policy in senders), (node, threads)
    up.send_signal(signal.SIGINT)
    up.popen.wait(60)
    assert up.popen.returncode == 0, up.output()
