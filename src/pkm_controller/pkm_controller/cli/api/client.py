"""The verbs' side of the running machine: connect, wait for it, report a move or a service call."""

from __future__ import annotations

import contextlib
import signal
import sys
from collections.abc import Iterator
from types import FrameType
from typing import TYPE_CHECKING, Any

from pkm_controller import errors, topics
from pkm_controller.cli.api.exit_codes import EXIT_HALTED, EXIT_NOT_OK, EXIT_OK
from pkm_controller.safety import CommandStatus

if TYPE_CHECKING:
    from pkm_controller.machine_client import MachineClient, MoveResult


def connect(name: str, streams: tuple[str, ...] | None = None, aggregated: bool = False) -> MachineClient:
    """A MachineClient whose ROS node is called `name`. streams = None subscribes to every stream
    (watch), ("state",) to the controller state only (move, run, demo: what they follow, and
    nothing more to process), () to none (halt, enable, reset: services only). aggregated: also
    follow /diagnostics_agg. Raises RosEnvironmentError when rclpy or pkm_interfaces is missing."""
    try:
        from pkm_controller.machine_client import MachineClient
    except ImportError as error:  # no rclpy or no pkm_interfaces build
        raise errors.RosEnvironmentError(f"ROS environment missing: {error}") from None
    if streams is None:
        return MachineClient(name, aggregated=aggregated)
    return MachineClient(name, streams=streams, aggregated=aggregated)


MACHINE_WAIT_S = 30.0
"""How long a verb that drives the machine waits for its first controller state (s) unless its
own timeout says otherwise: a fresh client on a loaded 2-core host, where the machine's loops run
SCHED_FIFO, took more than 10 s to discover the controller (`ros2 action send_goal` waits for
its server without a bound; we bound it, and say that we wait)."""
WAITING_NOTE_AFTER_S = 2.0
"""After this long without a controller state (s) the verb says on stderr that it is waiting."""


def wait_for_machine(client: MachineClient, timeout_s: float = MACHINE_WAIT_S) -> None:
    """Wait up to timeout_s (s) for the first controller state, saying so on stderr after
    WAITING_NOTE_AFTER_S; CommandTimeout if none comes."""
    first_wait_s = min(WAITING_NOTE_AFTER_S, timeout_s)
    if client.wait_ready(first_wait_s, keys=("state",)):
        return
    print(f"pkm: waiting for the machine's controller state (up to {timeout_s:g} s)...",
          file=sys.stderr, flush=True)
    if not client.wait_ready(timeout_s - first_wait_s, keys=("state",)):
        raise errors.CommandTimeout(
            f"no controller state within {timeout_s:g} s: is the machine up (./pkm up)?")


def print_move_result(result: MoveResult, what: str) -> int:
    """Print the outcome of one command (`what` names it) and return the exit code: 0 on arrival
    (with the pose in m, m, rad, the time in s, the largest joint error in m), otherwise the
    status and the controller's reason with the code of `result_exit_code`; a timeout raises
    CommandTimeout."""
    state = result.state
    if result.outcome == "arrived":
        pose = ", ".join(f"{v:.6f}" for v in state.feedback_tool)
        err = max(abs(float(v)) for v in state.error_positions)
        print(f"{what}: arrived at ({pose}) (m, m, rad) in {result.elapsed_s:.2f} s; "
              f"max joint error {err:.2e} m")
        return EXIT_OK
    if result.outcome == "timeout":
        raise errors.CommandTimeout(f"{what}: no arrival within the timeout ({result.reason})")
    print(f"{what}: {result.outcome}: {CommandStatus.label_of(result.status)}: {result.reason}")
    return result_exit_code(result)


def result_exit_code(result: MoveResult) -> int:
    """0 on arrival; EXIT_HALTED when the machine stopped the command (a fault, or a halt:
    latched, or the watchdog's near the band); 1 on any other outcome (a refusal)."""
    if result.outcome == "arrived":
        return EXIT_OK
    return EXIT_HALTED if result.outcome in ("halted", "fault") else EXIT_NOT_OK


class _Signalled(BaseException):
    """Raised by the signal handler of `halt_on_interrupt` (a BaseException, as KeyboardInterrupt
    is, so that no `except Exception` on the way swallows it)."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.name = name


INTERRUPT_HALT_TIMEOUT_S = 5.0
"""How long (s) an interrupted client waits for the controller to confirm its halt."""


@contextlib.contextmanager
def halt_on_interrupt(client: MachineClient, what: str) -> Iterator[None]:
    """SIGINT (Ctrl-C) or SIGTERM while the block runs: if this client has sent a command, halt
    the machine through the controller's interrupt service (reason "interrupted by the client
    (Ctrl-C)", latched until `./pkm resume`), then raise errors.Interrupted (EXIT_INTERRUPTED).
    Further signals are ignored while the halt is requested, so that a second Ctrl-C cannot
    stop the halt itself; the call is bounded by INTERRUPT_HALT_TIMEOUT_S."""
    def on_signal(signum: int, frame: FrameType | None) -> None:
        for sig in signals:  # first: a second signal (timeout(1) forwards one) must not cut the halt
            signal.signal(sig, signal.SIG_IGN)
        raise _Signalled(signal.Signals(signum).name)

    signals = (signal.SIGINT, signal.SIGTERM)
    client.prepare_service(topics.CONTROLLER_INTERRUPT[0])  # discovered now, not at Ctrl-C
    previous = {sig: signal.signal(sig, on_signal) for sig in signals}
    interrupted = False
    try:
        yield
    except (_Signalled, KeyboardInterrupt) as interrupt:
        interrupted = True
        for sig in signals:
            signal.signal(sig, signal.SIG_IGN)
        name = interrupt.name if isinstance(interrupt, _Signalled) else "SIGINT"
        if not client.commands_sent:
            raise errors.Interrupted(f"{what}: interrupted ({name}) before any command was sent") from None
        print(f"{what}: interrupted ({name}): halting the machine", file=sys.stderr, flush=True)
        response = client.interrupt(INTERRUPT_HALT_TIMEOUT_S)
        if response is None:
            raise errors.Interrupted(
                f"{what}: interrupted ({name}); the controller did not confirm the halt within "
                f"{INTERRUPT_HALT_TIMEOUT_S:g} s: run ./pkm halt") from None
        raise errors.Interrupted(f"{what}: interrupted ({name}): {response.message}") from None
    finally:
        if not interrupted:  # once signalled the process is on its way out: further ones stay ignored
            for sig, handler in previous.items():
                signal.signal(sig, handler)


def print_service_result(what: str, response: Any) -> int:
    """Print a service's answer (halt, enable, reset) and return 0 when it succeeded, else 1;
    None (no answer) raises CommandTimeout."""
    if response is None:
        raise errors.CommandTimeout(f"{what}: service not available (is the machine up?)")
    print(f"{what}: {'ok' if response.success else 'refused'}: {response.message}")
    return 0 if response.success else 1
