"""The machine's real-time path: a loop thread on absolute deadlines that reads, steps, writes.

Measured here (rclpy 7.1.6, 2 cores; README "Benchmarks"): rclpy's executor costs tens of
microseconds per callback and its cost grows with every entity of the node; building a typed
message costs 45-85 us. So, as ros2_control's controller manager does, each node's period is one
loop, not a set of callbacks:
- read: the hot subscriptions (raw CDR) sit in a callback group the executor never executes
  (`TakenByLoop`); the loop takes their samples itself (`take_all`, `take_newest`, a few
  microseconds each) at the start of every period;
- update: the node's ROS-free core, with plain inputs;
- write: the outputs are published as CDR bytes built by `pkm_controller.cdr` (~4 us each).
The executor keeps only what is rare (services, parameters, the 1 Hz diagnostics), so it sleeps.

`ControlLoop` sleeps to absolute deadlines (no drift), reduces its timer slack to 1 us, and runs
under SCHED_FIFO at parameter realtime_priority (default parameters.DEFAULT_REALTIME_PRIORITY, 50;
0 = off; where the system refuses it, without root or CAP_SYS_NICE, it says so once and runs
unprioritised).
Measured here under load (README "Benchmarks"): SCHED_FIFO is what keeps the period error p99
below 0.5 ms when other jobs share the 2 cores. Linux's RT throttling (sched_rt_runtime_us) still
leaves 5 % of each core to the other threads, so a runaway loop cannot lock the machine up.
Periods that could not be kept are skipped, not run in a burst: the cores catch up in limiter time
(see controller_core).
"""

from __future__ import annotations

import contextlib
import ctypes
import math
import os
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import Any

from rclpy.callback_groups import CallbackGroup

_PR_SET_TIMERSLACK = 29
_TIMER_SLACK_NS = 1000


class TakenByLoop(CallbackGroup):
    """A callback group the executor never executes: the loop thread takes its samples."""

    def can_execute(self, entity: Any) -> bool:
        return False

    def beginning_execution(self, entity: Any) -> bool:
        return False

    def ending_execution(self, entity: Any) -> None:
        pass


def never_called(*_: Any) -> None:
    """Callback of the subscriptions taken by the loop (the executor never runs it)."""


def take_all(subscription: Any, limit: int = 100_000) -> list[bytes]:
    """Every sample waiting in a raw subscription, oldest first (at most limit)."""
    handle = subscription.handle
    out: list[bytes] = []
    with handle:
        while len(out) < limit:
            result = handle.take_message(subscription.msg_type, True)
            if result is None:
                break
            out.append(result[0])
    return out


def take_each(subscription: Any, sink: Callable[[bytes, dict[str, Any]], None]) -> int:
    """Hand every sample waiting in a raw subscription to sink(data, message info), oldest first;
    returns how many (the recorder's and the live view's drain: no list is built)."""
    handle = subscription.handle
    taken = 0
    with handle:
        while True:
            result = handle.take_message(subscription.msg_type, True)
            if result is None:
                return taken
            sink(*result)
            taken += 1


def take_newest(subscription: Any) -> bytes | None:
    """The newest waiting sample of a raw subscription (older ones are discarded), or None."""
    handle = subscription.handle
    newest = None
    with handle:
        while True:
            result = handle.take_message(subscription.msg_type, True)
            if result is None:
                return newest
            newest = result[0]


HELPER_PRIORITY_OFFSET = 10
"""The process's other threads (the executor's, the middleware's) run SCHED_FIFO this much below
the loop: the loop needs the GIL and the middleware's locks that they hold for moments, and on a
loaded host a normally scheduled holder was preempted for up to 335 ms (priority inversion,
measured at 1 kHz under a load average of 7)."""


UNPRIORITISED_THREAD_PREFIXES = ("dds.asyn.",)
"""Threads left at normal scheduling (their names as Fast DDS sets them): the flow controller's
sender thread. It sends the repairs a reliable subscriber asks for when it fell behind or was
stopped (a SIGSTOPped `ros2 topic echo`, a starved viewer), and when it cannot lock the writer or
deliver, it tries again without sleeping (Fast DDS 2.14's FlowControllerImpl::run). Under
SCHED_FIFO those loops, one per machine process, kept the host's two cores and starved the very
subscriber they waited for: a subscriber of every stream stopped for 4 s left the three machine
processes' sender threads at 18-30 % of a core each and the host at 194-204 % after it was
continued; stopped for 8 s beside the live view, supervision stopped the machine (2 of 2)."""


