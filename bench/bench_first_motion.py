"""Time to first motion of `./pkm run` as a user runs the machine, beside its floor in the same run.

Brings up the machine (recorder on; with `--foxglove` also the live view and a Foxglove protocol
client decoding every channel), plus an observer process taking every sample of every stream raw
(bench_ros's), and then, `--runs` times, alternately:
- `./pkm run BIG`: a `--lines`-line CAM-like G64 program (bench_part_program.cam_program: G1
  moves and quarter arcs; 100 000 lines expand into about 220 000 points), every point of which
  is checked before the first move;
- `./pkm run TINY`: a one-line program (G1 to 1 mm from the centre): the floor, what any
  `./pkm run` costs before it moves (interpreter start, imports, DDS discovery, one command).
Each run is stopped with Ctrl-C a few seconds after it started (a latched halt), then `./pkm
resume` and `./pkm move` back to the centre, where both programs are parsed from.

First motion is read from the bag afterwards (no probe in the measured window): the first
/pkm_controller/controller_state the recorder logged after the run's start with mode SETPOINT or
TRAJECTORY (the controller follows the program's first piece). CPU: user + system seconds of the
`./pkm run` process for its whole life (it is stopped a fixed time after it starts).

Run: `source scripts/env.sh && python bench/bench_first_motion.py [--runs 5] [--lines 100000]
[--foxglove] [--json]`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_part_program import cam_program
from bench_ros import (  # sets this run's ROS_DOMAIN_ID and LOCALHOST discovery
    OBSERVER_ROLE,
    _free_port,
    _spawn_role,
    start_foxglove_client,
)

ROOT = Path(__file__).resolve().parents[1]
PKM = str(ROOT / "pkm")
RUN_WATCH_S = 7.0
"""How long each `./pkm run` is left running before Ctrl-C (s): longer than any first motion seen."""


def _run_once(program: Path) -> dict[str, Any]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0_ns = time.time_ns()
    run = subprocess.Popen([PKM, "run", str(program), "--timeout", "600"], stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    time.sleep(RUN_WATCH_S)
    run.send_signal(signal.SIGINT)
    hung = False
    try:
        out, _ = run.communicate(timeout=60)
    except subprocess.TimeoutExpired:  # Ctrl-C did not end it: a finding, recorded as such
        hung = True
        run.kill()
        out, _ = run.communicate()
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    subprocess.run([PKM, "resume"], capture_output=True, timeout=60)
    subprocess.run([PKM, "move", "0", "0", "0"], capture_output=True, timeout=120)
    return {"program": program.stem, "t0_ns": t0_ns, "cpu_s": cpu, "exit": run.returncode,
            "hung_after_ctrl_c": hung, "output_tail": out.strip()[-160:]}


def _first_motions(bag: str, runs: list[dict[str, Any]]) -> None:
    from pkm_controller import cdr, topics
    from pkm_controller.bag.reader import read_bag

    raw, _ = read_bag(bag, {topics.CONTROLLER_STATE.name})
    states = [(m.log_time, cdr.decode_controller_state(m.data)) for m in raw]
    for run in runs:
        # Only inside the run's own window: after its Ctrl-C the benchmark's `./pkm move` back to
        # the centre is SETPOINT mode too, and a run that never moved took that move's time.
        window_end_ns = run["t0_ns"] + round(RUN_WATCH_S * 1e9)
        first = next(((t, s.stamp_ns) for t, s in states
                      if run["t0_ns"] < t < window_end_ns and s.mode in (2, 3)), None)
        run["first_motion_s"] = None if first is None else (first[0] - run["t0_ns"]) * 1e-9
        # The controller's own stamp on that state: the recorder's log time can lag it when the
        # recorder is short of CPU.
        run["first_motion_stamp_s"] = None if first is None else (first[1] - run["t0_ns"]) * 1e-9


def main() -> int:
    from pkm_controller.launcher import Launcher, LaunchOptions

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="runs of each program, alternated")
    parser.add_argument("--lines", type=int, default=100_000)
    parser.add_argument("--foxglove", action="store_true",
                        help="also the live view and a Foxglove client on every channel")
    parser.add_argument("--single-process", action="store_true",
                        help="controller, watchdog and plant in one process (./pkm up --single-process)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        big, tiny = Path(tmp) / "big.ngc", Path(tmp) / "tiny.ngc"
        big.write_text(cam_program(args.lines), encoding="utf-8")
        tiny.write_text("G21 G90 G1 X1 Y0 F3000\n", encoding="utf-8")
        bag = str(Path(tmp) / "first_motion.mcap")
        launcher = Launcher(LaunchOptions(run_name="first_motion", bag_path=bag, quiet=True,
                                          foxglove=args.foxglove, single_process=args.single_process,
                                          foxglove_port=_free_port() if args.foxglove else 0))
        launcher.start()
        observer_out = str(Path(tmp) / "observer.json")
        observer = viewer = None
        runs: list[dict[str, Any]] = []
        try:
            launcher.wait_ready(40.0)
            observer = _spawn_role(OBSERVER_ROLE, "3600", observer_out)
            if args.foxglove:
                assert launcher.viewer_address is not None
                viewer = start_foxglove_client(launcher.viewer_address, output=subprocess.DEVNULL)
            time.sleep(4.0)  # the observer and the viewer have subscribed
            subprocess.run([PKM, "move", "0", "0", "0"], capture_output=True, timeout=120)
            for _ in range(args.runs):
                runs.append(_run_once(big))
                runs.append(_run_once(tiny))
        finally:
            if viewer is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(viewer.pid, signal.SIGINT)
                viewer.wait(20)
            if observer is not None:
                Path(observer_out + ".stop").touch()
                observer.wait(60)
            launcher.stop()
        _first_motions(bag, runs)

    def summary(name: str) -> dict[str, Any]:
        mine = [r for r in runs if r["program"] == name]
        times = [r["first_motion_s"] for r in mine if r["first_motion_s"] is not None]
        return {"runs": len(mine), "moved": len(times),
                "hung_after_ctrl_c": sum(1 for r in mine if r["hung_after_ctrl_c"]),
                "first_motion_s": sorted(round(t, 2) for t in times),
                "median_s": statistics.median(times) if times else None,
                "median_by_controller_stamp_s": statistics.median(
                    r["first_motion_stamp_s"] for r in mine if r["first_motion_stamp_s"] is not None)
                if times else None,
                "cpu_s_median": statistics.median(r["cpu_s"] for r in mine)}

    result = {"load_average": os.getloadavg(), "lines": args.lines, "viewer": args.foxglove,
              "single_process": args.single_process,
              "big": summary("big"), "floor (one-line program)": summary("tiny"),
              "runs": [{k: v for k, v in r.items() if k != "t0_ns"} for r in runs]}
    print(json.dumps(result) if args.json else json.dumps({k: v for k, v in result.items() if k != "runs"},
                                                          indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
