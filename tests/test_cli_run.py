"""`./pkm run`: the dry run (no machine, no ROS), its exit codes and JSON, and the streaming
logic without ROS (pauses, arcs, pieces), with a stand-in for the machine client (issue 11)."""

from __future__ import annotations

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from pkm_controller.cli.api.exit_codes import EXIT_HALTED
from pkm_controller.cli.api.program import (
    blended_runs,
    controller_limits,
    pause_for_user,
    run_program,
    step_at,
)
from pkm_controller.cli.main import EXIT_INPUT, EXIT_OK, EXIT_USAGE, main
from pkm_controller.part_program import parse_gcode

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "src" / "pkm_controller" / "config" / "demo_part.ngc"
JSON_KEYS = {"lines", "moves", "length_m", "bbox", "duration_s", "ignored", "error"}

CAM = """%
(contour, as a CAM post writes it)
G90 G94 G17 G91.1
G21
G54
T1 M6
S10000 M3
G0 X-20 Y-20 Z5
G1 Z-1 F300
G1 X-20 Y20 F1200
G2 X20 Y20 I20 J0
G1 X20 Y-20
g3 x-20 y-20 r20
G0 Z5
M5
M30
%
"""


def _write(tmp_path: Path, text: str, name: str = "p.ngc") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _dry_json(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, dict[str, Any]]:
    code = main(["run", *argv, "--dry-run", "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_dry_run_of_a_cam_program_with_ignore_z(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = _write(tmp_path, CAM)
    code, out = _dry_json(capsys, str(path), "--ignore-z")
    assert code == EXIT_OK and set(out) == JSON_KEYS and out["error"] is None
    assert out["lines"] == CAM.count("\n")
    assert out["moves"] == 5  # G0 X-20 Y-20, G1, G2, G1, G3; the Z-only moves are skipped
    words = {w["word"]: w for w in out["ignored"]}
    assert words["Z"]["count"] == 2 and words["Z"]["first_line"] == 9
    assert {"T", "M6", "S", "M3", "M5", "Z beside X/Y/B"} <= set(words)
    # The rapid from the centre, 40 mm up, a half circle of radius 20 mm, 40 mm down, half circle.
    expected = math.hypot(0.02, 0.02) + 0.04 + math.pi * 0.02 + 0.04 + math.pi * 0.02
    assert out["length_m"] == pytest.approx(expected, rel=1e-3)
    assert out["bbox"]["min"][0] == pytest.approx(-0.02)
    assert out["bbox"]["max"][1] == pytest.approx(0.04, abs=1e-5)


def test_dry_run_without_ignore_z_names_the_z_line_and_exits_4(capsys: pytest.CaptureFixture[str],
                                                               tmp_path: Path) -> None:
    code, out = _dry_json(capsys, str(_write(tmp_path, CAM)))
    assert code == EXIT_INPUT
    assert out["error"]["line"] == 8 and "Z5" in out["error"]["message"]
    assert out["moves"] == 0 and out["lines"] == CAM.count("\n")


def test_dry_run_of_a_point_outside_the_workspace_exits_4(capsys: pytest.CaptureFixture[str],
                                                          tmp_path: Path) -> None:
    code, out = _dry_json(capsys, str(_write(tmp_path, "G21 G90\nG0 X100\nG0 X900 Y900\nM2\n")))
    assert code == EXIT_INPUT and out["error"]["line"] == 3
    assert "REFUSED_OUTSIDE_WORKSPACE" in out["error"]["message"]


def test_dry_run_text_report(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code = main(["run", str(_write(tmp_path, CAM)), "--dry-run", "--ignore-z"])
    text = capsys.readouterr().out
    assert code == EXIT_OK
    for expected in ("lines: 17; moves: 5", "path length:", "bounding box (x m, y m, beta rad)",
                     "estimated duration:", "accepted without effect on this machine:", "M6: tool change",
                     "check: ok"):
        assert expected in text, expected


def test_dry_run_of_the_demo_and_of_a_csv_program(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, out = _dry_json(capsys, str(DEMO))
    assert code == EXIT_OK and out["error"] is None and out["moves"] == 9 and out["ignored"] == []
    csv = _write(tmp_path, "x,y,beta,feed,dwell\n0.1,0,0,0.05,1\n0,0.1,0.2,,\n", "p.csv")
    code, out = _dry_json(capsys, str(csv))
    assert code == EXIT_OK and out["moves"] == 2 and out["lines"] == 3
    assert out["duration_s"] == pytest.approx((0.1 / 0.05 + 0.05) + 1.0 + (
        math.sqrt(0.1**2 + 0.1**2 + (0.2 * 0.2) ** 2) / 0.05 + 0.05))


def test_dry_run_start_pose_and_chord_tolerance(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    path = _write(tmp_path, "G21 G91 G1 X10 F600\nG2 I10\n")
    _, out = _dry_json(capsys, str(path), "--start", "0.1", "0.05", "0.2")
    assert out["bbox"]["min"] == pytest.approx([0.1, 0.05 - 0.01, 0.2], abs=1e-5)
    _, fine = _dry_json(capsys, str(path), "--chord-tolerance-mm", "0.0001")
    assert fine["length_m"] > out["length_m"]  # finer chords: closer to the full circle


def test_dry_run_exit_codes_for_bad_arguments(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["run", str(tmp_path / "missing.ngc"), "--dry-run"]) == EXIT_INPUT
    assert main(["run", str(_write(tmp_path, "x", "p.txt")), "--dry-run"]) == EXIT_INPUT
    assert main(["run", str(DEMO), "--json"]) == EXIT_USAGE
    assert main(["run", str(DEMO), "--dry-run", "--chord-tolerance-mm", "0"]) == EXIT_INPUT
    capsys.readouterr()


def test_dry_run_imports_no_ros(tmp_path: Path) -> None:
    path = _write(tmp_path, CAM)
    code = ("import sys\nfrom pkm_controller.cli.main import main\n"
            f"rc = main(['run', {str(path)!r}, '--dry-run', '--ignore-z'])\n"
            "ros = sorted(m for m in sys.modules if m.split('.')[0] in ('rclpy', 'rosidl_runtime_py', "
            "'pkm_interfaces'))\n"
            "print('RC', rc, 'ROS', ros)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert "RC 0 ROS []" in out.stdout, out.stdout + out.stderr


def test_dry_run_uses_the_work_offsets_of_the_machine_file(capsys: pytest.CaptureFixture[str],
                                                           tmp_path: Path) -> None:
    from pkm_controller.machine import default_machine_path

    machine = tmp_path / "m.yaml"
    machine.write_text(default_machine_path().read_text() + "work_offsets:\n  G55: [0.1, -0.05, 0.0]\n")
    path = _write(tmp_path, "G21 G90 G55 G0 X0 Y0\nG54 G0 X0 Y0\n")
    _, out = _dry_json(capsys, str(path), "--machine", str(machine))
    assert out["bbox"]["max"][0] == pytest.approx(0.1) and out["bbox"]["min"][1] == pytest.approx(-0.05)


# ---- streaming logic without ROS ------------------------------------------------------------------

@dataclass
class _Result:
    outcome: str = "arrived"
    ok: bool = True
    status: int = 0
    reason: str = "ok"
    elapsed_s: float = 0.0
    state: Any = None


@dataclass
class _FakeClient:
    """Records what run_program sends; every command arrives; the machine never stops by itself
    (`stop_after`: the number of stopped() looks after which it reports a latched halt)."""

    sent: list[tuple[str, int]] = field(default_factory=list)
    times: list[list[float]] = field(default_factory=list)  # time_from_start of each trajectory
    points: list[list[tuple[float, ...]]] = field(default_factory=list)  # each trajectory's points
    waits: list[str] = field(default_factory=list)  # what run_program waited for: taken, arrived
    stop_after: int | None = None
    looks: int = 0

    def get(self, key: str) -> Any:
        return None

    def stopped(self, after_ns: int = 0) -> _Result | None:
        self.looks += 1
        if self.stop_after is None or self.looks <= self.stop_after:
            return None
        return _Result(outcome="halted", ok=False, status=11,
                       reason="halted: halt requested (halt service); commands are refused until resume")

    def send_setpoint(self, x: float, y: float, beta: float, feed: float = 0.0) -> int:
        self.sent.append(("setpoint", 1))
        return len(self.sent)

    def send_trajectory(self, points: list[tuple[float, ...]]) -> int:
        self.sent.append(("trajectory", len(points)))
        self.times.append([p[0] for p in points])
        self.points.append(list(points))
        return len(self.sent)

    def wait_result(self, stamp: int, timeout_s: float, *, until_taken: bool = False) -> _Result:
        self.waits.append("taken" if until_taken else "arrived")
        return _Result(outcome="taken", ok=False) if until_taken else _Result()


def test_run_program_sends_arcs_as_trajectories_and_pauses_for_the_user(
        capsys: pytest.CaptureFixture[str]) -> None:
    steps = parse_gcode("G21 G90 F600\nG1 X10\nG2 X20 Y0 I5\nM0\nG64\nG1 X30\nG1 X40\nG61 G1 X50\nM2\n")
    paused: list[int] = []
    client = _FakeClient()
    code, verdict = run_program(client, steps, 60.0,
                                              pause=lambda step: paused.append(step.line))
    out = capsys.readouterr().out
    arc = sum(1 for s in steps if s.line == 3)
    assert code == 0 and "program done" in verdict
    assert client.sent == [("setpoint", 1), ("trajectory", arc), ("trajectory", 3)]
    assert paused == [4]
    assert f"line 3 (G2 X20 Y0 I5) ({arc} arc segments): arrived" in out
    assert "lines 6-8 (blended, 3 moves): arrived" in out


def test_long_blended_runs_go_in_pieces() -> None:
    steps = parse_gcode("G21 G64 F600\n" + "".join(f"G1 X{i % 7}\n" for i in range(1, 4501)))
    assert [len(r) for r in blended_runs(steps)] == [2000, 2000, 500]
    assert [len(r) for r in blended_runs(steps, max_points=1000)] == [1000] * 4 + [500]
    # The program's first piece is small, so that the controller takes it at once.
    assert [len(r) for r in blended_runs(steps, first_points=50)] == [50, 2000, 2000, 450]


def test_a_long_program_streams_a_small_first_piece_with_increasing_times() -> None:
    steps = parse_gcode("G21 G64 F600\n" + "".join(f"G1 X{i % 7}\n" for i in range(1, 3001)))
    client = _FakeClient()
    code, _ = run_program(client, steps, 60.0, verbose=False)
    # Each later piece starts at the last waypoint of the one before (the controller continues
    # the motion through it) and is sent once that one has been taken, not when it has arrived.
    assert code == 0 and client.sent == [("trajectory", 50), ("trajectory", 2001), ("trajectory", 951)]
    assert client.waits == ["taken", "taken", "arrived"]
    for before, after in itertools.pairwise(client.points):
        assert after[0][1:4] == before[-1][1:4]
    for times in client.times:  # a ToolTrajectory's times must increase strictly
        assert times[0] >= 0.0 and all(b > a for a, b in itertools.pairwise(times))


def test_a_run_ended_by_an_exact_stop_or_a_dwell_is_not_continued() -> None:
    steps = parse_gcode("G21 G64 F600\n" + "".join(f"G1 X{i % 7}\n" for i in range(1, 61)) + "G4 P0.01\n"
                        + "".join(f"G1 Y{i % 5}\n" for i in range(1, 61)) + "G61 G1 X1 Y1\nG1 X2 Y2\n")
    client = _FakeClient()
    code, _ = run_program(client, steps, 60.0, verbose=False)
    # The first piece (50) continued by the 10 before the dwell (from the joint: 11), which stops;
    # after the dwell one run of the 60 moves ending at the G61 move, then the last move alone.
    assert code == 0 and client.sent == [("trajectory", 50), ("trajectory", 11), ("trajectory", 61),
                                         ("setpoint", 1)], client.sent
    assert client.waits == ["taken", "arrived", "arrived", "arrived"]


@pytest.mark.parametrize("text", ["", "(only a comment)\n", "%\n(nothing)\n%\n", "G21 G90\nG4 P1\nM2\n"])
def test_a_program_without_motion_is_an_input_error(capsys: pytest.CaptureFixture[str], tmp_path: Path,
                                                     text: str) -> None:
    path = _write(tmp_path, text)
    assert main(["run", str(path)]) == EXIT_INPUT  # before any machine is asked
    assert "has no motion" in capsys.readouterr().err
    code, out = _dry_json(capsys, str(path))
    assert code == EXIT_INPUT and "has no motion" in out["error"]["message"]


def test_pause_waits_for_enter_on_a_terminal_only(monkeypatch: pytest.MonkeyPatch,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    step = parse_gcode("G0 X1\nM0 (check the part)\n")[-1]
    pause_for_user(no_pause=True)(step)
    assert "not waiting (--no-pause)" in capsys.readouterr().out

    class _Stdin:
        def __init__(self, tty: bool) -> None:
            self.tty = tty

        def isatty(self) -> bool:
            return self.tty

    monkeypatch.setattr(sys, "stdin", _Stdin(False))
    pause_for_user(no_pause=False)(step)
    assert "not waiting (standard input is not a terminal)" in capsys.readouterr().out
    prompts: list[str] = []
    monkeypatch.setattr(sys, "stdin", _Stdin(True))
    monkeypatch.setattr("builtins.input", lambda prompt: prompts.append(prompt) or "")
    pause_for_user(no_pause=False)(step)
    assert prompts == ["line 2 (M0 (check the part)): program paused; press Enter to continue "]


def test_controller_limits_come_from_the_controller_parameters() -> None:
    from pkm_controller.machine import load_machine

    limiter, watchdog = controller_limits(load_machine(None).thresholds)
    assert (limiter.max_feed, limiter.default_feed, limiter.max_accel) == (0.2, 0.05, 1.0)
    assert limiter.blend_tolerance == 5e-4 and watchdog.halt_threshold == 0.03


def test_a_refused_waypoint_is_reported_with_its_program_line(capsys: pytest.CaptureFixture[str]) -> None:
    # The controller names the refused waypoint of a trajectory in ControllerState.refused_index
    # (tests/test_controller_intake.py pins that); the runner turns it into the program line.
    steps = parse_gcode("G21 G90 G64 F600\nG1 X10\nG1 X20\nG1 X30\n")

    @dataclass
    class _RefusingClient(_FakeClient):
        def wait_result(self, stamp: int, timeout_s: float, *, until_taken: bool = False) -> _Result:
            return _Result(outcome="refused", ok=False, status=4,
                           reason="waypoint 1: (0.02, 0, 0) is outside the useful workspace",
                           state=SimpleNamespace(refused_index=1))

    code, verdict = run_program(_RefusingClient(), steps, 60.0, verbose=False)
    assert code == 1
    assert verdict == ("line 3 (G1 X20): refused: REFUSED_OUTSIDE_WORKSPACE: "
                       "waypoint 1: (0.02, 0, 0) is outside the useful workspace")


def test_a_halt_during_a_dwell_ends_the_run_at_once_naming_the_line() -> None:
    # Issue 9: a running `./pkm run` did not notice a halt and waited for its timeout. A dwell
    # of 30 s is cut short by a halt seen on the 3rd look (every 20 ms).
    steps = parse_gcode("G21 G90 F600\nG1 X10\nG4 P30\nG1 X20\n")
    client = _FakeClient(stop_after=3)
    t0 = time.monotonic()
    code, verdict = run_program(client, steps, 60.0, verbose=False)
    assert time.monotonic() - t0 < 5.0
    assert code == EXIT_HALTED
    assert verdict.startswith("line 3 (G4 P30): halted: REFUSED_HALTED: halted: halt requested")
    assert client.sent == [("setpoint", 1)]  # the move after the dwell was never sent


def test_a_machine_halted_before_the_run_sends_nothing() -> None:
    client = _FakeClient(stop_after=0)
    code, verdict = run_program(client, parse_gcode("G21 G90 F600\nG1 X10\n"), 60.0, verbose=False)
    assert code == EXIT_HALTED and client.sent == []
    assert verdict.startswith("line 2 (G1 X10): not started: halted: REFUSED_HALTED")


def test_a_stop_on_a_blended_run_names_the_waypoint_it_was_going_to() -> None:
    steps = parse_gcode("G21 G90 G64 F600\nG1 X10\nG1 X20 Y10\nG1 X30 Y10\n")
    start = (0.0, 0.0, 0.0)
    assert step_at(steps, start, (0.005, 0.0, 0.0)).line == 2
    assert step_at(steps, start, (0.015, 0.004, 0.0)).line == 3
    assert step_at(steps, start, (0.029, 0.0101, 0.0)).line == 4

    @dataclass
    class _StateOnTheWay:
        reference_tool: tuple[float, float, float] = (0.015, 0.005, 0.0)
        refused_index: int = -1  # a halt refuses no waypoint

    @dataclass
    class _HaltingClient(_FakeClient):
        def wait_result(self, stamp: int, timeout_s: float, *, until_taken: bool = False) -> _Result:
            return _Result(outcome="halted", ok=False, status=11, state=_StateOnTheWay(),
                           reason="halted: interrupted by the client (Ctrl-C); commands are refused")

    code, verdict = run_program(_HaltingClient(), steps, 60.0, verbose=False)
    assert code == EXIT_HALTED
    assert verdict.startswith("line 3 (G1 X20 Y10): halted: REFUSED_HALTED: halted: interrupted")


@dataclass
class _InterruptibleClient:
    """Stands in for MachineClient in halt_on_interrupt: counts the interrupt calls."""

    commands_sent: int = 0
    interrupts: int = 0
    prepared: list[str] = field(default_factory=list)

    def prepare_service(self, service: str) -> None:
        self.prepared.append(service)

    def interrupt(self, timeout_s: float = 5.0) -> Any:
        self.interrupts += 1

        @dataclass
        class _Response:
            success: bool = True
            message: str = "halted: interrupted by the client (Ctrl-C): decelerating to rest"
        return _Response()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_halts_once_a_command_was_sent_and_exits_interrupted(sig: int) -> None:
    from pkm_controller import errors
    from pkm_controller.cli.api.client import halt_on_interrupt

    stop_signals = (signal.SIGINT, signal.SIGTERM)
    before = {s: signal.getsignal(s) for s in stop_signals}
    try:
        client = _InterruptibleClient(commands_sent=1)
        with halt_on_interrupt(client, "move"):  # type: ignore[arg-type]
            pass
        assert {s: signal.getsignal(s) for s in stop_signals} == before  # no signal: handlers restored
        halted = rf"interrupted \({signal.Signals(sig).name}\): halted"
        with pytest.raises(errors.Interrupted, match=halted), \
                halt_on_interrupt(client, "move"):  # type: ignore[arg-type]
            os.kill(os.getpid(), sig)
            time.sleep(5.0)  # the handler raises at once
        assert client.interrupts == 1 and client.prepared == ["/pkm_controller/interrupt"] * 2
        # Signalled, the process is on its way out: a second signal (timeout(1) sends one) is ignored.
        assert all(signal.getsignal(s) == signal.SIG_IGN for s in stop_signals)
        os.kill(os.getpid(), sig)
        idle = _InterruptibleClient(commands_sent=0)
        with pytest.raises(errors.Interrupted, match="before any command was sent"), \
                halt_on_interrupt(idle, "run"):  # type: ignore[arg-type]
            os.kill(os.getpid(), sig)
            time.sleep(5.0)
        assert idle.interrupts == 0
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