def prioritise_threads(priority: int, logger: Any) -> None:
    """SCHED_FIFO at `priority` for every thread of this process that exists now (threads they
    start later inherit it), but those of UNPRIORITISED_THREAD_PREFIXES; logs once and does
    nothing when the system refuses."""
    if priority <= 0:
        return
    try:
        for tid in (int(t) for t in os.listdir("/proc/self/task")):
            if _thread_name(tid).startswith(UNPRIORITISED_THREAD_PREFIXES):
                continue
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError, ValueError) as error:
        logger.warning(f"SCHED_FIFO {priority} for the process's threads refused ({error})")


def _thread_name(tid: int) -> str:
    try:
        with open(f"/proc/self/task/{tid}/comm", encoding="utf-8") as comm:
            return comm.read().strip()
    except OSError:  # the thread has ended
        return ""


class LoopStats:
    """Timing of the loop: periods run, periods skipped, lateness (s), step duration (s), and
    the most CPU one period's steps used (s, the loop thread's CPU time: what the steps did,
    without the time the host or other threads took the core away)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.periods = 0
        self.skipped = 0
        self.overruns = 0  # steps that took longer than one period
        self.max_late_s = 0.0
        self.max_step_s = 0.0
        self.max_step_cpu_s = 0.0
        self.step_s_sum = 0.0
        self.errors = 0

    def mean_step_s(self) -> float:
        return self.step_s_sum / self.periods if self.periods else math.nan


class ControlLoop:
    """Runs steps(now_ns) every period_s on absolute deadlines in its own thread.

    now_ns is the ROS time of the period (the system clock, what the header stamps use)."""

    def __init__(self, period_s: float, steps: Sequence[Callable[[int], None]], *, name: str,
                 logger: Any, realtime_priority: int = 0) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"loop period must be > 0 s, got {period_s}")
        self.period_s = period_s
        self.steps = list(steps)
        self.name = name
        self.logger = logger
        self.realtime_priority = int(realtime_priority)
        self.stats = LoopStats(period_s)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> bool:
        """Stop after the current period; returns True once the thread has ended, False when it
        is still running after timeout_s (the caller must then not destroy what it uses)."""
        self._stop.set()
        if self._thread is threading.current_thread():
            return False
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _prepare_thread(self) -> None:
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_TIMERSLACK, _TIMER_SLACK_NS, 0, 0, 0)
        if self.realtime_priority > 0:
            try:
                os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO,
                                      os.sched_param(self.realtime_priority))
                self.logger.info(f"{self.name}: SCHED_FIFO priority {self.realtime_priority}")
            except (OSError, AttributeError) as error:
                self.logger.warning(f"{self.name}: SCHED_FIFO refused ({error}); running unprioritised")

    def _run(self) -> None:
        self._prepare_thread()
        period_ns = round(self.period_s * 1e9)
        stats = self.stats
        deadline = time.monotonic_ns() + period_ns
        last_error_log = -math.inf
        while not self._stop.is_set():
            delay = deadline - time.monotonic_ns()
            if delay > 0:
                time.sleep(delay * 1e-9)
            woke = time.monotonic_ns()
            late = woke - deadline
            if late > period_ns:
                # Descheduled past a whole period: skip the missed deadlines instead of running
                # them back to back (the cores catch up in their own time).
                missed = late // period_ns
                stats.skipped += missed
                deadline += missed * period_ns
            stats.max_late_s = max(stats.max_late_s, late * 1e-9)
            now_ns = time.time_ns()
            cpu_before = time.thread_time_ns()
            for step in self.steps:
                try:
                    step(now_ns)
                except Exception:
                    stats.errors += 1
                    if time.monotonic() - last_error_log > 1.0:
                        last_error_log = time.monotonic()
                        self.logger.error(f"{self.name}: step failed:\n{traceback.format_exc()}")
            took = time.monotonic_ns() - woke
            stats.max_step_cpu_s = max(stats.max_step_cpu_s, (time.thread_time_ns() - cpu_before) * 1e-9)
            stats.periods += 1
            stats.step_s_sum += took * 1e-9
            stats.max_step_s = max(stats.max_step_s, took * 1e-9)
            if took > period_ns:
                stats.overruns += 1
            deadline += period_ns


# --- samples with their publisher (who may command the plant) ---------------------------------

class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _SerializedMessage(ctypes.Structure):  # rcutils_uint8_array_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):  # rmw_gid_t (Jazzy: RMW_GID_STORAGE_SIZE 16)
    _fields_ = [("implementation_identifier", ctypes.c_char_p), ("data", ctypes.c_uint8 * 16)]


class _MessageInfo(ctypes.Structure):  # rmw_message_info_t
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64), ("publisher_gid", _Gid),
                ("from_intra_process", ctypes.c_bool)]


_RCL_RET_OK = 0
_SERIALIZED_CAPACITY = 4096


def _load_rcl() -> tuple[Any, Any] | None:
    try:
        rcl = ctypes.CDLL("librcl.so")
        rcutils = ctypes.CDLL("librcutils.so")
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [ctypes.POINTER(_SerializedMessage), ctypes.c_size_t,
                                                     ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_SerializedMessage)]
        rcl.rcl_take_serialized_message.argtypes = [ctypes.c_void_p, ctypes.POINTER(_SerializedMessage),
                                                    ctypes.POINTER(_MessageInfo), ctypes.c_void_p]
        return rcl, rcutils
    except (OSError, AttributeError):
        return None


class PublisherTake:
    """Takes the samples of a raw subscription with the GID of the publisher of each, which
    rclpy 7.1.6's take_message does not give (its message info has timestamps and sequence
    numbers only): rcl_take_serialized_message through ctypes on the subscription's rcl handle,
    the call rclpy makes itself for a raw take. The GID is the one the graph shows as the
    publisher's endpoint_gid (get_publishers_info_by_topic). Where librcl cannot be loaded
    (`available` False) it falls back to rclpy's take and gives None for the GID."""

    def __init__(self, subscription: Any) -> None:
        self.subscription = subscription
        self._libs = _load_rcl()
        self._message = _SerializedMessage()
        self._info = _MessageInfo()
        if self._libs is not None:
            allocator = self._libs[1].rcutils_get_default_allocator()
            if self._libs[1].rcutils_uint8_array_init(ctypes.byref(self._message), _SERIALIZED_CAPACITY,
                                                      ctypes.byref(allocator)) != _RCL_RET_OK:
                self._libs = None

    @property
    def available(self) -> bool:
        return self._libs is not None

    def take_all(self, limit: int = 100_000) -> list[tuple[bytes, bytes | None]]:
        """Every waiting sample, oldest first (at most limit), each with its publisher's GID."""
        if self._libs is None:
            return [(data, None) for data in take_all(self.subscription, limit)]
        rcl = self._libs[0]
        handle = self.subscription.handle
        message, info = self._message, self._info
        out: list[tuple[bytes, bytes | None]] = []
        with handle:
            pointer = handle.pointer
            while len(out) < limit:
                if rcl.rcl_take_serialized_message(pointer, ctypes.byref(message), ctypes.byref(info),
                                                   None) != _RCL_RET_OK:
                    break  # RCL_RET_SUBSCRIPTION_TAKE_FAILED: nothing left (or an error: next period)
                out.append((ctypes.string_at(message.buffer, message.buffer_length),
                            bytes(info.publisher_gid.data)))
        return out

    def close(self) -> None:
        """Free the take buffer (before the node is destroyed)."""
        if self._libs is not None:
            self._libs[1].rcutils_uint8_array_fini(ctypes.byref(self._message))
            self._libs = None


