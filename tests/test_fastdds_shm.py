"""fastdds_shm on a directory of made-up Fast DDS files: which are a dead process's, and their
removal (pure logic; tests/test_ros_shm.py does it to a real process killed with SIGKILL)."""

from __future__ import annotations

import fcntl
import os
import time
from pathlib import Path

import pytest

from pkm_controller import fastdds_shm

OLD_S = 3600.0


def _make(directory: Path, name: str, size: int = 0, age_s: float = OLD_S) -> Path:
    path = directory / name
    path.write_bytes(b"\0" * size)
    stamp = time.time() - age_s
    os.utime(path, (stamp, stamp))
    return path


@pytest.fixture
def held_locks():
    """Hold an flock on files, as a live Fast DDS owner does (another open file description:
    flock conflicts with it, also from this process)."""
    fds: list[int] = []

    def hold(path: Path, shared: bool = False) -> None:
        fd = os.open(path, os.O_RDONLY)
        fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        fds.append(fd)

    yield hold
    for fd in fds:
        os.close(fd)


def test_dead_segments_and_ports_are_found_and_live_young_and_unlocked_ones_kept(tmp_path, held_locks):
    dead_segment = [_make(tmp_path, "fastrtps_0123456789abcdef", 1000),
                    _make(tmp_path, "fastrtps_0123456789abcdef_el")]
    live_segment = [_make(tmp_path, "fastrtps_fedcba9876543210", 1000),
                    _make(tmp_path, "fastrtps_fedcba9876543210_el")]
    held_locks(live_segment[1])
    young = [_make(tmp_path, "fastdds_00000000000000aa", 10, age_s=1.0),
             _make(tmp_path, "fastdds_00000000000000aa_el", age_s=1.0)]
    dead_port = [_make(tmp_path, "fastrtps_port7011", 200), _make(tmp_path, "fastrtps_port7011_el"),
                 _make(tmp_path, "sem.fastrtps_port7011_mutex", 32)]
    # A port whose reader is gone but a writer still holds its shared lock is in use.
    used_port = [_make(tmp_path, "fastrtps_port7013"), _make(tmp_path, "fastrtps_port7013_el"),
                 _make(tmp_path, "fastrtps_port7013_sl")]
    held_locks(used_port[2], shared=True)
    unlocked_port = [_make(tmp_path, "fastrtps_port7015"), _make(tmp_path, "sem.fastrtps_port7015_mutex")]
    other = [_make(tmp_path, "lttng-ust-wait-6"), _make(tmp_path, "fastrtps_notasegment_el")]

    zombies = fastdds_shm.find_zombies(tmp_path)

    assert [(z.kind, set(z.files)) for z in zombies] == [
        ("segment", set(dead_segment)), ("port", set(dead_port))]
    assert [z.size_bytes for z in zombies] == [1000, 232]
    assert "1 segment(s) and 1 port(s)" in fastdds_shm.summary(zombies)
    assert fastdds_shm.remove_zombies(zombies) == (5, 1232)
    for path in dead_segment + dead_port:
        assert not path.exists()
    for path in live_segment + young + used_port + unlocked_port + other:
        assert path.exists()
    assert fastdds_shm.find_zombies(tmp_path) == []


def test_a_lock_older_than_the_bound_counts_and_a_file_gone_meanwhile_is_skipped(tmp_path):
    _make(tmp_path, "fastrtps_00000000000000bb", 10, age_s=20.0)
    lock = _make(tmp_path, "fastrtps_00000000000000bb_el", age_s=20.0)
    now = time.time()
    assert fastdds_shm.find_zombies(tmp_path, now_s=now, min_age_s=30.0) == []
    zombies = fastdds_shm.find_zombies(tmp_path, now_s=now, min_age_s=10.0)
    assert [z.lock for z in zombies] == [lock]
    (tmp_path / "fastrtps_00000000000000bb").unlink()  # its owner's files went meanwhile
    assert fastdds_shm.remove_zombies(zombies) == (1, 0)
    assert list(tmp_path.iterdir()) == []


def test_a_missing_directory_has_no_zombies(tmp_path):
    assert fastdds_shm.find_zombies(tmp_path / "absent") == []
