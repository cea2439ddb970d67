"""`./pkm shm clean` and `./pkm up` against real Fast DDS processes: what a process killed with
SIGKILL leaves in /dev/shm is removed, the files of live processes are not, and they go on
talking."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO_ROOT, wait_for
from pkm_controller import fastdds_shm

pytestmark = [pytest.mark.ros]

TOPIC = "/pkm_shm_test"
_TALKER = r"""
import sys, time, rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node(sys.argv[1])
pub = node.create_publisher(String, "TOPIC", 10)
while True:
    pub.publish(String(data=sys.argv[1]))
    time.sleep(0.02)
""".replace("TOPIC", TOPIC)


def _python_child(timeout_pid: int) -> int:
    """The PID of the process that timeout(1) runs."""
    children = Path(f"/proc/{timeout_pid}/task/{timeout_pid}/children")
    assert wait_for(lambda: bool(children.read_text().split()), 10.0)
    return int(children.read_text().split()[0])


def _shm_locks_of(pid: int) -> set[Path]:
    """The Fast DDS lock files in /dev/shm that process pid has open (its segment's and ports')."""
    found = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith(str(fastdds_shm.SHM_DIRECTORY)) and target.endswith(("_el", "_sl")):
            found.add(Path(target))
    return found


@pytest.fixture
def listener():
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("pkm_shm_test_listener", context=context)
    heard: dict[str, int] = {}
    def on_message(msg: String) -> None:
        heard[msg.data] = heard.get(msg.data, 0) + 1

    node.create_subscription(String, TOPIC, on_message, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)

    def spin_until(predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if predicate():
                return True
        return False

    yield heard, spin_until
    executor.shutdown()
    node.destroy_node()
    context.try_shutdown()


def test_a_sigkilled_process_s_files_are_removed_and_live_ones_go_on(spawn, listener):
    heard, spin_until = listener
    talkers = {name: spawn([sys.executable, "-c", _TALKER, name], name=name, timeout_s=120)
               for name in ("pkm_shm_killed", "pkm_shm_alive")}
    assert spin_until(lambda: min(heard.get(name, 0) for name in talkers) > 5, 30.0), heard
    killed, alive = (_python_child(talkers[name].popen.pid) for name in ("pkm_shm_killed", "pkm_shm_alive"))
    killed_locks, alive_locks = _shm_locks_of(killed), _shm_locks_of(alive)
    assert any(fastdds_shm.SEGMENT_LOCK.match(p.name) for p in killed_locks), killed_locks
    os.kill(killed, signal.SIGKILL)
    assert wait_for(lambda: not Path(f"/proc/{killed}/fd").exists(), 10.0)
    # Fast DDS may remove some of a dead peer's files itself; what is left is the dead process's.
    left = {lock for lock in killed_locks if lock.exists()}
    assert any(fastdds_shm.SEGMENT_LOCK.match(p.name) for p in left), (killed_locks, left)
    # Aged as if the process had died MIN_AGE_S ago: `shm clean` then takes them as it would.
    past = time.time() - 2 * fastdds_shm.MIN_AGE_S
    for lock in left:
        os.utime(lock, (past, past))
    done = subprocess.run([str(REPO_ROOT / "pkm"), "shm", "clean"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    assert "removed" in done.stdout, done.stdout
    for lock in left:
        assert not lock.exists(), (lock, done.stdout)
        assert not lock.with_name(lock.name[:-3]).exists(), lock
    for lock in alive_locks:
        assert lock.exists(), lock
    # The live talker and a new one still reach the listener.
    before = heard["pkm_shm_alive"]
    spawn([sys.executable, "-c", _TALKER, "pkm_shm_new"], name="pkm_shm_new", timeout_s=120)
    assert spin_until(lambda: heard["pkm_shm_alive"] > before + 5 and heard.get("pkm_shm_new", 0) > 5,
                      30.0), heard
