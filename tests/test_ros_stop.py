"""Stop means stopped (issue 9) over real DDS: plant, controller and watchdog in three processes,
the CLI as real `pkm` processes (`python -m pkm_controller.cli.main`, what `./pkm` execs).

Each failure of the issue has a test here: Ctrl-C on `move` or `run` left the machine moving; a
halt lasted until the next setpoint; a running `run` did not notice a halt and waited for its
timeout. The services are the standard std_srvs types (issue 10)."""

from __future__ import annotations

import math
import signal
import sys
import time

import pytest

from conftest import ManagedProcess
from pkm_controller import conversions, topics
from pkm_controller.cli.api.exit_codes import EXIT_HALTED, EXIT_INTERRUPTED
from pkm_controller.controller_core import ControllerMode
from pkm_controller.machine import load_machine
from pkm_controller.safety import CommandStatus
from ros_client import MachineClient, machine_and_client, max_joint_motion, now_ns, wait_settled

pytestmark = [pytest.mark.ros, pytest.mark.slow]


@pytest.fixture(scope="module")
def geometry():
    return load_machine(None)


@pytest.fixture(scope="module")
def machine(tmp_path_factory):
    services = [service[0] for service in (topics.CONTROLLER_HALT, topics.CONTROLLER_RESUME,
                                           topics.CONTROLLER_RESET_FAULTS, topics.PLANT_RESET_FAULTS)]
    with machine_and_client(tmp_path_factory.mktemp("stop_machine"), "test_stop_client",
                            streams=("state", "joints"), services=services) as running:
        yield running


def _inside(geometry, fu: float, fv: float) -> tuple[float, float]:
    ws = geometry.workspace
    h = 0.5 * ws.side
    c, s = math.cos(ws.angle), math.sin(ws.angle)
    return ws.center[0] + c * fu * h - s * fv * h, ws.center[1] + s * fu * h + c * fv * h


@pytest.fixture
def at_centre(machine, geometry):
    """The machine not halted, at the centre of the workspace, before and after each test (reset
    clears a latched halt and a fault: the plant may report one while it starts on a busy host)."""
    _, client = machine

    def home() -> None:
        response = None
        for _ in range(3):  # a service call may go unanswered for seconds on a starved host
            _, response = client.reset_faults()
            if response is not None:
                break
        assert response is not None and response.success, response
        assert client.wait_for(lambda: client.get("state").status != CommandStatus.REFUSED_HALTED, 5.0)
        result = client.move(*geometry.workspace.center, 0.0, feed=0.2, timeout_s=30.0)
        assert result.outcome == "arrived", result
    home()
    yield client
    home()


def _cli(tmp_path, name: str, *args: str) -> ManagedProcess:
    return ManagedProcess([sys.executable, "-m", "pkm_controller.cli.main", *args], timeout_s=240,
                          log_path=tmp_path / f"{name}.log")


def _moving(client: MachineClient, timeout_s: float = 90.0, goal: tuple[float, float] | None = None) -> bool:
    """True once an axis moves (a CLI process may take tens of seconds to start on a busy host),
    toward `goal` (x, y) when given: the settling of an earlier move must not count."""
    def moving() -> bool:
        joints, state = client.get("joints"), client.get("state")
        if joints is None or state is None or max(abs(v) for v in joints.velocity) <= 5e-4:
            return False
        return goal is None or math.dist(state.goal_tool[:2], goal) < 1e-6
    return client.wait_for(moving, timeout_s)


def _assert_latched_and_still(client: MachineClient, words: str) -> None:
    """The controller shows a latched halt naming `words`, the axes come to rest and stay."""
    assert client.wait_for(lambda: (s := client.get("state")) is not None and s.mode == ControllerMode.HALTED
                           and s.status == CommandStatus.REFUSED_HALTED, 5.0), client.get("state")
    assert words in client.get("state").reason, client.get("state").reason
    assert wait_settled(client, 10.0)
    t0 = now_ns(client)
    time.sleep(0.6)
    assert max_joint_motion(client, t0) < 2.5e-6
    assert client.get("state").status == CommandStatus.REFUSED_HALTED  # still latched


def test_the_services_are_the_standard_types(machine):
    _, client = machine
    expected = {topics.CONTROLLER_HALT[0]: "std_srvs/srv/Trigger",
                topics.CONTROLLER_INTERRUPT[0]: "std_srvs/srv/Trigger",
                topics.CONTROLLER_RESUME[0]: "std_srvs/srv/Trigger",
                topics.CONTROLLER_RESET_FAULTS[0]: "std_srvs/srv/Trigger",
                topics.PLANT_RESET_FAULTS[0]: "std_srvs/srv/Trigger",
                topics.CONTROLLER_ENABLE[0]: "std_srvs/srv/SetBool"}

    def services() -> dict[str, list[str]]:
        return dict(client.node.get_service_names_and_types())
    assert client.wait_for(lambda: set(expected) <= set(services()), 10.0), services()
    found = services()
    assert {name: found[name] for name in expected} == {name: [t] for name, t in expected.items()}
    assert all(spec[1] == expected[spec[0]] for spec in (topics.CONTROLLER_HALT, topics.CONTROLLER_ENABLE))


