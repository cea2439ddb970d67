"""The machine split over three hosts (network namespaces on this machine, tests/netns.py):
plant on one, controller and watchdog on another, the recorder on a third, joined by veth links
to a bridge; discovery with ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET over the links.

One set of hosts for the module. Every process runs under `timeout` inside its namespace
(`ip netns exec` execs it, so the PID is the process's) and is stopped by its PID; the namespaces
are deleted at teardown, also when a test fails.

Fast DDS runs with UDPv4 only (FASTDDS_BUILTIN_TRANSPORTS=UDPv4): its shared-memory transport
works through /dev/shm, which the namespaces share, and would carry data past the links. (With
the default transports a cut link did stop joint_states here too; UDPv4 makes it certain.)

Observers (tests/netns_observer.py) watch from two hosts: the plant's host (its joint_states,
the truth about motion even while its link is cut) and the controller's host (ControllerState).
The test decides from the header stamps they print.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import pytest

import netns
from conftest import FAST_DISCOVERY, REPO_ROOT, ManagedProcess, wait_for
from pkm_controller import parameters, topics
from pkm_controller.cli.api.exit_codes import EXIT_HALTED, EXIT_TIMEOUT
from pkm_controller.controller_core import ControllerMode
from pkm_controller.machine import load_machine

pytestmark = [pytest.mark.ros, pytest.mark.netns, pytest.mark.slow]

_UNAVAILABLE = netns.unavailable_reason()
if _UNAVAILABLE:
    pytestmark.append(pytest.mark.skip(reason=_UNAVAILABLE))

PKM = str(REPO_ROOT / "pkm")
OBSERVER = str(REPO_ROOT / "tests" / "netns_observer.py")
ENCODER_S = 2.5e-6
"""Motion below two encoder counts (m) is standing still."""
HALT_MODES = (int(ControllerMode.HALTED), int(ControllerMode.FAULT))
STARTUP_GRACE_S = 1.0
"""Slack for a process descheduled on a loaded 2-core host, s (on top of the nodes' timeouts)."""

MODULE_TIMEOUT_S = 900
"""Hard bound of the processes that live for the module (the machine, observers, recorder), s:
the module takes about a minute alone, several on a 2-core host that other test runs load."""

CLI_TIMEOUT_S = 90
"""Bound of one `./pkm` verb's process beyond its own wait, s: alone it starts in about 2 s; on
this 2-core host under other test runs (load average 25) start-up alone was measured at 35 s."""

# Goals inside the useful workspace (centre (0, 0), side 1.32 m turned by 45 degrees).
GOALS = ((0.10, 0.05, 0.10), (-0.08, 0.10, -0.10), (0.0, 0.0, 0.0))


class Hosts:
    """The running hosts: the lab, the processes, the observers' lines."""

    def __init__(self, lab: netns.NetnsLab, log_dir: Path) -> None:
        self.lab = lab
        self.log_dir = log_dir
        self.env = host_env()
        self.procs: list[ManagedProcess] = []
        self.observers: dict[str, ManagedProcess] = {}
        self.bag = log_dir / "hosts.mcap"
        self.recorder: ManagedProcess | None = None

    def start(self, host: str, argv: Sequence[str], name: str,
              timeout_s: float = MODULE_TIMEOUT_S) -> ManagedProcess:
        """Start argv inside the host's namespace, stopped at teardown."""
        return self.start_argv(self.lab.exec_argv(host, argv), name, timeout_s)

    def start_argv(self, argv: Sequence[str], name: str,
                   timeout_s: float = MODULE_TIMEOUT_S) -> ManagedProcess:
        """Start argv as it is (it enters its namespace itself), stopped at teardown."""
        proc = ManagedProcess(argv, timeout_s=timeout_s, env=self.env,
                              log_path=self.log_dir / f"{name}-{len(self.procs)}.log")
        self.procs.append(proc)
        return proc

    def pkm(self, host: str, *args: str, timeout_s: float = CLI_TIMEOUT_S) -> tuple[int | None, str]:
        """Run one `./pkm` verb on a host to its end (under a timeout); (exit code, output).
        Retried (twice) when the fresh client did not discover the machine in its own wait
        (exit 7 before anything was sent): that is the client's start-up on a loaded host."""
        for _ in range(3):
            proc = self.start(host, [PKM, *args], f"pkm-{args[0]}", timeout_s=timeout_s)
            try:
                proc.popen.wait(timeout_s + 25)
            finally:
                proc.stop()
            out = text(proc)
            if not (proc.popen.returncode == EXIT_TIMEOUT and any(
                    sign in out for sign in ("no controller state within", "service not available"))):
                break
        return proc.popen.returncode, out

    def move(self, goal: Sequence[float], feed: float = 0.0, timeout_s: float = 30) -> tuple[int | None, str]:
        """`./pkm move` from the controller's host, waiting up to timeout_s (s) for the outcome."""
        x, y, beta = goal
        return self.pkm("controller", "move", f"{x}", f"{y}", f"{beta}", "--feed", f"{feed}",
                        "--timeout", f"{timeout_s}", timeout_s=timeout_s + CLI_TIMEOUT_S)

    def lines(self, host: str) -> list[dict]:
        out = []
        for raw in text(self.observers[host]).splitlines():
            try:
                out.append(json.loads(raw))
            except ValueError:
                continue  # a log line of the node, not ours
        return out

    def joints(self, since_s: float, until_s: float = math.inf) -> list[list[float]]:
        """The plant host's joint samples [stamp s, rho1, rho2, rho3, max |v|] in [since, until)."""
        return [j for line in self.lines("plant") for j in line["joints"] if since_s <= j[0] < until_s]

    def states(self, since_s: float, until_s: float = math.inf) -> list[list]:
        """The controller host's state changes [stamp s, mode, status, reason, arrived, cmd stamp s]."""
        return [s for line in self.lines("controller") for s in line["states"] if since_s <= s[0] < until_s]

    def wait_caught_up(self, t_s: float, timeout_s: float = 60.0) -> None:
        """Wait until both observers have printed samples stamped at or after t_s (s): on a loaded
        host an observer runs seconds behind (and drops samples: its subscriptions keep the last few)."""
        def newest(host: str, key: str) -> float:
            return max((entry[0] for line in self.lines(host)[-20:] for entry in line[key]), default=0.0)

        assert wait_for(lambda: newest("plant", "joints") >= t_s and newest("controller", "states") >= t_s,
                        timeout_s, 0.2), "an observer fell behind: " + self.logs()

    def logs(self) -> str:
        return "\n".join(f"--- {p.log_path.name}:\n{text(p)[-1500:]}" for p in self.procs)


def text(proc: ManagedProcess) -> str:
    """What a process wrote so far (it writes to its log file itself; also after stop())."""
    return proc.log_path.read_text(errors="replace")


def host_env() -> dict[str, str]:
    env = os.environ.copy()  # conftest's ROS_DOMAIN_ID of this run
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    env.pop("ROS_STATIC_PEERS", None)
    return env


def motion(samples: Sequence[Sequence[float]]) -> float:
    """Largest change (m) of any joint over the samples."""
    finite = [s for s in samples if all(math.isfinite(v) for v in s[1:4])]
    if len(finite) < 2:
        return 0.0
    return max(max(s[i] for s in finite) - min(s[i] for s in finite) for i in (1, 2, 3))


def assert_inside_limits(samples: Sequence[Sequence[float]]) -> None:
    limits = load_machine(None).joint_limits
    assert limits is not None
    for sample in samples:
        for axis, value in zip(limits.axes, sample[1:4], strict=True):
            assert axis.lower <= value <= axis.upper, f"joint outside its travel: {sample}"


@pytest.fixture(scope="module")
def hosts(tmp_path_factory) -> Iterator[Hosts]:
    lab = netns.NetnsLab()
    made = Hosts(lab, tmp_path_factory.mktemp("netns"))
    try:
        lab.create()
        ups = [made.start("plant", [PKM, "up", *FAST_DISCOVERY, "--only", "plant"], "plant"),
               made.start("controller", [PKM, "up", *FAST_DISCOVERY, "--only", "controller", "watchdog"],
                          "controller")]
        made.observers["plant"] = made.start("plant", [sys.executable, OBSERVER, "--streams", "joints"],
                                             "observer-plant")
        made.observers["controller"] = made.start(
            "controller", [sys.executable, OBSERVER, "--streams", "state"], "observer-controller")
        # The recorder's host records from the start (its start-up overlaps the machine's).
        made.bag = made.log_dir / "hosts.mcap"
        made.recorder = made.start("recorder", [PKM, "record", "-o", str(made.bag)], "record")
        # Generous: every process imports rclpy on a 2-core host that other test runs load.
        assert wait_for(lambda: all("machine up" in text(p) for p in ups), 90, 0.2), made.logs()
        assert wait_for(lambda: "recording to" in text(made.recorder), 60, 0.2), made.logs()
        # The controller publishes its state once it has the plant's joint feedback: across the link.
        assert wait_for(lambda: made.states(0.0) and made.joints(0.0), 30, 0.2), made.logs()
        yield made
    finally:
        for proc in reversed(made.procs):
            proc.stop()
        lab.close()
        assert lab.existing() == [], f"namespaces left behind: {lab.existing()}"


def reset(hosts: Hosts, only_if_faulted: bool = False) -> None:
    """`./pkm reset` from the controller's host; only_if_faulted: only when the newest state is a
    fault."""
    if only_if_faulted:
        last = hosts.states(time.time() - 2.0)[-1:]
        if last and last[0][1] != int(ControllerMode.FAULT):
            return
    code, out = hosts.pkm("controller", "reset")
    assert code == 0, out


def recover(hosts: Hosts) -> str:
    """What an operator does once the link is whole: reset the faults and resume a latched halt
    (`./pkm resume` may answer 1 when nothing is latched: the move that follows decides). Returns
    what resume printed."""
    reset(hosts)
    code, out = hosts.pkm("controller", "resume")
    assert code in (0, 1), out
    return out


def test_moves_arrive_across_hosts_and_the_recorder_host_bags_them(hosts):
    bag, recorder = hosts.bag, hosts.recorder
    assert recorder is not None
    # The recorder subscribes to the topics it discovers over its link: wait for the two streams.
    assert wait_for(lambda: all(f"recording {topic.name} " in text(recorder)
                                for topic in (topics.JOINT_STATES, topics.CONTROLLER_STATE)), 30, 0.2), \
        text(recorder)
    t0 = time.time()
    for goal in GOALS:
        code, out = hosts.move(goal)
        assert code == 0 and "arrived" in out, out
    assert recorder.stop() == 0, text(recorder)

    from rosbags.highlevel import AnyReader

    from test_recorder_support import rosbags_typestore

    arrived: list[tuple[float, ...]] = []
    counts: dict[str, int] = {}
    with AnyReader([bag], default_typestore=rosbags_typestore()) as reader:
        for connection, _log_time, raw in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == topics.CONTROLLER_STATE.name:
                state = reader.deserialize(raw, connection.msgtype)
                if state.arrived and state.header.stamp.sec + 1e-9 * state.header.stamp.nanosec >= t0:
                    arrived.append(tuple(float(v) for v in state.feedback_tool))
    # joint_states come from the plant's host, the controller state from the controller's host.
    assert counts.get(topics.JOINT_STATES.name, 0) > 100, counts
    assert counts.get(topics.CONTROLLER_STATE.name, 0) > 100, counts
    for goal in GOALS:
        assert any(math.dist(pose, goal) < 1e-3 for pose in arrived), (goal, arrived[-3:])


DELAY_MS = 20.0
LOSS_PERCENT = 5.0
"""The impaired link of issue 9: what `tc netem delay 20ms loss 5%` on the plant's link would do."""


class Impairment:
    """An impairment of the plant's link for the length of a `with` block; `measured` says what
    the link did (for the report)."""

    def __init__(self, hosts: Hosts, kind: str) -> None:
        self.hosts, self.kind = hosts, kind
        self.delay_line: ManagedProcess | None = None
        self.measured = ""

    def __enter__(self) -> Impairment:
        lab = self.hosts.lab
        if self.kind == "delay_and_loss":
            argv = lab.insert_delay_line("plant", DELAY_MS, LOSS_PERCENT, seed=os.getpid())
            self.delay_line = self.hosts.start_argv(argv, "delay-line")
            assert wait_for(lambda: '"ready"' in text(self.delay_line), 30, 0.1), text(self.delay_line)
            self.measured = f"{DELAY_MS:g} ms delay and {LOSS_PERCENT:g} % loss each way"
            if shutil.which("ping"):
                rtt = lab.ping_ms("controller", "plant", 5)
                # Each way DELAY_MS: a round trip takes twice that, or more; all 5 lost (0.1 ** 5
                # at this loss) would be a line that does not forward.
                assert rtt and all(t >= 2 * DELAY_MS for t in rtt), rtt
                self.measured += f"; ping RTT ms {rtt}"
        else:
            # A congested link: a tbf at 95 % of the measured load, with a 20 ms queue.
            out_kbit, in_kbit = lab.link_rates_kbit("plant", 1.0)
            lab.set_bottleneck("plant", 0.95 * out_kbit, 0.95 * in_kbit, 20.0)
            rtt = lab.ping_ms("controller", "plant", 5)
            self.measured = (f"tbf at 95 % of {out_kbit:.0f}/{in_kbit:.0f} kbit/s out/in, 20 ms queue; "
                             f"ping RTT ms {rtt}")
        return self

    def __exit__(self, *exc: object) -> None:
        lab = self.hosts.lab
        if self.delay_line is not None:
            self.delay_line.stop()
            lab.remove_delay_line("plant")
            report = [line for line in text(self.delay_line).splitlines() if '"forwarded"' in line]
            self.measured += "; delay line: " + (report[-1] if report else "no report")
        else:
            self.measured += "; " + lab.qdisc_stats("plant")
            lab.clear_bottleneck("plant")


@pytest.mark.parametrize("kind", ["delay_and_loss", "congested"])
def test_impaired_plant_link_completes_or_holds_safely(hosts, kind, record_property):
    reset(hosts, only_if_faulted=True)
    t0 = time.time()
    outcomes = []
    with Impairment(hosts, kind) as impairment:
        for goal in GOALS[:2]:
            code, out = hosts.move(goal, timeout_s=20)
            outcomes.append((code, out.strip().splitlines()[-1:] if out.strip() else out))
            # Arrived (0), or not (1 refused, 8 halted or faulted) with the status and the
            # controller's reason printed.
            assert code in (0, 1, EXIT_HALTED), out
            if code != 0:  # no reset here: the next move is then refused as faulted, with the reason
                assert any(word in out.lower() for word in ("fault", "halted", "refused")), out
                assert out.rstrip().split(": ")[-1].strip(), out  # a reason after the status
    t1 = time.time()
    hosts.wait_caught_up(t1)
    record_property("impairment", impairment.measured)
    record_property("outcomes", repr(outcomes))
    print(f"{kind}: {impairment.measured}\noutcomes: {outcomes}")
    if impairment.delay_line is not None:
        assert '"forwarded"' in impairment.measured and '"send_errors": 0' in impairment.measured, \
            impairment.measured
    samples = hosts.joints(t0, t1)
    assert len(samples) >= 10, hosts.logs()
    assert_inside_limits(samples)
    states = hosts.states(t0, t1)
    assert states, hosts.logs()
    for state in states:
        if state[1] in HALT_MODES:
            assert state[3], f"halt or fault without a reason: {state}"
    # The link is whole again: the machine recovers on command.
    resumed = recover(hosts)
    code, out = hosts.move(GOALS[-1])
    assert code == 0 and "arrived" in out, (out, resumed, hosts.states(t1)[-5:])


def test_link_cut_holds_within_timeouts_and_does_not_resume_by_itself(hosts):
    plant = parameters.PLANT.defaults()
    machine = load_machine(None)  # the protective limits are the machine file's (safety:)
    halt_bound_s = machine.safety.feedback_timeout_s + STARTUP_GRACE_S
    # The plant's command timeout, then a stop from full joint speed at the drives' deceleration.
    limits = machine.joint_limits
    assert limits is not None
    stop_s = max(a.velocity / (a.acceleration * float(plant["drive_headroom"])) for a in limits.axes)
    stop_bound_s = machine.safety.plant_command_timeout_s + stop_s + STARTUP_GRACE_S

    reset(hosts, only_if_faulted=True)
    # About 50 s from GOALS[-1] at 5 mm/s: the cut comes mid-move even when the observer that
    # sees the motion start runs tens of seconds behind (measured 25 s at load average 35).
    far = (-0.2, -0.15, -0.2)
    t_sent = time.time()
    mover = hosts.start("controller", [PKM, "move", *map(str, far), "--feed", "0.005", "--timeout", "120"],
                        "pkm-move-cut", timeout_s=120 + CLI_TIMEOUT_S)
    try:
        assert wait_for(lambda: any(j[4] > 1e-3 for j in hosts.joints(t_sent)), CLI_TIMEOUT_S, 0.05), \
            "the move did not start: " + text(mover)
        t_cut = time.time()
        hosts.lab.cut("plant")
        time.sleep(max(halt_bound_s, stop_bound_s) + float(plant["input_wait_s"]) + 1.0)
        t_restore = time.time()
        hosts.lab.restore("plant")
        time.sleep(3.0)
        t_end = time.time()
    finally:
        hosts.lab.restore("plant")
    hosts.wait_caught_up(t_end)

    # The controller halts (or faults) within its feedback timeout, and says why.
    during = hosts.states(t_cut, t_restore)
    stops = [s for s in during if s[1] in HALT_MODES]
    assert stops, f"no halt during the cut: {during}"
    assert stops[0][0] - t_cut <= halt_bound_s, (stops[0], t_cut)
    assert stops[0][3], stops[0]
    # The plant, alone on its host, stops by its command timeout. Its stamps are simulated time,
    # which may run up to input_wait_s behind the clock: the window ends that much before the restore.
    still = hosts.joints(t_cut + stop_bound_s, t_restore - float(plant["input_wait_s"]))
    assert len(still) >= 3, "the plant's host stopped publishing"
    assert motion(still) < ENCODER_S, motion(still)
    assert_inside_limits(hosts.joints(t_cut, t_end))

    # After the link comes back: no motion until a command says so.
    after = hosts.joints(t_restore, t_end)
    assert len(after) >= 3
    resumed = motion(after)
    last = hosts.states(t_restore, t_end)[-1:]
    held = resumed < ENCODER_S and bool(last) and last[0][1] in HALT_MODES and bool(last[0][3])
    mover.stop()

    # On command the machine moves again: reset (a latched fault), resume (a latched halt).
    recover(hosts)
    code, out = hosts.move(GOALS[-1])
    assert code == 0 and "arrived" in out, out

    assert resumed < ENCODER_S, f"moved {resumed:.3g} m by itself after the link came back"
    assert held, f"not held with a reason after the link came back: {last}"
