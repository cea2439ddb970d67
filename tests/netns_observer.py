"""Observer of the machine from inside one network namespace (run there by tests/test_netns.py with
`ip netns exec`): follows /joint_states and/or the controller state with deep subscriptions and prints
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
import threading
import time

from pkm_controller import topics
from pkm_controller.conversions import time_to_ns

DEPTH = 5000
"""Samples a subscription keeps until they are taken (10 s at 500 Hz): a starved observer on a
loaded host reads them late instead of losing them (MachineClient's streams keep the last few)."""


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--name", default="pkm_netns_observer")
    parser.add_argument("--window", type=float, default=0.1, help="s")
    parser.add_argument("--streams", default="state,joints", help="MachineClient streams, comma-separated")
    args = parser.parse_args()
    stop: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: stop.append(signum))
    import rclpy
    from pkm_interfaces.msg import ControllerState
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node(args.name, context=context)
    lock = threading.Lock()
    received: dict[str, list] = {"joints": [], "state": []}

    def store(key: str):
        def callback(msg) -> None:
            with lock:
                received[key].append(msg)
        return callback

    qos = QoSProfile(depth=DEPTH, reliability=ReliabilityPolicy.BEST_EFFORT)
    wanted = args.streams.split(",")
    if "joints" in wanted:
        node.create_subscription(JointState, topics.JOINT_STATES.name, store("joints"), qos)
    if "state" in wanted:
        node.create_subscription(ControllerState, topics.CONTROLLER_STATE.name, store("state"), qos)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=lambda: _spin(executor, context), daemon=True)
    spinner.start()
    last_state: tuple[object, ...] | None = None
    try:
        while not stop:
            time.sleep(args.window)
            with lock:
                joints, states = received["joints"], received["state"]
                received["joints"], received["state"] = [], []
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
            print(json.dumps({"t": time.monotonic(), "joints": samples, "states": changes}), flush=True)
    finally:
        rclpy.try_shutdown(context=context)
        spinner.join(2.0)
    return 0


def _spin(executor, context) -> None:
    try:
        while context.ok():
            executor.spin_once(timeout_sec=0.05)
    except Exception:  # the shutdown in main() ends the spin
        pass


if __name__ == "__main__":
    sys.exit(main())
