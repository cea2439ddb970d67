"""`./pkm up` end to end: every node in its own process, a clean stop on SIGINT that leaves no
process behind (checked by PID), the recorder's bag finalised; `--only` subsets that together
make one machine (as on two hosts of one DDS domain)."""

from __future__ import annotations

import itertools
import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest

from conftest import FAST_DISCOVERY, wait_for
from pkm_controller import fastdds_shm
from pkm_controller.machine import load_machine
from ros_client import LOOP_DIAGNOSTICS, MachineClient, stall_tolerant_up_args

pytestmark = [pytest.mark.ros, pytest.mark.slow]

UP = [sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY, *stall_tolerant_up_args()]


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
    # What a Fast DDS process killed with SIGKILL leaves (tests/test_ros_shm.py makes a real one):
    # a segment whose lock nobody holds, an hour old. `./pkm up` removes it before it starts.
    zombie = [fastdds_shm.SHM_DIRECTORY / f"fastrtps_{os.getpid():016x}{suffix}" for suffix in ("", "_el")]
    for path in zombie:
        path.write_bytes(b"")
        os.utime(path, (time.time() - 3600.0, time.time() - 3600.0))
    up = spawn([*UP, "--run-name", "uptest", "--bag", str(bag)], timeout_s=90, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 45.0), up.output()
    assert "shared memory: removed" in up.output(), up.output()
    assert not [path for path in zombie if path.exists()]
    pids = _pids(up.output())
    assert set(pids) == {"controller", "watchdog", "plant", "aggregator", "scene", "recorder"}, up.output()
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
    # Controller, watchdog and plant in one process; the aggregator and the scene keep their own.
    assert set(pids) == {"machine", "aggregator", "scene"}, up.output()
    ws = load_machine(None).workspace
    with MachineClient("single_process_client") as client:
        assert client.wait_ready(15.0)
        result = client.move(ws.center[0], ws.center[1] + 0.1 * ws.side, 0.0, feed=0.1, timeout_s=30.0)
    assert result.outcome == "arrived", result
    up.send_signal(signal.SIGINT)
    up.popen.wait(40)
    assert up.popen.returncode == 0, up.output()
    assert not [name for name, pid in pids.items() if _alive(pid)]


def _loop_periods(status) -> int:
    """Periods a loop has been through, run or skipped, from its diagnostic status."""
    values = {kv.key: kv.value for kv in status.values}
    return int(values["periods [-]"]) + int(values["periods skipped [-]"])


def test_rate_sets_the_period_of_the_whole_machine(spawn):
    """`./pkm up --rate 1000`: every loop of the machine goes through 1000 periods a second (its
    own counters, on /diagnostics), and the controller's state, the plant's joint states and the
    watchdog's margins come at 1 kHz (header stamps). The counters decide the rate: a Python
    client taking three 1 kHz streams on a loaded 2-core host drops most of their samples (in
    CI: a median spacing of 2-4 ms), so the streams only have to show samples an odd number of
    ms apart, which a 500 Hz stream does not."""
    from pkm_controller import conversions

    up = spawn([*UP, "--rate", "1000", "--no-record"], timeout_s=90, name="up_rate")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 45.0), up.output()
    with MachineClient("rate_test_client", streams=("state", "joints", "measured")) as client:
        assert client.wait_ready(15.0)
        assert client.wait_for(lambda: all(client.diagnostic(n) for n in LOOP_DIAGNOSTICS.values()), 10.0)
        start = time.monotonic()
        first = {node: client.diagnostic_with_stamp(name) for node, name in LOOP_DIAGNOSTICS.items()}
        # Diagnostics come at 1 Hz (later when a busy node's executor is late): until each loop
        # has a status made at least 2 s after the first one seen of it. Up to 30 s: at 1 kHz the
        # loops take most of the 2 cores, and a CI run's executors had not made one in 15 s.
        def spanned(node: str) -> bool:
            stamp = client.diagnostic_with_stamp(LOOP_DIAGNOSTICS[node])[1]
            return (conversions.time_to_ns(stamp) - conversions.time_to_ns(first[node][1])) >= 2e9
        assert client.wait_for(lambda: all(spanned(node) for node in LOOP_DIAGNOSTICS), 30.0), \
            [(node, client.diagnostic_with_stamp(name)[1]) for node, name in LOOP_DIAGNOSTICS.items()]
        for node, name in LOOP_DIAGNOSTICS.items():
            (s0, stamp0), (s1, stamp1) = first[node], client.diagnostic_with_stamp(name)
            t0, t1 = conversions.time_to_ns(stamp0) * 1e-9, conversions.time_to_ns(stamp1) * 1e-9
            rate = (_loop_periods(s1) - _loop_periods(s0)) / (t1 - t0)
            # Within 15 %: a loop stalled when its status was made lags its stamp (905/s seen on a
            # starved host); a loop left at 500 Hz is 50 % off.
            assert abs(rate - 1000.0) < 150.0, (node, f"{rate:.0f} periods/s")
        for key in ("state", "joints", "measured"):
            stamps = [conversions.time_to_ns(m.header.stamp) for m in client.since(key, start)]
            spacings_ms = [(b - a) * 1e-6 for a, b in itertools.pairwise(stamps)]
            # Samples an odd number of ms apart (1, 3, 5 ... ms): at 1 kHz about half of them
            # whichever samples the client drops; at 500 Hz only around a late wake-up (at most 1
            # in 2 000 seen on a quiet host). Few are asked for: at 1 kHz the machine's SCHED_FIFO
            # threads take most of 2 cores, and this ordinary process then got as few as 17
            # samples of a stream in 2 s (a CI run: only 4 spacings within 0.2 ms of 1 ms).
            odd = [d for d in spacings_ms if round(d) % 2 == 1 and abs(d - round(d)) < 0.3]
            assert len(odd) >= 5, (key, "few samples an odd number of ms apart", len(spacings_ms))
    up.send_signal(signal.SIGINT)
    up.popen.wait(40)
    assert up.popen.returncode == 0, up.output()