def test_a_halt_latches_commands_are_refused_until_resume(at_centre, geometry):
    # Issue 9: "./pkm halt lasts until the next setpoint".
    client = at_centre
    client.send_setpoint(*_inside(geometry, 0.8, 0.8), 0.0, feed=0.05)
    assert _moving(client)
    response = client.halt()
    assert response is not None and response.success and "refused until resume" in response.message
    _assert_latched_and_still(client, "halt requested")
    t0 = now_ns(client)
    refused = client.move(*_inside(geometry, -0.5, 0.0), 0.0, timeout_s=10.0)
    assert refused.outcome == "halted" and refused.status == CommandStatus.REFUSED_HALTED, refused
    assert "halt requested" in refused.reason
    time.sleep(0.3)
    assert max_joint_motion(client, t0) < 2.5e-6
    response = client.resume()
    assert response is not None and response.success, response
    assert client.move(*_inside(geometry, -0.5, 0.0), 0.0, timeout_s=30.0).outcome == "arrived"


@pytest.mark.parametrize(("verb", "sig"), [("move", signal.SIGINT), ("run", signal.SIGINT),
                                           ("move", signal.SIGTERM)])
def test_ctrl_c_on_move_or_run_halts_the_motion_it_started(at_centre, geometry, tmp_path, verb, sig):
    # Issue 9: "Ctrl-C on ./pkm move or ./pkm run leaves the machine moving".
    client = at_centre
    x, y = _inside(geometry, 0.8, 0.8)
    if verb == "move":
        proc = _cli(tmp_path, verb, "move", f"{x}", f"{y}", "0", "--feed", "0.01", "--timeout", "100")
    else:
        program = tmp_path / "slow.ngc"
        program.write_text(f"G21 G90 F600\nG1 X{x * 1e3:.3f} Y{y * 1e3:.3f} B0\n")  # 10 mm/s
        proc = _cli(tmp_path, verb, "run", str(program), "--timeout", "100")
    try:
        assert _moving(client, goal=(x, y)), proc.output()
        proc.send_signal(sig)
        code = proc.popen.wait(40)
        assert code == EXIT_INTERRUPTED, proc.output()
        assert f"interrupted ({signal.Signals(sig).name})" in proc.output()
        _assert_latched_and_still(client, "interrupted by the client")
        assert math.dist(client.get("state").reference_tool[:2], (x, y)) > 1e-3  # stopped on the way
    finally:
        proc.stop()


def test_ctrl_c_on_run_before_its_first_move_sends_nothing(at_centre, geometry, tmp_path):
    # A Ctrl-C while `run` parses and checks a long program, before any command, ends it and the
    # program never starts (seen once on a loaded host with an earlier version: the signal was
    # lost and the program ran).
    client = at_centre
    x, y = (1e3 * v for v in geometry.workspace.center)
    program = tmp_path / "long.ngc"  # 300 000 lines: seconds of parsing and checking
    program.write_text("G21 G90 G64 F1200\n" + "".join(f"G1 X{x + i % 2:.3f} Y{y:.3f}\n"
                                                      for i in range(300_000)))
    sent_before = conversions.time_to_ns(client.get("state").last_command_stamp)
    # The node of an earlier test's `./pkm run` that did not say goodbye stays in the graph for
    # its lease (20 s): taken for this one's, it would send the SIGINT before this process is
    # ready for it (the suspected cause of one exit by the signal, -2, in CI; not confirmed).
    assert client.wait_for(lambda: "pkm_run" not in client.node.get_node_names(), 30.0)
    proc = _cli(tmp_path, "run-early", "run", str(program), "--timeout", "100")
    try:
        # Its client comes first, then the parse: once its node is seen, the client is being made
        # or the program parsed; either way nothing has been sent. The process runs under
        # timeout(1), which passes the child a second SIGINT: it must end with 130, neither by
        # the signal (-2) nor by an abort of the middleware at exit (-6, a client closed halfway).
        assert client.wait_for(lambda: "pkm_run" in client.node.get_node_names(), 60.0), proc.output()
        proc.send_signal(signal.SIGINT)
        code = proc.popen.wait(40)
        assert code == EXIT_INTERRUPTED, proc.output()
        assert "interrupted" in proc.output()
        t0 = now_ns(client)
        time.sleep(2.0)
        assert max_joint_motion(client, t0) < 2.5e-6
        assert conversions.time_to_ns(client.get("state").last_command_stamp) == sent_before
    finally:
        proc.stop()


def test_run_ends_at_once_with_reason_and_line_when_the_machine_is_halted(at_centre, geometry, tmp_path):
    # Issue 9: "a running ./pkm run does not notice a halt and waits for its timeout".
    client = at_centre
    (x1, y1), (x2, y2) = _inside(geometry, 0.2, 0.0), _inside(geometry, 0.8, 0.8)
    program = tmp_path / "halted.ngc"
    program.write_text(f"G21 G90 F1200\nG1 X{x1 * 1e3:.3f} Y{y1 * 1e3:.3f} B0\n"
                       f"G1 X{x2 * 1e3:.3f} Y{y2 * 1e3:.3f} F300\nG1 X{x1 * 1e3:.3f} Y{y1 * 1e3:.3f}\n")
    proc = _cli(tmp_path, "run", "run", str(program), "--timeout", "110")
    try:
        assert client.wait_for(lambda: "line 2" in proc.output() and "arrived" in proc.output(), 120.0), \
            proc.output()
        assert _moving(client, 10.0)
        t_halt = time.monotonic()
        response = client.halt()
        assert response is not None and response.success
        code = proc.popen.wait(60)
        assert code == EXIT_HALTED, proc.output()
        # Soon after the halt and long before its timeout (110 s); line 3 alone takes over 60 s.
        assert time.monotonic() - t_halt < 30.0
        assert math.dist(client.get("state").reference_tool[:2], (x2, y2)) > 1e-2
        out = proc.output()
        assert "line 3 (G1 X" in out and "halted: REFUSED_HALTED" in out and "halt requested" in out, out
    finally:
        proc.stop()