def graph_endpoints(node: Any, topic: str) -> list[Any]:
    """The publishers of `topic` as plant_core.Endpoint (fully qualified node name, GID), leaving
    out those whose node the graph does not know yet (rmw names them _NODE_NAME_UNKNOWN_ until
    the node's discovery data arrives; the next check sees them)."""
    from pkm_controller.plant_core import Endpoint

    out = []
    for info in node.get_publishers_info_by_topic(topic):
        if info.node_name.startswith("_NODE_NAME_UNKNOWN_"):
            continue
        out.append(Endpoint(f"{info.node_namespace.rstrip('/')}/{info.node_name}", bytes(info.endpoint_gid)))
    return out


class BackgroundTake:
    """Takes the samples of a raw subscription in a thread of its own; the control loop drains
    what it took (`drain`). For messages whose take is longer than a period: a 4 MB
    ToolTrajectory (100 000 waypoints) took 2.2-5.6 ms to take here, and in the loop thread that
    was the one period longer than 2 x nominal of each big intake (4.6-6.1 ms, bench_big_inputs
    --live). The take goes through `PublisherTake` (rcl_take_serialized_message by ctypes, which
    releases the GIL while rcl copies the sample), so the loop runs on meanwhile; only the copy
    into Python bytes holds the GIL (about 0.5 ms for 4 MB).

    Samples keep their arrival order. With the node's `context`, the thread sleeps in rcl_wait on
    the subscription (the GIL released) until a sample comes, at most wait_s (s) at a time, so a
    sample is taken as it arrives and an idle subscription costs nothing; polling every 2 ms
    instead cost the controller about 5 % of a core at rest (py-spy, per-thread /proc). Without a
    context, or when rclpy's wait set cannot be used (its context shut down), it polls every
    poll_s (s). start() after the node is made; stop() before the subscription is destroyed (it
    joins the thread, then frees the take buffer)."""

    def __init__(self, subscription: Any, name: str, context: Any = None, poll_s: float = 0.002,
                 wait_s: float = 0.1) -> None:
        self._subscription = subscription
        self._take = PublisherTake(subscription)
        self._context = context
        self._poll_s = poll_s
        self._wait_ns = round(wait_s * 1e9)
        self._taken: list[bytes] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)

    def start(self) -> None:
        self._thread.start()

    def drain(self, limit: int) -> list[bytes]:
        """The oldest samples taken so far, at most limit (the rest stay for the next call)."""
        if not self._taken:  # the usual period: nothing to copy, no lock to take
            return []
        with self._lock:
            out, self._taken = self._taken[:limit], self._taken[limit:]
        return out

    def _run(self) -> None:
        wait_set = self._new_wait_set()
        # A wait that found nothing to take is followed by one poll_s sleep before the next
        # wait: a subscription reported ready with nothing to take can then not make this
        # SCHED_FIFO thread loop without sleeping.
        waited_in_vain = False
        while not self._stop.is_set():
            taken = self._take.take_all(16)
            if taken:
                with self._lock:
                    self._taken.extend(data for data, _gid in taken)
                waited_in_vain = False
            elif wait_set is not None and not waited_in_vain and self._wait_for_sample(wait_set):
                waited_in_vain = True
            else:
                self._stop.wait(self._poll_s)
                waited_in_vain = False

    def _new_wait_set(self) -> Any:
        if self._context is None:
            return None
        try:
            from rclpy.impl.implementation_singleton import rclpy_implementation

            with self._context.handle:
                return rclpy_implementation.WaitSet(1, 0, 0, 0, 0, 0, self._context.handle)
        except Exception:  # rclpy without it, or a context already shut down: poll
            return None

    def _wait_for_sample(self, wait_set: Any) -> bool:
        """Sleep until the subscription has a sample or wait_ns pass; False when the wait set
        cannot be used (the context or the subscription is being destroyed)."""
        try:
            with self._subscription.handle, self._context.handle:
                wait_set.clear_entities()
                wait_set.add_subscription(self._subscription.handle)
                wait_set.wait(self._wait_ns)
            return True
        except Exception:
            return False

    def stop(self, timeout_s: float = 2.0) -> bool:
        """Stop and join the thread, then free the take buffer; False if it did not stop in time
        (the buffer is then left allocated: the thread may still be inside a take)."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout_s)
        if self._thread.is_alive():
            return False
        self._take.close()
        return True
