"""Zombie Fast DDS shared-memory files: found and removed (the standard library only).

Fast DDS (rmw_fastrtps, Jazzy's default middleware) gives every participant a shared-memory
segment in /dev/shm, a file named `fastrtps_<16 hex digits>` (`fastdds_` from Fast DDS 3), and
each port it listens on a `..._port<number>` file with a mutex `sem...._port<number>_mutex`.
The owner holds an flock on a lock file beside each, `<name>_el` (exclusive) or `<name>_sl`
(shared), for as long as it lives, and removes its files when it ends cleanly. A process killed
with SIGKILL (a test of a crashed node, a benchmark stopped hard, `kill -9` by a user) leaves
them: the segment names are random, so they pile up, about 0.5 MB each, in RAM (tmpfs). Measured
here: 1 151 such files after two days of tests (217 segments, 356 port files), 20 MB after one
test run. eProsima's own `fastdds shm clean` removes them; it comes with a full ROS install and
not with the PyPI wheels this project runs on, so `./pkm shm clean` does the same, by the same
rule: a file whose lock nobody holds belongs to no live process.

Also kept: any lock younger than MIN_AGE_S (its owner may be between creating the lock file and
taking the lock), and port files without a lock file (Fast DDS reuses them by port number; they
do not pile up).
"""

from __future__ import annotations

import fcntl
import os
import re
import time
from dataclasses import dataclass
from pathlib import Path

SHM_DIRECTORY = Path("/dev/shm")
"""Where Fast DDS keeps its shared-memory files on Linux (boost.interprocess's directory)."""

MIN_AGE_S = 10.0
"""A lock file younger than this (s, by its modification time) is never taken for a zombie's."""

SEGMENT_LOCK = re.compile(r"^(fastrtps|fastdds)_[0-9a-f]{16}_(el|sl)$")
"""The name of a segment's lock file (Fast DDS 2: fastrtps_, 3: fastdds_)."""
PORT_LOCK = re.compile(r"^(fastrtps|fastdds)_port\d{1,5}_(el|sl)$")
"""The name of a port's lock file."""


@dataclass(frozen=True)
class Zombie:
    """The files of one segment or port whose owner is gone: kind "segment" or "port", its lock
    file, and every file that goes with it (those that exist), with their total size in bytes."""

    kind: str
    lock: Path
    files: tuple[Path, ...]
    size_bytes: int


def _lock_is_free(path: Path) -> bool:
    """Whether nobody holds an flock on path (True when there is no such file; False when it
    cannot be opened)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        return True
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    finally:
        os.close(fd)


def _existing_files(directory: Path, names: list[str]) -> tuple[tuple[Path, ...], int]:
    """Those of names that exist in directory, and their total size in bytes."""
    files, size = [], 0
    for name in names:
        try:
            size += (directory / name).stat().st_size
        except OSError:
            continue
        files.append(directory / name)
    return tuple(files), size


def find_zombies(directory: Path = SHM_DIRECTORY, now_s: float | None = None,
                 min_age_s: float = MIN_AGE_S) -> list[Zombie]:
    """The zombie segments and ports in directory, by lock file name: lock files (of a segment
    or a port) older than min_age_s (s; against now_s, wall time, default now) whose lock is
    free. A segment or port with two lock files is listed once."""
    now_s = time.time() if now_s is None else now_s
    try:
        entries = sorted(os.scandir(directory), key=lambda entry: entry.name)
    except OSError:
        return []
    found: dict[str, Zombie] = {}
    for entry in entries:
        kind = ("segment" if SEGMENT_LOCK.match(entry.name)
                else "port" if PORT_LOCK.match(entry.name) else "")
        base = entry.name[:-3]
        if not kind or base in found:
            continue
        try:
            if now_s - entry.stat().st_mtime < min_age_s:
                continue
        except OSError:
            continue
        locks = [f"{base}_el", f"{base}_sl"]
        # Every lock file of the base must be free: a port's reader holds _el, its writers _sl.
        if not all(_lock_is_free(directory / name) for name in locks):
            continue
        mutex = [f"sem.{base}_mutex"] if kind == "port" else []
        files, size = _existing_files(directory, [base, *locks, *mutex])
        found[base] = Zombie(kind, Path(entry.path), files, size)
    return list(found.values())  # in the order of the sorted entries: by lock file name


def remove_zombies(zombies: list[Zombie]) -> tuple[int, int]:
    """Remove the zombies' files, the data files first and the lock last (a Fast DDS process
    starting meanwhile finds either the whole set or none of it). Returns (files removed, bytes
    freed); a file already gone is skipped."""
    removed = freed = 0
    for zombie in zombies:
        ordered = sorted(zombie.files, key=lambda path: path.name.endswith(("_el", "_sl")))
        for path in ordered:
            try:
                size = path.stat().st_size
                path.unlink()
            except OSError:
                continue
            removed += 1
            freed += size
    return removed, freed


def summary(zombies: list[Zombie]) -> str:
    """The zombies in words: how many segments and ports, how many files, how many MB."""
    segments = sum(1 for zombie in zombies if zombie.kind == "segment")
    ports = len(zombies) - segments
    files = sum(len(zombie.files) for zombie in zombies)
    size_mb = sum(zombie.size_bytes for zombie in zombies) / 1e6
    return f"{segments} segment(s) and {ports} port(s) of dead processes ({files} files, {size_mb:.1f} MB)"
