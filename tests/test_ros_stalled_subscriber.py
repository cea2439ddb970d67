"""Issue 9: with `./pkm up --udp-only`, a subscriber that stops reading does not stall the
machine, and gets data again when it continues.

What it answers: Fast DDS's shared-memory transport marks the port of a subscriber that has not
read for 1 s as dead, and a writer that then publishes to it reopens the port and waits for its
listener inside the publish call, up to 2 s. With a subscriber of every stream SIGSTOPped for 5 s
(Ctrl-Z on `ros2 topic echo` does that), by hand: the controller's loop 2.0 s late (1 249 periods
skipped), every stream silent 2 s, in 1 of 2 runs; this test before the change: the plant's loop
1.0 s late in 1 of 3 runs. `--udp-only` runs the machine's processes on UDP only
(pkm_controller.dds_transport; not the default: it costs the loops CPU, README "Transport").
Asserted on the real `./pkm up --udp-only` in the default discovery range: no machine process
maps Fast DDS's shared memory, every UDP socket of theirs is on 127.0.0.1; then, over two such
stops, that no loop falls behind by as much as those waits, that nothing halts or faults, that
the subscriber receives again once continued, and that a move then arrives."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest

from conftest import FAST_DISCOVERY, wait_for
from pkm_controller.controller_core import ControllerMode
from ros_client import LOOP_DIAGNOSTICS, MachineClient, stall_tolerant_up_args

pytestmark = [pytest.mark.ros, pytest.mark.slow]

STOPPED_S = 5.0
"""How long the subscriber is stopped (s): well past the 1 s after which shared memory gave it up."""
STOPS = 2
"""Stopped and continued twice: one stop of the shared-memory version stalled a loop in 1 of 3 runs."""
HALT_MODES = (int(ControllerMode.HALTED), int(ControllerMode.FAULT))
LATENESS_BOUND_S = 1.5
"""Above what a loop still waits here with UDP (0.51-0.66 s in 5 of 12 runs: the plant's loop caught
by py-spy in a publish waiting for the writer's lock, while the continued subscriber's repairs go
out; not removed), below the shared-memory waits (1 s a try, 2 tries: 1.0 and 2.0 s seen). The
transport itself is asserted exactly (no shared memory, loopback sockets)."""


def _received(taker) -> list[dict]:
    return [line for line in (json.loads(raw) for raw in taker.output().splitlines() if raw.startswith("{"))
            if "joints" in line]


def _udp_addresses(pid: int) -> set[str]:
    """The local IPv4 addresses of pid's UDP sockets (/proc/<pid>/fd against /proc/net/udp)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    addresses = set()
    for line in Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            hex_ip = fields[1].split(":")[0]
            addresses.add(".".join(str(int(hex_ip[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return addresses


def _max_lateness_s(status) -> float:
    return float({kv.key: kv.value for kv in status.values}["max lateness [s]"])


def test_a_stopped_subscriber_does_not_stall_the_machine_and_receives_again(spawn):
    up = spawn([sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY,
                *stall_tolerant_up_args(), "--no-record", "--udp-only"], timeout_s=120, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 60.0), up.output()
    assert "machine transport: UDP on 127.0.0.1 only" in up.output(), up.output()
    for name, pid in re.findall(r"started (\w+) \(pid (\d+)\)", up.output()):
        maps = Path(f"/proc/{pid}/maps").read_text()
        assert "/dev/shm/fastrtps_" not in maps, (name, "maps Fast DDS shared memory")
        addresses = _udp_addresses(int(pid))
        assert addresses == {"127.0.0.1"}, (name, addresses)
    taker = spawn([sys.executable, str(Path(__file__).with_name("stream_taker.py"))], timeout_s=90,
                  name="taker")
    assert wait_for(lambda: '"ready": true' in taker.output() or not taker.running(), 40.0), taker.output()
    assert wait_for(lambda: len(_received(taker)) >= 5 and _received(taker)[-1]["joints"] > 0, 10.0), \
        taker.output()
    with MachineClient("stall_observer", streams=("state",)) as client:
        assert client.wait_ready(15.0, keys=("state",))
        assert client.wait_for(lambda: all(client.diagnostic(n) for n in LOOP_DIAGNOSTICS.values()), 10.0)
        t_start = time.monotonic()
        # The loops' maxima since they started: one held up before this (a start on a starved
        # host) leaves nothing to judge by, the same maximum afterwards passes.
        lateness_before = {name: _max_lateness_s(client.diagnostic(name))
                           for name in LOOP_DIAGNOSTICS.values()}
        for _ in range(STOPS):
            before = len(_received(taker))
            taker.send_signal(signal.SIGSTOP)
            time.sleep(STOPPED_S)
            taker.send_signal(signal.SIGCONT)
            wanted = _received(taker)[before - 1]["joints"] + 100
            # Continued, it receives again (shared memory could give its port up for good).
            assert wait_for(lambda: _received(taker)[-1]["joints"] > wanted, 15.0), \
                _received(taker)[-3:]  # noqa: B023 - used within the iteration
        # Until each loop has published diagnostics made after the stops (they come at 1 Hz).
        time.sleep(2.5)
        assert up.running(), up.output()
        for name in LOOP_DIAGNOSTICS.values():
            status = client.diagnostic(name)
            lateness = _max_lateness_s(status)
            assert lateness < LATENESS_BOUND_S or lateness == lateness_before[name], (name, status.values)
        states = client.since("state", t_start)
        assert states, "no controller state"
        stopped = {(ControllerMode.label_of(s.mode), s.reason) for s in states if s.mode in HALT_MODES}
        assert not stopped, stopped
        result = client.move(0.02, 0.01, 0.0, timeout_s=30.0)
        assert result.outcome == "arrived", result
    up.send_signal(signal.SIGINT)
    up.popen.wait(40)
    assert up.popen.returncode == 0, up.output()
