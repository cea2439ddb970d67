"""A subscriber of every machine stream in a process of its own, for tests that stop and continue
it (what Ctrl-Z and `fg` do to `ros2 topic echo`): every 0.1 s it prints one JSON line with the
number of joint states it has received so far. Runs until killed."""

from __future__ import annotations

import json
import sys
import time

from pkm_controller.machine_client import MachineClient


def main() -> int:
    with MachineClient("stream_taker", streams=MachineClient.ALL_STREAMS) as client:
        if not client.wait_ready(30.0):
            print(json.dumps({"ready": False}), flush=True)
            return 1
        print(json.dumps({"ready": True}), flush=True)
        while True:
            time.sleep(0.1)
            received = len(client.since("joints", 0.0))  # a bounded history: a short test's worth
            print(json.dumps({"t": time.monotonic(), "joints": received}), flush=True)


if __name__ == "__main__":
    sys.exit(main())
