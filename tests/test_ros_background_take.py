"""nodes/_realtime.BackgroundTake on a real rclpy subscription (this process, the test's domain):
with the node's context it sleeps in rcl_wait until a sample comes instead of polling every 2 ms
(which cost the controller about 5 % of a core at rest), and it still takes every sample in order."""

from __future__ import annotations

import contextlib
import time

import pytest

from conftest import wait_for

pytestmark = [pytest.mark.ros]


@pytest.fixture
def node():
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context)
    made = rclpy.create_node("pkm_test_background_take", context=context)
    yield made
    made.destroy_node()
    rclpy.try_shutdown(context=context)


@contextlib.contextmanager
def _running_take(node, with_context: bool):
    """A started BackgroundTake on a raw subscription of node, and the times of its take calls
    (a spy on the real object: the take itself still runs); stopped, and asserted stopped, after."""
    from std_msgs.msg import String

    from pkm_controller.nodes._realtime import BackgroundTake, TakenByLoop, never_called

    subscription = node.create_subscription(String, "/pkm_test_background_take", never_called, 100,
                                            raw=True, callback_group=TakenByLoop())
    take = BackgroundTake(subscription, "test take", context=node.context if with_context else None)
    calls: list[float] = []
    inner = take._take.take_all

    def counting(limit: int = 100_000):
        calls.append(time.monotonic())
        return inner(limit)

    take._take.take_all = counting
    take.start()
    try:
        yield take, calls
    finally:
        assert take.stop()


def test_with_the_context_an_idle_take_sleeps_and_a_sample_is_taken_as_it_comes(node):
    from std_msgs.msg import String

    with _running_take(node, with_context=True) as (take, calls):
        time.sleep(1.0)
        idle_calls = len(calls)
        # Polling every 2 ms would be about 500 takes in that second; waits of 0.1 s about 20.
        assert 2 <= idle_calls <= 60, idle_calls
        publisher = node.create_publisher(String, "/pkm_test_background_take", 100)
        assert wait_for(lambda: publisher.get_subscription_count() == 1, 10.0)
        sent = [f"sample {i}" for i in range(20)]
        for text in sent:
            publisher.publish(String(data=text))
        got: list[bytes] = []
        assert wait_for(lambda: got.extend(take.drain(100)) or len(got) == len(sent), 10.0), got
        # Raw CDR of a String: 4-byte header, 4-byte length, the text and its NUL.
        assert [data[8:-1].decode() for data in got] == sent


def test_without_a_context_it_polls(node):
    with _running_take(node, with_context=False) as (_take, calls):
        time.sleep(0.5)
    assert len(calls) > 60, len(calls)  # every 2 ms: about 250 in 0.5 s, fewer on a loaded host
