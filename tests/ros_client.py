"""Test-side helpers for the ROS integration tests: start the machine's nodes as separate
processes (real DDS, isolated domain from conftest) and talk to them with MachineClient.

Reusable by other test modules (e.g. the recorder's): `start_machine(...)` returns the processes,
`MachineClient` (pkm_controller.machine_client) sends setpoints and follows the state.
"""

from __future__ import annotations

import atexit
import contextlib
import math
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path

from conftest import REPO_ROOT, ManagedProcess, python_module
from pkm_controller.machine_client import MachineClient, MoveResult  # noqa: F401 - re-exported

CONFIG = REPO_ROOT / "src" / "pkm_controller" / "config"
NODE_NAMES = {"controller": "pkm_controller", "watchdog": "pkm_watchdog", "plant": "pkm_plant"}
LOOP_DIAGNOSTICS = {"controller": "pkm_controller: control loop", "plant": "pkm_plant: servo loop",
                    "watchdog": "pkm_watchdog: inputs"}
"""The diagnostic status of each machine loop, with its period counters."""


def node_argv(node: str, params: Sequence[str] = ()) -> list[str]:
    """argv of one machine node with its YAML file and `name:=value` overrides."""
    args = ["--ros-args", "-r", f"__node:={NODE_NAMES[node]}", "--params-file", str(CONFIG / f"{node}.yaml")]
    for p in params:
        args += ["-p", p]
    return python_module(f"pkm_controller.nodes.{node}_node", *args)


STALL_TOLERANT_SAFETY = {"command_timeout_s": 1.5, "feedback_timeout_s": 2.5, "watchdog_timeout_s": 2.5,
                         "watchdog_stale_timeout_s": 2.5, "plant_command_timeout_s": 0.5}
"""The protective timeouts of the machine these tests start (the default's x2.5-5; the
following-error limits stay the default's, which the fault tests are built on): the tests assert
behaviour, not timing (ground rule 3), and on the shared 2-core host a node can be descheduled
for more than the default 0.5 s (a test run measured 70-90 % of both cores taken by the host,
steal time, for a minute: ordinary moves then halted as "watchdog silent"; with 1.5 s, a CI run
saw "joint_states stale: no feedback for 2.263 s"). command_timeout_s stays 1.5 s: it is also
the age of a stamp refused as stale, which tests send 2 s old. The tests of a timeout itself
wait for it; the default limits are the benchmarks' (bench_ros.py)."""


def stall_tolerant_machine():
    """The default machine (load_machine(None)) with STALL_TOLERANT_SAFETY."""
    from dataclasses import replace

    from pkm_controller.machine import load_machine

    default = load_machine(None)
    return replace(default, safety=replace(default.safety, **STALL_TOLERANT_SAFETY))


def write_machine_file(log_dir: Path) -> Path:
    """The stall-tolerant machine's file in log_dir."""
    from pkm_controller.machine import dump_machine

    path = log_dir / "test_machine.yaml"
    path.write_text(dump_machine(stall_tolerant_machine()))
    return path


def stall_tolerant_up_args() -> list[str]:
    """`./pkm up` arguments for the tests of the launcher that are not about its limits: the
    stall-tolerant machine file (written once per test process) and a 10 s silence bound instead
    of 3 s (a starved host left a node's 1 Hz diagnostics silent for 3.5 s)."""
    global _TOLERANT_FILE
    if _TOLERANT_FILE is None:
        folder = Path(tempfile.mkdtemp(prefix="pkm-test-machine-"))
        atexit.register(shutil.rmtree, folder, True)
        _TOLERANT_FILE = write_machine_file(folder)
    return ["--machine", str(_TOLERANT_FILE), "--silence-timeout", "10"]


_TOLERANT_FILE: Path | None = None


def start_machine(log_dir: Path, nodes: Sequence[str] = ("plant", "controller", "watchdog"),
                  params: dict[str, Sequence[str]] | None = None,
                  timeout_s: float = 240) -> dict[str, ManagedProcess]:
    """Start each node in its own process (stopped by the caller with stop_machine), every one
    with the stall-tolerant machine file unless its params name a machine_file."""
    params = params or {}
    machine_file = f"machine_file:={write_machine_file(log_dir)}"
    argv = {node: [*params.get(node, ())] for node in nodes}
    for node_params in argv.values():
        if not any(p.startswith("machine_file:=") for p in node_params):
            node_params.insert(0, machine_file)
    return {node: ManagedProcess(node_argv(node, argv[node]), timeout_s=timeout_s,
                                 log_path=log_dir / f"{node}.log") for node in nodes}


def stop_machine(procs: dict[str, ManagedProcess]) -> None:
    for proc in procs.values():
        proc.stop()


@contextlib.contextmanager
def machine_and_client(log_dir: Path, client_name: str, *, streams: Sequence[str] = MachineClient.ALL_STREAMS,
                       params: dict[str, Sequence[str]] | None = None, services: Sequence[str] = (),
                       ready_timeout_s: float = 30.0
                       ) -> Iterator[tuple[dict[str, ManagedProcess], MachineClient]]:
    """The machine's nodes in their own processes and a client that has seen them (its services
    discovered once while the machine starts); both stopped at the end, whatever happens."""
    procs = start_machine(log_dir, params=params)
    client = MachineClient(client_name, streams=streams)
    for service in services:
        client.prepare_service(service)
    try:
        assert client.wait_ready(ready_timeout_s), "machine did not come up: " + " | ".join(
            p.output()[-400:] for p in procs.values())
        yield procs, client
    finally:
        client.close()
        stop_machine(procs)


def joints_now(client: MachineClient) -> tuple[float, float, float]:
    js = client.get("joints")
    return (float(js.position[0]), float(js.position[1]), float(js.position[2]))


def max_joint_motion(client: MachineClient, since_ns: int) -> float:
    """Largest change (m) of any measured joint over the /joint_states samples stamped at or after
    since_ns (ns, ROS time): header stamps, not receipt times, so a backlog does not count."""
    from pkm_controller.conversions import time_to_ns

    samples = [m for m in client.since("joints", 0.0)
               if time_to_ns(m.header.stamp) >= since_ns and all(math.isfinite(v) for v in m.position)]
    if len(samples) < 2:
        return 0.0
    first = samples[0].position
    return max(abs(m.position[i] - first[i]) for m in samples for i in range(3))


def now_ns(client: MachineClient) -> int:
    return int(client.node.get_clock().now().nanoseconds)


def wait_settled(client: MachineClient, timeout_s: float = 10.0) -> bool:
    """Wait until the newest joint state shows every axis at rest (|v| < 1e-6 m/s)."""
    return client.wait_for(lambda: client.get("joints") is not None
                           and max(abs(v) for v in client.get("joints").velocity) < 1e-6, timeout_s)
