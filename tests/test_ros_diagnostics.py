"""Diagnostics as a ROS user sees them: the machine (plant, controller, watchdog) and the
diagnostic aggregator, each in its own process, watched by the real `diag-monitor` client of
ros2-diag-monitor (a Textual app, run under a pseudo-terminal, with its --log-file recording
every item's level as it first appears and each change). With its defaults it reads
/diagnostics_agg; with --topic /diagnostics the nodes' own statuses. Then a silent node's items
go STALE in /diagnostics_agg."""

from __future__ import annotations

import contextlib
import json
import os
import pty
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from conftest import ManagedProcess, python_module, wait_for
from pkm_controller import conversions
from ros_client import MachineClient, start_machine, stop_machine

pytestmark = [pytest.mark.ros, pytest.mark.slow]

TASKS = {"Controller": ("pkm_controller", ["control loop", "command"]),
         "Watchdog": ("pkm_watchdog", ["singularity margins", "inputs"]),
         "Plant": ("pkm_plant", ["axes", "servo loop", "command source"]),
         "Diagnostics": ("pkm_diagnostic_aggregator", ["aggregation"])}
AGG_ITEMS = {"/PKM", *(f"/PKM/{group}" for group in TASKS),
             *(f"/PKM/{group}/{task}" for group, (_, tasks) in TASKS.items() for task in tasks)}
NODE_ITEMS = {f"{node}: {task}" for node, tasks in TASKS.values() for task in tasks}
LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}


class PtyProcess:
    """A terminal program under a pseudo-terminal and `timeout`, its screen output drained (so
    that it never blocks on a full terminal), stopped by PID: 'q' first, then signals."""

    def __init__(self, argv: list[str], *, timeout_s: float, env: dict[str, str]) -> None:
        master, slave = pty.openpty()
        os.set_blocking(master, True)
        self.master = master
        self.popen = subprocess.Popen(
            ["timeout", "--signal=INT", "--kill-after=5", str(int(timeout_s)), *argv],
            stdin=slave, stdout=slave, stderr=slave, env=env, start_new_session=True, close_fds=True)
        os.close(slave)
        self.screen = bytearray()
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        with contextlib.suppress(OSError):
            while chunk := os.read(self.master, 65536):
                self.screen.extend(chunk[-200000:])

    def stop(self) -> int | None:
        with contextlib.suppress(OSError):
            os.write(self.master, b"q")  # the app's own quit key
        for sig, wait_s in ((None, 3.0), (signal.SIGINT, 3.0), (signal.SIGTERM, 2.0), (signal.SIGKILL, 2.0)):
            if sig is not None and self.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(self.popen.pid, sig)
            try:
                self.popen.wait(wait_s)
                break
            except subprocess.TimeoutExpired:
                continue
        with contextlib.suppress(OSError):
            os.close(self.master)
        return self.popen.poll()


def diag_monitor() -> str:
    found = shutil.which("diag-monitor", path=str(Path(sys.executable).parent))
    if found is None:
        pytest.fail("diag-monitor not installed: pip install -r requirements.lock (ros2-diag-monitor)")
    return found


def logged_levels(log: Path) -> dict[str, str]:
    """The last level diag-monitor logged for each item (its JSONL: first sight and each change)."""
    levels: dict[str, str] = {}
    if log.exists():
        for line in log.read_text().splitlines():
            if line.strip():
                record = json.loads(line)
                levels[record["name"]] = record["new"]
    return levels


def run_monitor(log: Path, expected: set[str], *extra: str,
                max_s: float = 15.0) -> tuple[dict[str, str], bytes]:
    """Run diag-monitor with --log-file until it has logged every expected item and one more
    second has passed (or max_s); the last logged level of every item, and its screen output."""
    env = {**os.environ, "TERM": "xterm-256color", "COLUMNS": "160", "LINES": "48"}
    monitor = PtyProcess([diag_monitor(), "--log-file", str(log), *extra], timeout_s=max_s + 20, env=env)
    try:
        assert wait_for(lambda: expected <= set(logged_levels(log)) or monitor.popen.poll() is not None,
                        max_s, interval_s=0.2)
        time.sleep(1.0)
        assert monitor.popen.poll() is None, f"diag-monitor exited early: {bytes(monitor.screen)[-2000:]!r}"
    finally:
        monitor.stop()
    return logged_levels(log), bytes(monitor.screen)


@pytest.fixture(scope="module")
def machine(tmp_path_factory):
    logs = tmp_path_factory.mktemp("diagnostics")
    procs = start_machine(logs)
    procs["aggregator"] = ManagedProcess(
        python_module("pkm_controller.nodes.aggregator_node",
                      "--ros-args", "-r", "__node:=pkm_diagnostic_aggregator"),
        timeout_s=240, log_path=logs / "aggregator.log")
    client = MachineClient("diagnostics_test_client", streams=("state",), aggregated=True)
    try:
        up = client.wait_for(lambda: set(client.aggregated) >= AGG_ITEMS
                             and set(client.diagnostics) >= NODE_ITEMS
                             and all(conversions.diagnostic_level(client.aggregated[n].level) < 3
                                     for n in AGG_ITEMS), 30.0)
        items = sorted((n, LEVELS[conversions.diagnostic_level(s.level)], s.message)
                       for n, s in client.aggregated.items())
        assert up, f"not every item up: {items} | " + " | ".join(p.output()[-300:] for p in procs.values())
        yield procs, client
    finally:
        client.close()
        stop_machine(procs)


