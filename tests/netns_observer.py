"""Observer of the machine from inside one network namespace (run there by tests/test_netns.py with
`ip netns exec`): follows /joint_states and/or /pkm/controller_state with a MachineClient and prints
one JSON line per window (default 0.1 s) to stdout, flushed, until SIGINT/SIGTERM:

    {"t": CLOCK_MONOTONIC at the window's end, s,
     "joints": [[header stamp s, rho1, rho2, rho3, largest |velocity| m/s], ...] every sample,
     "states": [[header stamp s, mode, status, reason, arrived, last_command_stamp s], ...] the
               first state of the window and every one whose mode, status, reason or arrival
               differs from the one before}

Times are header stamps (the system clock, one clock for every namespace of one machine), so
that a late observer on a loaded host does not shift what it saw. The observer decides nothing.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import time

from pkm_controller.conversions import time_to_ns
from pkm_controller.machine_client import MachineClient


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--name", default="pkm_netns_observer")
    parser.add_argument("--window", type=float, default=0.1, help="s")
    parser.add_argument("--streams", default="state,joints", help="MachineClient streams, comma-separated")
    args = parser.parse_args()
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    client = MachineClient(args.name, history=4000, streams=tuple(args.streams.split(",")))
    t0 = time.monotonic()
    last_state: tuple[object, ...] | None = None
    try:
        while not stop:
            time.sleep(args.window)
            t1 = time.monotonic()
            joints = client.since("joints", t0)
            states = client.since("state", t0)
            t0 = t1
            samples = [[1e-9 * time_to_ns(m.header.stamp), *map(float, m.position),
                        max((abs(v) for v in m.velocity if math.isfinite(v)), default=0.0)]
                       for m in joints if len(m.position) == 3]
            changes: list[list[object]] = []
            for index, s in enumerate(states):
                key = (int(s.mode), int(s.status), str(s.reason), bool(s.arrived))
                if index == 0 or key != last_state:
                    changes.append([1e-9 * time_to_ns(s.header.stamp), *key,
                                    1e-9 * time_to_ns(s.last_command_stamp)])
                last_state = key
            print(json.dumps({"t": t1, "joints": samples, "states": changes}), flush=True)
    finally:
        client.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
