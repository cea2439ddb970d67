"""`./pkm up`: start the machine's nodes, wait until each is up, stop them all cleanly.

Each node runs in its own process by default (`python -m pkm_controller.nodes.<x>_node --ros-args
-r __node:=<name> --params-file config/<x>.yaml -p machine_file:=...`), so that a subset
(`--only plant`) can run on another host of the same DDS domain: nothing here assumes shared
memory or one process. `single_process` runs controller, watchdog and plant in one process with
one executor (the recorder keeps its own process, so that it can finalise its bag last).

The diagnostic aggregator (pkm_diagnostic_aggregator: /diagnostics -> /diagnostics_agg) is a
process of its own too; it reads config/aggregator.yaml itself (diagnostic_aggregator's format,
keyed `analyzers:`), so that file is not passed as its --params-file.

Readiness: a node is up when its first /diagnostics status ("<node>: ...") is seen (every pkm
node publishes diagnostics within ~1 s of construction); the recorder is up when it prints
`recording to <path>`. Stopping: controller first (the plant then brings the axes to a controlled
stop), then the other machine nodes and the aggregator, recorder last; each child by its PID
with SIGINT, then SIGTERM, then SIGKILL after timeouts; before SIGKILL a child is asked for the
stacks of its threads (STACK_DUMP_SIGNAL), so that the log shows where it was stuck. Children also
get SIGTERM from the kernel if the launcher itself dies (PR_SET_PDEATHSIG).

One machine per domain (issue 9): before starting anything, `refuse_if_up()` watches the graph
(machine_probe) and refuses when a node of a selected role (controller, watchdog, plant,
aggregator) is already up, so `--only` subsets on several hosts still make one machine.
Supervision: after start-up each node's diagnostics are its heartbeat; `silent_nodes()` names the
nodes not heard for silence_timeout_s (parameters.LAUNCHER), which `./pkm up` reports and then
stops the machine, the silent processes by SIGKILL (a frozen process cannot act on SIGINT).
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from pkm_controller import dds_transport, errors, live_view, topics
from pkm_controller.machine_probe import ROLE_NODES, MachineProbe
from pkm_controller.nodes import STACK_DUMP_SIGNAL

PACKAGE_DIR = Path(__file__).resolve().parent


def _config_dir() -> Path:
    """config/ of the source tree, else share/pkm_controller/config of an install (as
    machine.default_machine_file looks for machine.yaml)."""
    source = PACKAGE_DIR.parent / "config"
    if source.is_dir():
        return source
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        installed = Path(prefix) / "share" / "pkm_controller" / "config"
        if prefix and installed.is_dir():
            return installed
    return source


CONFIG_DIR = _config_dir()

NODES = ("controller", "watchdog", "plant", "aggregator", "scene", "recorder")
NODE_NAMES = {"controller": topics.CONTROLLER_NODE, "watchdog": topics.WATCHDOG_NODE,
              "plant": topics.PLANT_NODE, "aggregator": topics.AGGREGATOR_NODE,
              "scene": topics.SCENE_NODE, "recorder": topics.RECORDER_NODE}
NODE_MODULES = {name: f"pkm_controller.nodes.{name}_node" for name in NODES}
NODE_EXECUTABLES = {name: name for name in NODES}
"""The console script of each node (setup.py; `ros2 run pkm_controller <executable>`), which
launch/pkm.launch.py starts where `./pkm up` runs `python -m <module>`."""
STACK_DUMP_WAIT_S = 0.5
"""How long (s) the launcher waits for a child's stack dump to reach its log before SIGKILL."""
# Stop order: commands first (the plant stops the axes on its own), the recorder last.
STOP_ORDER = ("controller", "watchdog", "plant", "machine", "aggregator", "scene", "viewer", "recorder")


@dataclass
class LaunchOptions:
    """What to start. params: extra `name:=value` overrides per node (tests use them)."""

    machine_file: str = ""
    only: Sequence[str] = ()
    single_process: bool = False
    record: bool = True
    run_name: str = "run"
    bag_path: str = ""
    params: dict[str, list[str]] = field(default_factory=dict)
    quiet: bool = False
    rate_hz: float | None = None
    """Control rate of the whole machine (Hz); None = the nodes' parameter files (500 Hz)."""
    realtime_priority: int | None = None
    """SCHED_FIFO priority of the machine nodes' loop threads (0 = off); None = the nodes' default."""
    foxglove: bool = False
    """Also start the live view (nodes/foxglove_node.py, a process of its own, normal scheduling)."""
    foxglove_host: str = live_view.DEFAULT_HOST
    foxglove_port: int = live_view.DEFAULT_PORT
    discovery_wait_s: float | None = None
    """How long the graph is watched for a machine already up (s); None = parameters.LAUNCHER."""
    silence_timeout_s: float | None = None
    """A node without diagnostics this long is silent (s); None = parameters.LAUNCHER."""
    udp_only: bool = False
    """The machine's processes on UDP only, without Fast DDS shared memory (dds_transport)."""

    def selected(self) -> list[str]:
        chosen = list(self.only) if self.only else list(NODES)
        for name in chosen:
            if name not in NODES:
                raise errors.InputError(f"unknown node '{name}': choose from {', '.join(NODES)}")
        if not self.record and not self.only:
            chosen.remove("recorder")
        return chosen