class LevelWatch:
    """Every level each item had in this client's view while it runs (the monitor's last level
    must be one of them: the two subscribers may see an update at different moments)."""

    def __init__(self, client: MachineClient, attribute: str) -> None:
        self.seen: dict[str, set[str]] = {}
        self._client, self._attribute = client, attribute
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._client._lock:
                now = dict(getattr(self._client, self._attribute))
            for name, status in now.items():
                self.seen.setdefault(name, set()).add(LEVELS[conversions.diagnostic_level(status.level)])
            time.sleep(0.05)

    def stop(self) -> dict[str, set[str]]:
        self._stop.set()
        self._thread.join(2.0)
        return self.seen


def test_diag_monitor_with_its_defaults_shows_every_aggregated_item_with_its_level(machine, tmp_path):
    _, client = machine
    watch = LevelWatch(client, "aggregated")
    levels, screen = run_monitor(tmp_path / "agg.jsonl", AGG_ITEMS)
    seen = watch.stop()
    missing = AGG_ITEMS - set(levels)
    assert not missing, f"diag-monitor (default topic /diagnostics_agg) lacks {sorted(missing)}: {levels}"
    for name in AGG_ITEMS:
        assert levels[name] in seen[name], (name, levels[name], seen[name])
    # Every status matched an analyzer and every analyzer loaded. (The other levels depend on
    # the host's load: a 500 Hz loop starved of CPU is a real WARN, see the README.)
    assert levels["/PKM/Diagnostics/aggregation"] == "OK", levels
    assert b"PKM" in screen  # it drew the tree's names on its terminal


def test_diag_monitor_on_diagnostics_shows_every_node_item_with_its_level(machine, tmp_path):
    _, client = machine
    watch = LevelWatch(client, "diagnostics")
    levels, _ = run_monitor(tmp_path / "diag.jsonl", NODE_ITEMS, "--topic", "/diagnostics")
    seen = watch.stop()
    missing = NODE_ITEMS - set(levels)
    assert not missing, f"diag-monitor --topic /diagnostics lacks {sorted(missing)}: {levels}"
    for name in NODE_ITEMS:
        assert levels[name] in seen[name], (name, levels[name], seen[name])
    # The nodes' frequency checks carry diagnostic_updater's keys.
    loop = client.diagnostic("pkm_controller: control loop")
    assert {"Events in window", "Actual frequency (Hz)", "Minimum acceptable frequency (Hz)"} <= {
        kv.key for kv in loop.values}


def test_a_silent_node_goes_stale_in_the_aggregated_tree(machine):
    procs, client = machine

    def level(name: str) -> int:
        with client._lock:
            status = client.aggregated.get(name)
        return -1 if status is None else conversions.diagnostic_level(status.level)

    procs["watchdog"].stop()
    t0 = time.monotonic()
    # timeout 5 s in config/aggregator.yaml, published at 1 Hz.
    assert wait_for(lambda: level("/PKM/Watchdog/inputs") == 3 and level("/PKM/Watchdog") == 3, 9.0)
    assert time.monotonic() - t0 > 2.0  # not at once (its last update was at most ~1 s before t0)
    with client._lock:
        inputs = client.aggregated["/PKM/Watchdog/inputs"]
    # "no update for 5.4 s (timeout 5 s): is node 'pkm_watchdog' running? last message: ..."
    match = re.search(r"no update for ([0-9.]+) s \(timeout 5 s\)", inputs.message)
    # Stale once the age exceeds the timeout; the message rounds the age to 0.1 s (5.04 -> "5.0").
    assert match and float(match.group(1)) >= 5.0, inputs.message
    assert "pkm_watchdog" in inputs.message
    assert level("/PKM") == 2  # a stale group counts as an error while others are fresh
    assert level("/PKM/Plant/axes") < 3


def test_a_new_subscriber_gets_a_nodes_statuses_without_waiting_for_its_period(tmp_path):
    """A fresh client hears the controller's diagnostics when it matches, not at the next
    period: with a 60 s period the only status a late client could get is the one made for it."""
    procs = start_machine(tmp_path, nodes=("controller",),
                          params={"controller": ["diagnostic_updater.period:=60.0"]})
    first = MachineClient("test_diag_first", streams=())
    try:
        assert first.wait_for(lambda: first.diagnostic("pkm_controller: command") is not None, 60.0), \
            procs["controller"].output()[-400:]
        time.sleep(2.0)  # long after the node's start and its "Node starting up"
        created_ns = time.time_ns()
        late = MachineClient("test_diag_late", streams=())
        try:
            assert late.wait_for(lambda: late.diagnostic("pkm_controller: command") is not None, 20.0)
            status, stamp = late.diagnostic_with_stamp("pkm_controller: command")
            assert conversions.time_to_ns(stamp) > created_ns  # made after the late client came
            assert status.message != "Node starting up"
        finally:
            late.close()
    finally:
        first.close()
        stop_machine(procs)

