"""`./pkm up` end to end: every node in its own process, a clean stop on SIGINT that leaves no
process behind (checked by PID), the recorder's bag finalised; `--only` subsets that together
make one machine (as on two hosts of one DDS domain)."""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

import pytest

from conftest import wait_for
from pkm_controller.machine import load_machine
from ros_client import MachineClient

pytestmark = [pytest.mark.ros, pytest.mark.slow]

UP = [sys.executable, "-m", "pkm_controller.cli.main", "up"]


def _pids(output: str) -> dict[str, int]:
    return {name: int(pid) for name, pid in re.findall(r"started (\w+) \(pid (\d+)\)", output)}


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is gone for our purpose only once reaped; the launcher reaps its children.
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_up_then_sigint_stops_everything_and_finalises_the_bag(spawn, tmp_path: Path):
    bag = tmp_path / "up_test.mcap"
    up = spawn([*UP, "--run-name", "uptest", "--bag", str(bag)], timeout_s=90, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 45.0), up.output()
    pids = _pids(up.output())
    assert set(pids) == {"controller", "watchdog", "plant", "aggregator", "recorder"}, up.output()
    assert all(_alive(pid) for pid in pids.values())
    with MachineClient("launcher_test_client") as client:
        assert client.wait_ready(15.0)
    up.send_signal(signal.SIGINT)
    up.popen.wait(40)
    out = up.output()
    assert up.popen.returncode == 0, out
    assert "stopped:" in out
    assert not [name for name, pid in pids.items() if _alive(pid)], out
    assert bag.is_file() and bag.stat().st_size > 0
    assert f"bag: {bag}" in out


def test_only_subsets_make_one_machine(spawn):
    plant = spawn([*UP, "--only", "plant"], timeout_s=90, name="up-plant")
    rest = spawn([*UP, "--only", "controller", "watchdog"], timeout_s=90, name="up-rest")
    for proc in (plant, rest):
        assert wait_for(lambda p=proc: "machine up" in p.output() or not p.running(), 45.0), proc.output()
    assert set(_pids(plant.output())) == {"plant"}
    assert set(_pids(rest.output())) == {"controller", "watchdog"}
    ws = load_machine(None).workspace
    with MachineClient("subset_test_client") as client:
        assert client.wait_ready(15.0)
        result = client.move(ws.center[0] + 0.1 * ws.side, ws.center[1], 0.0, feed=0.1, timeout_s=30.0)
    assert result.outcome == "arrived", result
    pids = {**_pids(plant.output()), **_pids(rest.output())}
    for proc in (rest, plant):
        proc.send_signal(signal.SIGINT)
        proc.popen.wait(30)
        assert proc.popen.returncode == 0, proc.output()
    assert not [name for name, pid in pids.items() if _alive(pid)]


def test_single_process_machine_moves_and_stops_cleanly(spawn):
    up = spawn([*UP, "--single-process", "--no-record"], timeout_s=90, name="up-single")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 45.0), up.output()
    pids = _pids(up.output())
    # Controller, watchdog and plant in one process; the aggregator keeps its own.
    assert set(pids) == {"machine", "aggregator"}, up.output()
    ws = load_machine(None).workspace
    with MachineClient("single_process_client") as client:
        assert client.wait_ready(15.0)
        result = client.move(ws.center[0], ws.center[1] + 0.1 * ws.side, 0.0, feed=0.1, timeout_s=30.0)
    assert result.outcome == "arrived", result
    up.send_signal(signal.SIGINT)
    up.popen.wait(40)
    assert up.popen.returncode == 0, up.output()
    assert not _alive(pids["machine"]) and not _alive(pids["aggregator"])