@pytest.mark.parametrize(("rate", "node", "expected"), [
    (None, "controller", []),
    (1000.0, "controller", ["control_rate_hz:=1000.0"]),
    (1000.0, "watchdog", ["loop_rate_hz:=1000.0"]),
    (2000.0, "plant", ["publish_rate_hz:=2000.0", "plant_rate_hz:=2000.0"]),
    (250.0, "plant", ["publish_rate_hz:=250.0", "plant_rate_hz:=1000.0"]),
    (1000.0, "recorder", []),
])
def test_one_rate_reaches_every_loop(rate, node, expected):
    from pkm_controller.launcher import LaunchOptions, ros_args

    args = ros_args(node, LaunchOptions(rate_hz=rate))
    overrides = [args[i + 1] for i, a in enumerate(args) if a == "-p" and "rate_hz" in args[i + 1]]
    assert overrides == expected


def test_realtime_priority_reaches_the_machine_nodes_only():
    from pkm_controller.launcher import LaunchOptions, ros_args

    for node in ("controller", "watchdog", "plant"):
        assert "realtime_priority:=0" in ros_args(node, LaunchOptions(realtime_priority=0))
        assert not any("realtime_priority" in a for a in ros_args(node, LaunchOptions()))
    assert not any("realtime_priority" in a for a in ros_args("recorder", LaunchOptions(realtime_priority=7)))


def test_single_process_puts_every_override_after_every_parameter_file():
    # A parameter file read after a `-p` override sets the value back: `--rate` must win.
    from pkm_controller.launcher import Launcher, LaunchOptions

    class Recording(Launcher):
        def _spawn(self, name, argv, nodes):
            self.argv_of = {**getattr(self, "argv_of", {}), name: argv}

    launcher = Recording(LaunchOptions(single_process=True, rate_hz=1000.0, record=False))
    launcher.start()
    argv = launcher.argv_of["machine"]
    files = [i for i, a in enumerate(argv) if a == "--params-file"]
    overrides = [i for i, a in enumerate(argv) if a == "-p"]
    assert len(files) == 3 and overrides and max(files) < min(overrides)
    assert "publish_rate_hz:=1000.0" in argv and "control_rate_hz:=1000.0" in argv


STUCK_NODE = """
import time
from pkm_controller.nodes._runner import ignore_stop_signals, record_stop_signals
record_stop_signals()
ignore_stop_signals()  # as a node does once its clean-up has begun
print("stuck node up", flush=True)
def stuck_in_its_clean_up():
    while True:
        time.sleep(0.05)
stuck_in_its_clean_up()
"""


def test_a_child_that_outlives_sigint_and_sigterm_shows_its_stacks_then_is_killed(capsys):
    # CI once saw a clean stop of `./pkm up` end with "watchdog (exit -9)" and nothing in the log
    # to say where that node had been stuck for the 8 s of SIGINT and SIGTERM.
    from pkm_controller.launcher import Launcher, LaunchOptions

    launcher = Launcher(LaunchOptions(record=False, quiet=True))
    child = launcher._spawn("aggregator", [sys.executable, "-c", STUCK_NODE], ("stuck_node",))
    try:
        assert wait_for(lambda: "stuck node up" in child.lines, 30.0), child.lines
        codes = launcher.stop(grace_s=0.5)
    finally:
        if child.running():
            child.popen.kill()
    assert codes == {"aggregator": -signal.SIGKILL}
    # faulthandler's dump, written before the kill, names the function; the launcher's output
    # pump may still be reading it from the pipe.
    assert wait_for(lambda: any("in stuck_in_its_clean_up" in line for line in child.lines), 10.0), \
        child.lines
    err = capsys.readouterr().err
    assert f"aggregator (pid {child.pid}) did not stop within 3.5 s of SIGINT and SIGTERM" in err, err