def _die_with_parent() -> None:
    # Linux prctl(PR_SET_PDEATHSIG, SIGTERM): no orphan survives a killed launcher.
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)


@dataclass
class Child:
    name: str
    argv: list[str]
    popen: subprocess.Popen[bytes]
    nodes: tuple[str, ...]
    lines: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def running(self) -> bool:
        return self.popen.poll() is None


def ros_args(node: str, options: LaunchOptions) -> list[str]:
    """--ros-args of one node: its name, its YAML file and the overrides."""
    args = ["--ros-args", "-r", f"__node:={NODE_NAMES[node]}"]
    params_file = CONFIG_DIR / f"{node}.yaml"
    if params_file.exists() and node != "aggregator":  # the aggregator reads its YAML itself
        args += ["--params-file", str(params_file)]
    if node not in ("recorder", "aggregator") and options.machine_file:
        args += ["-p", f"machine_file:={Path(options.machine_file).resolve()}"]
    if node == "recorder":
        args += ["-p", f"run_name:={options.run_name}"]
        if options.bag_path:
            args += ["-p", f"output_path:={Path(options.bag_path).resolve()}"]
    args += [a for override in rate_overrides(node, options.rate_hz) for a in ("-p", override)]
    if options.realtime_priority is not None and node in ("controller", "watchdog", "plant"):
        args += ["-p", f"realtime_priority:={int(options.realtime_priority)}"]
    for override in options.params.get(node, []):
        args += ["-p", override]
    return args


@dataclass(frozen=True)
class NodePlan:
    """One node as `./pkm up` starts it, in the terms of a ROS 2 launch file."""

    role: str
    executable: str
    node_name: str
    params_files: tuple[str, ...]
    """File names in config/ (installed as share/pkm_controller/config)."""
    overrides: tuple[str, ...]
    """`name:=value` parameters after the files."""


def launch_plan(options: LaunchOptions) -> list[NodePlan]:
    """The nodes of `options` (one process each) as launch/pkm.launch.py starts them: the same
    executables, node names, parameter files and overrides as `./pkm up` (one table, ros_args)."""
    plan = []
    for node in options.selected():
        args = ros_args(node, options)
        files = tuple(Path(args[i + 1]).name for i, a in enumerate(args) if a == "--params-file")
        overrides = tuple(args[i + 1] for i, a in enumerate(args) if a == "-p")
        plan.append(NodePlan(node, NODE_EXECUTABLES[node], NODE_NAMES[node], files, overrides))
    return plan


def rate_overrides(node: str, rate_hz: float | None) -> list[str]:
    """The parameters that set one machine-wide rate (Hz) on a node: the controller's control
    rate, the watchdog's loop, the plant's loop (its model steps at least at 1 kHz)."""
    if rate_hz is None:
        return []
    if node == "controller":
        return [f"control_rate_hz:={float(rate_hz)}"]
    if node == "watchdog":
        return [f"loop_rate_hz:={float(rate_hz)}"]
    if node == "plant":
        return [f"publish_rate_hz:={float(rate_hz)}", f"plant_rate_hz:={max(1000.0, float(rate_hz))}"]
    return []


VIEWER_READY = "foxglove server on "
"""The line the live view prints once its server listens (then its address)."""


def viewer_argv(options: LaunchOptions) -> list[str]:
    """The command of the live view's process (its parameters: parameters.VIEWER)."""
    return [sys.executable, "-u", "-m", "pkm_controller.nodes.foxglove_node", "--ros-args",
            "-r", f"__node:={topics.VIEWER_NODE}", "-p", f"host:={options.foxglove_host}",
            "-p", f"port:={int(options.foxglove_port)}"]


