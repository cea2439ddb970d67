"""A subscriber of every machine stream, as a recorder, `ros2 topic echo` or a viewer is: raw,
with the streams' QoS (reliable), taking every sample as fast as it can. Run by
tests/test_ros_stalled_subscriber.py, which stops and continues it. Every 0.25 s it prints one
JSON line, flushed, until SIGINT/SIGTERM:

    {"t": wall clock at the line, s, "taken": samples taken so far (all streams),
     "state_age_s": t minus the source stamp of the newest controller state taken, s (null
                    before the first)}

so that the test sees whether it gets current samples. The taker decides nothing.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
import time


def main() -> int:
    ended = threading.Event()
    for signum in (signal.SIGTERM, signal.SIGINT):
        signal.signal(signum, lambda *_: ended.set())
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from pkm_controller import conversions, topics
    from pkm_controller.bag import schemas
    from pkm_controller.nodes._realtime import TakenByLoop, never_called

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("pkm_test_stream_taker")
    group = TakenByLoop()
    subscriptions = {spec.name: node.create_subscription(
        schemas.message_class(spec.type), spec.name, never_called, conversions.qos_profile(spec.qos),
        raw=True, callback_group=group) for spec in topics.MACHINE_TOPICS}
    state_topic = topics.CONTROLLER_STATE.name
    taken = 0
    newest_state_ns = 0
    next_line = time.monotonic()
    while not ended.is_set():
        for name, subscription in subscriptions.items():
            with subscription.handle:
                while (result := subscription.handle.take_message(subscription.msg_type, True)) is not None:
                    taken += 1
                    if name == state_topic:
                        newest_state_ns = int(result[1].get("source_timestamp") or 0) or newest_state_ns
        if time.monotonic() >= next_line:
            now = time.time()
            age = now - newest_state_ns * 1e-9 if newest_state_ns else None
            print(json.dumps({"t": now, "taken": taken, "state_age_s": age}), flush=True)
            next_line = time.monotonic() + 0.25
        time.sleep(0.002)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
