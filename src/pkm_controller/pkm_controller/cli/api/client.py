"""The verbs' side of the running machine: connect, wait for it, report a move or a service call."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from pkm_controller import errors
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


def wait_for_machine(client: MachineClient, timeout_s: float) -> None:
    """Wait up to timeout_s (s) for the first controller state; CommandTimeout if none comes."""
    if not client.wait_ready(timeout_s, keys=("state",)):
        raise errors.CommandTimeout(
            f"no controller state within {timeout_s:g} s: is the machine up (./pkm up)?")


def print_move_result(result: MoveResult, what: str) -> int:
    """Print the outcome of one command (`what` names it) and return the exit code: 0 on arrival
    (with the pose in m, m, rad, the time in s, the largest joint error in m), 1 on a refusal, a
    halt or a fault (with the status and the controller's reason); a timeout raises CommandTimeout."""
    state = result.state
    if result.outcome == "arrived":
        pose = ", ".join(f"{v:.6f}" for v in state.feedback_tool)
        err = max(abs(float(v)) for v in state.error_positions)
        print(f"{what}: arrived at ({pose}) (m, m, rad) in {result.elapsed_s:.2f} s; "
              f"max joint error {err:.2e} m")
        return 0
    if result.outcome == "timeout":
        raise errors.CommandTimeout(f"{what}: no arrival within the timeout ({result.reason})")
    print(f"{what}: {result.outcome}: {CommandStatus.label_of(result.status)}: {result.reason}")
    return 1


def print_service_result(what: str, response: Any) -> int:
    """Print a service's answer (halt, enable, reset) and return 0 when it succeeded, else 1;
    None (no answer) raises CommandTimeout."""
    if response is None:
        raise errors.CommandTimeout(f"{what}: service not available (is the machine up?)")
    print(f"{what}: {'ok' if response.success else 'refused'}: {response.message}")
    return 0 if response.success else 1