class Launcher:
    """Starts, watches and stops the machine's processes. Use as a context manager."""

    def __init__(self, options: LaunchOptions) -> None:
        self.options = options
        self.children: list[Child] = []
        self.bag_path: str | None = None
        self.viewer_address: str | None = None
        self.probe: MachineProbe | None = None
        self.transport = dds_transport.machine_transport(os.environ, CONFIG_DIR, options.udp_only)
        """The DDS transport of every process it starts (their environment over ours)."""

    # --- the graph ---------------------------------------------------------------------------

    def open_probe(self) -> MachineProbe:
        """The launcher's node on the graph (created once, closed by stop())."""
        if self.probe is None:
            self.probe = MachineProbe(self.options.discovery_wait_s, self.options.silence_timeout_s)
        return self.probe

    def refuse_if_up(self) -> None:
        """MachineUpError when a node of a role this launch would start is already on the domain
        (looked for during discovery_wait_s); nothing is started."""
        roles = [role for role in self.options.selected() if role in ROLE_NODES]
        found = self.open_probe().roles_up(roles)
        if found:
            domain = os.environ.get("ROS_DOMAIN_ID", "0")
            raise errors.MachineUpError(
                f"a machine is already up on ROS domain {domain}: "
                + "; ".join(f"{role}: {evidence}" for role, evidence in sorted(found.items()))
                + ". Stop it first, pick another ROS_DOMAIN_ID, or start only the missing roles (--only). "
                "Nothing was started.")

    def silent_nodes(self) -> dict[str, float]:
        """{node: seconds without diagnostics} of the started nodes silent past the bound (the
        recorder publishes no diagnostics: it is watched by its process only)."""
        watched = [n for c in self.children for n in c.nodes if n != topics.RECORDER_NODE]
        return self.open_probe().silent(watched)

    # --- start -------------------------------------------------------------------------------

    def _spawn(self, name: str, argv: list[str], nodes: tuple[str, ...]) -> Child:
        popen = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 env={**os.environ, **self.transport.environment},
                                 start_new_session=True, preexec_fn=_die_with_parent)
        child = Child(name, argv, popen, nodes)
        threading.Thread(target=self._pump, args=(child,), daemon=True).start()
        self.children.append(child)
        return child

    def _pump(self, child: Child) -> None:
        """Forward a child's output, prefixed with its name, and catch the recorder's path."""
        assert child.popen.stdout is not None
        for raw in child.popen.stdout:
            line = raw.decode(errors="replace").rstrip()
            child.lines.append(line)
            if line.startswith("recording to "):
                self.bag_path = line[len("recording to "):].strip()
            if line.startswith(VIEWER_READY):
                self.viewer_address = line[len(VIEWER_READY):].strip()
            if not self.options.quiet:
                print(f"[{child.name}] {line}", flush=True)

    def start(self) -> list[Child]:
        selected = self.options.selected()
        python = sys.executable
        machine_nodes = [n for n in ("controller", "watchdog", "plant") if n in selected]
        if self.options.single_process and machine_nodes:
            argv = [python, "-m", "pkm_controller.launcher", "--single-process", *machine_nodes, "--"]
            files: list[str] = []
            overrides: list[str] = []
            for node in machine_nodes:
                node_args = ros_args(node, self.options)[3:]  # no __node remap in one process
                for flag, value in zip(node_args[::2], node_args[1:][::2], strict=True):
                    (files if flag == "--params-file" else overrides).extend((flag, value))
            # Every file first: a parameter file read after a `-p` override sets the value back
            # (measured: plant.yaml after `-p publish_rate_hz:=1000` kept 500 Hz).
            argv += ["--ros-args", *files, *overrides]
            self._spawn("machine", argv, tuple(NODE_NAMES[n] for n in machine_nodes))
        else:
            for node in machine_nodes:
                self._spawn(node, [python, "-m", NODE_MODULES[node], *ros_args(node, self.options)],
                            (NODE_NAMES[node],))
        if "aggregator" in selected:
            self._spawn("aggregator", [python, "-m", NODE_MODULES["aggregator"],
                                       *ros_args("aggregator", self.options)], (NODE_NAMES["aggregator"],))
        if "scene" in selected:
            self._spawn("scene", [python, "-m", NODE_MODULES["scene"], *ros_args("scene", self.options)],
                        (NODE_NAMES["scene"],))
        if "recorder" in selected:
            self._spawn("recorder", [python, "-u", "-m", NODE_MODULES["recorder"],
                                     *ros_args("recorder", self.options)], (NODE_NAMES["recorder"],))
        if self.options.foxglove:
            self._spawn("viewer", viewer_argv(self.options), (topics.VIEWER_NODE,))
        return self.children

    def wait_ready(self, timeout_s: float = 20.0) -> None:
        """Block until every node is up; raise RosEnvironmentError naming the ones that are not."""
        waiting = {n for c in self.children for n in c.nodes if n != topics.RECORDER_NODE}
        probe = self.open_probe()
        deadline = time.monotonic() + timeout_s
        recorder = any(topics.RECORDER_NODE in c.nodes for c in self.children)
        while time.monotonic() < deadline:
            for child in self.children:
                if not child.running():
                    tail = "\n".join(child.lines[-15:])
                    raise errors.RosEnvironmentError(
                        f"{child.name} (pid {child.pid}) exited with code {child.popen.returncode} "
                        f"during start-up:\n{tail}")
            viewer = self.options.foxglove and self.viewer_address is None  # its address not read yet
            if waiting <= probe.seen and (not recorder or self.bag_path is not None) and not viewer:
                return
            probe.spin_for(0.1)
        missing = sorted(waiting - probe.seen)
        if recorder and self.bag_path is None:
            missing.append(topics.RECORDER_NODE)
        if self.options.foxglove and self.viewer_address is None:
            missing.append(f"{topics.VIEWER_NODE} (its server address)")
        raise errors.RosEnvironmentError(f"not up within {timeout_s:g} s: {', '.join(missing)}")

    # --- stop --------------------------------------------------------------------------------

    def stop(self, grace_s: float = 5.0, unresponsive: Sequence[str] = ()) -> dict[str, int | None]:
        """Stop every child by PID (SIGINT, then SIGTERM, then SIGKILL); returns the exit codes.

        The children holding an `unresponsive` node get SIGKILL at once (a frozen process acts on
        no other signal; the plant stops the axes itself when the controller's commands end). Then in
        waves, each signalled at once and waited for together (a node takes ~1 s to exit on a
        loaded host): the controller first (the plant then stops the axes itself), then the
        other machine nodes, the recorder last so that it records the shutdown and finalises."""
        if self.probe is not None:
            self.probe.close()
            self.probe = None
        ordered = sorted(self.children, key=lambda c: STOP_ORDER.index(c.name))
        for child in ordered:
            if child.running() and set(child.nodes) & set(unresponsive):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(child.pid, signal.SIGKILL)
                with contextlib.suppress(subprocess.TimeoutExpired):
                    child.popen.wait(3.0)
        waves = [[c for c in ordered if c.name == "controller"],
                 [c for c in ordered if c.name not in ("controller", "recorder")],
                 [c for c in ordered if c.name == "recorder"]]
        for wave in waves:
            # The recorder gets longer: it indexes and closes its bag on SIGINT.
            first_wait = grace_s * (3 if any(c.name == "recorder" for c in wave) else 1)
            waited_s = 0.0
            for sig, wait_s in ((signal.SIGINT, first_wait), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
                running = [c for c in wave if c.running()]
                if not running:
                    break
                if sig == signal.SIGKILL:
                    self._dump_stacks(running, waited_s)
                waited_s += wait_s
                for child in running:
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(child.pid, sig)
                deadline = time.monotonic() + wait_s
                for child in running:
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        child.popen.wait(max(0.0, deadline - time.monotonic()))
        return {c.name: c.popen.poll() for c in ordered}

    def _dump_stacks(self, children: Sequence[Child], waited_s: float) -> None:
        """Before SIGKILL: ask each child for its threads' stacks (STACK_DUMP_SIGNAL, a node's
        faulthandler) and give the output pump a moment to forward them, so that the log shows
        where the child was stuck; say that it is being killed."""
        for child in children:
            print(f"{child.name} (pid {child.pid}) did not stop within {waited_s:g} s of SIGINT and "
                  "SIGTERM: killing it; the stacks of its threads follow", file=sys.stderr, flush=True)
            with contextlib.suppress(ProcessLookupError):
                os.kill(child.pid, STACK_DUMP_SIGNAL)
        time.sleep(STACK_DUMP_WAIT_S)

    def __enter__(self) -> Launcher:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --- single-process mode ------------------------------------------------------------------------

def _run_single_process(nodes: Sequence[str], ros_arguments: list[str]) -> None:
    """Run the given machine nodes in this process: one executor, one control loop stepping the
    plant, then the watchdog, then the controller each period (LinuxCNC's servo thread order:
    feedback, checks, command)."""
    from pkm_controller.nodes._runner import run_nodes
    from pkm_controller.nodes.controller_node import ControllerNode
    from pkm_controller.nodes.plant_node import PlantNode
    from pkm_controller.nodes.watchdog_node import WatchdogNode

    classes = {"plant": PlantNode, "watchdog": WatchdogNode, "controller": ControllerNode}
    run_nodes([classes[name] for name in ("plant", "watchdog", "controller") if name in nodes],
              [sys.argv[0], *ros_arguments])


if __name__ == "__main__":
    argv = sys.argv[1:]
    if argv and argv[0] == "--single-process":
        split = argv.index("--")
        _run_single_process(argv[1:split], argv[split + 1:])
