"""Shared test fixtures.

Isolation (ground rule 6): each test run uses its own ROS_DOMAIN_ID and localhost-only discovery,
set here in os.environ before any test imports rclpy, so that every process a test starts
inherits them. Every process is started under `timeout` and stopped by its PID (process group).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]


def _pick_domain_id() -> int:
    # 0..101 are valid on Linux for any participant count; spread runs by PID so that two test
    # runs on one machine do not share a domain. PKM_TEST_DOMAIN_ID overrides.
    forced = os.environ.get("PKM_TEST_DOMAIN_ID")
    if forced:
        return int(forced)
    return 1 + (os.getpid() % 100)


os.environ["ROS_DOMAIN_ID"] = str(_pick_domain_id())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_LOCALHOST_ONLY", None)


_PROCESS_MARK = "PKM_TEST_PROCESS"
_process_numbers = itertools.count(1)


def _processes_marked(mark: str) -> list[int]:
    """PIDs of the live processes whose environment holds `mark` (NAME=value); zombies, whose
    environment is gone, are not listed."""
    needle = b"\0" + mark.encode() + b"\0"
    found = []
    for entry in os.scandir("/proc"):
        if not entry.name.isdigit():
            continue
        try:
            with open(f"/proc/{entry.name}/environ", "rb") as environ:
                if needle in b"\0" + environ.read() + b"\0":
                    found.append(int(entry.name))
        except OSError:  # gone meanwhile, or not ours to read
            continue
    return found


class ManagedProcess:
    """A child process under a hard timeout, stopped by PID (its whole process group)."""

    def __init__(self, argv: Sequence[str], *, timeout_s: float, log_path: Path,
                 env: dict[str, str] | None = None, cwd: Path = REPO_ROOT) -> None:
        self.argv = list(argv)
        self.log_path = log_path
        self._log = open(log_path, "wb")  # noqa: SIM115 - closed in stop()
        # `timeout` bounds the process even if this test process dies without cleaning up. Its
        # --kill-after also runs when timeout itself is signalled (stop() signals the group), so
        # it must leave room for a graceful shutdown of a launcher and its bag (several seconds
        # on a loaded 2-core machine).
        full = ["timeout", "--signal=INT", "--kill-after=20", str(int(timeout_s)), *self.argv]
        # Every process it starts inherits this mark, also those in sessions of their own (the
        # launcher's nodes), which a signal to this group does not reach and which outlive a
        # launcher killed at the end of stop(): stop() finds them by it.
        mark_value = f"{os.getpid()}-{next(_process_numbers)}"
        self._mark = f"{_PROCESS_MARK}={mark_value}"
        child_env = {**(env if env is not None else os.environ), _PROCESS_MARK: mark_value}
        self.popen = subprocess.Popen(
            full, stdout=self._log, stderr=subprocess.STDOUT, cwd=cwd, env=child_env,
            start_new_session=True,
        )
        self.pid = self.popen.pid

    def running(self) -> bool:
        return self.popen.poll() is None

    def send_signal(self, sig: int) -> None:
        """Signal the whole process group (timeout and its child)."""
        if self.running():
            os.killpg(self.pid, sig)

    def stop(self, grace_s: float = 8.0) -> int | None:
        """SIGINT, then SIGTERM, then SIGKILL, by PID; returns the exit code."""
        for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if not self.running():
                break
            try:
                os.killpg(self.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(wait_s)
            except subprocess.TimeoutExpired:
                continue
        self._stop_descendants()
        self._log.close()
        return self.popen.poll()

    def _stop_descendants(self, grace_s: float = 10.0) -> None:
        """Wait for every process still carrying this process's mark to end (a launcher's nodes
        shut down after it), then SIGKILL what is left by PID: no node of one test runs on into
        the next one's machine."""
        deadline = time.monotonic() + grace_s
        while (left := _processes_marked(self._mark)) and time.monotonic() < deadline:
            time.sleep(0.1)
        for pid in left:
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors="replace")


FAST_DISCOVERY = ["--discovery-wait", "0.5"]
"""`./pkm up` arguments of the tests: each run has a DDS domain of its own, so there is no other
machine to find, and 0.5 s instead of the default 3.5 s look at the graph keeps ~20 starts from
costing a minute. The tests of that look (test_ros_supervision.py) give their own, longer one."""


@pytest.fixture
def spawn(tmp_path: Path) -> Iterator:
    """Start processes that are always stopped at teardown: spawn(argv, timeout_s=60)."""
    started: list[ManagedProcess] = []

    def _spawn(argv: Sequence[str], *, timeout_s: float = 120, name: str | None = None,
               env: dict[str, str] | None = None) -> ManagedProcess:
        label = name or Path(argv[0]).name
        proc = ManagedProcess(argv, timeout_s=timeout_s,
                              log_path=tmp_path / f"{label}-{len(started)}.log", env=env)
        started.append(proc)
        return proc

    yield _spawn
    for proc in reversed(started):
        proc.stop()


def python_module(module: str, *args: str) -> list[str]:
    """argv that runs `python -m module args` with this interpreter."""
    return [sys.executable, "-m", module, *args]


def wait_for(predicate, timeout_s: float, interval_s: float = 0.05) -> bool:
    """Poll predicate until it is true or timeout_s passes; returns its last value."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return bool(predicate())


def pytest_sessionfinish(session, exitstatus) -> None:
    """The tests kill nodes with SIGKILL on purpose (supervision, crashed recorder): remove the
    Fast DDS shared-memory files such processes leave, as `./pkm up` does (fastdds_shm: only
    files whose lock nobody holds), so that runs on one host do not fill its RAM with them."""
    from pkm_controller import fastdds_shm

    fastdds_shm.remove_zombies(fastdds_shm.find_zombies())
