"""The plant's command scheduler, ROS-free: joint commands in time order into the PlantModel.

The controller sends one joint command per control period, each dated by its header stamp plus
time_from_start (its due time). Commands reach the plant late and in bursts when either process is
descheduled, so the plant does not integrate in wall-clock time blindly: `CommandScheduler.update`
runs the model up to real time, but no further than the newest command's due time while commands
are late by less than input_wait_s, and applies every queued command at its due time. A controller
that is gone for longer leaves the plant in real time, where the model's command timeout brings
the axes to a controlled stop.

Between commands the model extrapolates the last one by its velocity for at most
extrapolation_horizon_s, then holds that position (a late controller near the end of a move must
not drag the axes past the goal).

No backlog (issue 9): the wait is short (input_wait_s, 0.1 s by default, below the command
timeout), and a command due before it is stale: of the stale commands taken together only the
newest is applied, the others are dropped and counted. A stall of the plant's own loop (its
process descheduled, which a real drive's clock never is) is not lateness of the commands: after
one longer than the wait, while commands were coming up to it, the wait counts from when the loop
stopped, until the commands due during the stall have come (its middleware threads resume after
its SCHED_FIFO loop, later on a busy host; at most the model's command timeout after the loop
resumed, as long as the plant waits for a silent controller before it brakes), and they are
applied in order at their due times.
Counted from now, a 0.4 s stall of the plant alone mid-move made the axes jump from the held
position to the newest command, v x 0.4 s at once, and fault on their following error (a CI run:
42.9 mm).

After any fault the queue is dropped and every axis decelerates to rest at its acceleration limit:
on a fault of the plant itself (following error, travel), on its command timeout, and when the
controller reports its own fault (`set_controller_fault`, from the controller's typed state),
which also refuses every command until the controller leaves its fault. The simulation then runs
in real time (there is nothing to wait for), so the travel after the fault is at most
v^2 / (2 a_max) plus one period at the speed v the axis had when the plant learnt of it.

`status()` sums it up as PlantState.msg carries it: mode (OK, STOPPING, FAULT), fault kind, reason.

Times: seconds on one clock (the node's: ROS time minus its start). Units: m, m/s.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

from pkm_controller import errors
from pkm_controller.kinematics import Vec3
from pkm_controller.plant_model import PlantFault, PlantModel, PlantState
from pkm_controller.safety import MessageEnum


class PlantMode(MessageEnum):
    """The plant's state; same values as the STATE_* constants of PlantState.msg."""

    OK = 0
    STOPPING = 1
    FAULT = 2


@dataclass(frozen=True, slots=True)
class PlantStatus:
    """What PlantState.msg carries of the plant itself: mode, fault kind (PlantFault.NONE unless
    mode is FAULT), reason ("" when OK), names of the faulted axes."""

    mode: PlantMode
    fault: PlantFault
    reason: str
    faulted_axes: tuple[str, ...]


@dataclass(frozen=True)
class SchedulerConfig:
    """extrapolation_horizon_s: a command is extrapolated by its velocity for at most this long,
    then held (s). input_wait_s: the simulation runs up to this far behind real time while it
    waits for late commands (s); a command due more than this before now (after a stall of the
    plant's own loop: before the stall) is stale, only the newest stale one is applied; 0 never
    waits. It bounds how old the plant's feedback is and how far the axes can travel on commands
    already queued (0.1 s: below the command timeout; 0.5 s let the axes run on 68-140 mm after a
    controller fault, issue 9). max_queue: commands kept at most; older ones are dropped first (a
    controller publishing into a stalled plant must not grow its memory without bound)."""

    extrapolation_horizon_s: float = 0.01
    input_wait_s: float = 0.1
    max_queue: int = 10_000

    def __post_init__(self) -> None:
        if not (math.isfinite(self.extrapolation_horizon_s) and self.extrapolation_horizon_s >= 0.0):
            raise errors.ConfigError(f"extrapolation_horizon_s = {self.extrapolation_horizon_s!r}: "
                                     "must be a finite number >= 0 s")
        if not (math.isfinite(self.input_wait_s) and self.input_wait_s >= 0.0):
            raise errors.ConfigError(f"input_wait_s = {self.input_wait_s!r}: must be a finite number >= 0 s")
        if self.max_queue < 1:
            raise errors.ConfigError(f"max_queue = {self.max_queue!r}: must be >= 1")


class CommandScheduler:
    """Feeds dated joint commands to a PlantModel in time order (see the module docstring)."""

    def __init__(self, config: SchedulerConfig, model: PlantModel) -> None:
        self.config = config
        self.model = model
        self.sim_t = 0.0
        self.command_t = -math.inf  # due time of the command in force (s)
        self.commands = 0
        self.dropped = 0  # overflow of max_queue
        self.stale_dropped = 0  # due before the wait window, superseded by a newer stale command
        self.refused = 0  # pushed or queued while the controller is in fault
        self.controller_fault = ""  # the controller's fault reason ("" = none)
        self.state: PlantState | None = None
        self._queue: collections.deque[tuple[float, Vec3, Vec3]] = collections.deque()
        self._last_command: tuple[Vec3, Vec3] | None = None
        self._held = False
        self._last_update_s: float | None = None  # wall time of the previous update (s)
        self._stall: tuple[float, float] | None = None  # (stopped s, resumed s) of this loop
        self.stalls = 0  # stalls of this loop longer than input_wait_s

    def set_controller_fault(self, reason: str) -> None:
        """The controller's fault, from its typed state (reason; "" = not in fault). On a new
        fault the queued commands are dropped and the axes decelerate to rest; while it lasts
        every command is refused (it commands the hold of a controller that lost track)."""
        if reason and not self.controller_fault:
            self.refused += len(self._queue)
            self._queue.clear()
        self.controller_fault = reason
        self.model.request_stop(bool(reason))

    def push(self, due_s: float, positions: Vec3, velocities: Vec3) -> None:
        """Queue one command due at due_s (s): positions (m), velocity feed-forward (m/s)."""
        if self.controller_fault:
            self.refused += 1
            return
        if len(self._queue) >= self.config.max_queue:
            self._queue.popleft()
            self.dropped += 1
        self._queue.append((due_s, positions, velocities))
        self.commands += 1

    @property
    def queued(self) -> int:
        return len(self._queue)

    @property
    def stopped_by_fault(self) -> bool:
        """A fault of the plant or of the controller: no command is executed."""
        return bool(self.controller_fault) or self.model.faulted

    def update(self, wall_s: float) -> PlantState:
        """Run the model toward real time wall_s (s) and return the measured state."""
        waited_since = self._waited_since(wall_s)
        if self.stopped_by_fault:
            # Nothing to wait for and nothing to execute: the axes brake in real time, and the
            # reference follows them (as LinuxCNC's commanded position takes the feedback after a
            # following error), so that once at rest a reset finds no following error.
            self.dropped += len(self._queue)
            self._queue.clear()
            state = self._step_to(max(wall_s, self.sim_t))
            if state.feedback_valid:
                self.model.command(state.positions, (0.0, 0.0, 0.0), self.sim_t)
                self._last_command = (state.positions, (0.0, 0.0, 0.0))
                self.command_t = self.sim_t
                self._held = True
            return state
        window_start = waited_since - self.config.input_wait_s
        newest = self._queue[-1][0] if self._queue else self.command_t
        target = min(wall_s, max(newest, window_start))
        queue = self._queue
        # Stale commands (due before the wait window): only the newest of them counts.
        while len(queue) >= 2 and queue[1][0] <= window_start and queue[1][0] <= target:
            queue.popleft()
            self.stale_dropped += 1
        while queue and queue[0][0] <= target:
            self._apply(*queue.popleft())
            if self.model.faulted:
                self.dropped += len(queue)
                queue.clear()
        state = self._step_to(max(target, self.sim_t))
        if self._stall is not None and self.command_t >= self._stall[1] - self.config.input_wait_s:
            self._stall = None  # the stall's commands are in
        return state

    def _waited_since(self, wall_s: float) -> float:
        """The time (s) the wait for late commands counts back from: now, but after a stall of
        this loop longer than the wait while commands were coming, the time it stopped, until the
        commands due during the stall have come (its process descheduled, the plant takes them
        only after it resumes) or a command timeout after it resumed."""
        wait = self.config.input_wait_s
        last, self._last_update_s = self._last_update_s, wall_s
        patience = max(wait, self.model.config.command_timeout_s)
        if self._stall is not None and wall_s >= self._stall[1] + patience:
            self._stall = None  # waited long enough: what has not come is late on the link
        # Only when commands were coming up to the stall (the command in force due within a wait
        # of it): otherwise nothing is due, and a frozen simulation would only stop the feedback's
        # stamps (a demo run latched "joint_states silent for 1.415 s" while the plant, starting,
        # still dropped the unverified controller's commands).
        if self._stall is None and last is not None and wait > 0.0 and wall_s - last > wait \
                and self.command_t >= last - wait:
            self._stall = (last, wall_s)
            self.stalls += 1
        return wall_s if self._stall is None else min(wall_s, self._stall[0])

    def status(self) -> PlantStatus:
        """Mode, fault kind and reason of the last update (see PlantState.msg)."""
        state = self.state
        if state is None:
            return PlantStatus(PlantMode.STOPPING, PlantFault.NONE, "not started", ())
        if state.faults:
            return PlantStatus(PlantMode.FAULT, self.model.first_fault_kind,
                               "; ".join(reason for _, reason in state.faults),
                               tuple(name for name, _ in state.faults))
        if not state.feedback_valid:
            return PlantStatus(PlantMode.FAULT, PlantFault.FEEDBACK_LOST, "feedback lost: no valid encoder "
                               "position (fault injection lost_feedback)", ())
        if self.controller_fault:
            return PlantStatus(PlantMode.STOPPING, PlantFault.NONE, f"controller in fault "
                               f"({self.controller_fault}): stopped, commands refused", ())
        if state.stopping:
            return PlantStatus(PlantMode.STOPPING, PlantFault.NONE,
                               "commands stale: controlled stop (is pkm_controller running?)", ())
        return PlantStatus(PlantMode.OK, PlantFault.NONE, "", ())

    def _apply(self, due_s: float, positions: Vec3, velocities: Vec3) -> None:
        t = max(due_s, self.sim_t)
        if t > self.sim_t:
            self._step_to(t)
        self.command_t = t
        self._last_command = (positions, velocities)
        self._held = False
        self.model.command(positions, velocities, t)

    def _step_to(self, t: float) -> PlantState:
        """Integrate the model to t; past the extrapolation horizon of the last command, hold its
        extrapolated position (dated so that the model's command timeout still runs from the real
        command)."""
        h = self.config.extrapolation_horizon_s
        if not self._held and self._last_command is not None and t - self.command_t > h:
            self.state = self.model.step(self.command_t + h)
            positions, velocities = self._last_command
            held = (positions[0] + velocities[0] * h, positions[1] + velocities[1] * h,
                    positions[2] + velocities[2] * h)
            self.model.command(held, (0.0, 0.0, 0.0), self.command_t + h)
            self._held = True
        self.state = self.model.step(t)
        self.sim_t = max(self.sim_t, t)
        return self.state


# --- one owner: whose commands the plant executes --------------------------------------------

@dataclass(frozen=True, slots=True)
class Endpoint:
    """A publisher on a topic as the graph shows it: its node's fully qualified name and its
    endpoint GID (the bytes each taken sample names its publisher by)."""

    node: str
    gid: bytes


class PublisherGate:
    """Which samples of a topic a node acts on: those of one publisher of the owner node (the
    controller, for the plant's joint commands). Fed the topic's publishers from the graph
    (`update_graph`, every ~0.5 s, outside the loop) and asked per sample (`admit`, in the loop).

    The owner's endpoint is bound when first seen and kept while it exists, so that a second
    publisher taking the owner's name is foreign too; when it goes (the controller restarted) the
    next endpoint of that name is bound. Every other publisher is foreign: its samples are
    refused and counted, its node named in `foreign`. A sample whose publisher the graph has not
    shown yet is dropped as unverified (a publisher seen for the first time, before the next
    graph check). A sample without a GID (the node could not read it) is admitted: the check is
    then the graph's report only."""

    def __init__(self, owner: str) -> None:
        self.owner_name = owner
        self.owner_gid: bytes | None = None
        self.foreign: tuple[str, ...] = ()
        self._foreign_gids: frozenset[bytes] = frozenset()
        self.refused = 0
        self.unverified = 0

    @property
    def owner(self) -> str:
        """The owner's name once one of its endpoints is bound, else ""."""
        return self.owner_name if self.owner_gid is not None else ""

    def update_graph(self, endpoints: list[Endpoint]) -> bool:
        """The topic's publishers now; returns whether the owner or the foreign set changed."""
        before = (self.owner_gid, self.foreign)
        mine = [e.gid for e in endpoints if e.node == self.owner_name]
        owner = self.owner_gid if self.owner_gid in mine else (mine[0] if mine else None)
        others = [e for e in endpoints if e.gid != owner]
        names = sorted({e.node if e.node != self.owner_name else f"{e.node} (a second publisher of that name)"
                        for e in others})
        # One reference store each (the loop reads them while this runs in another thread).
        self._foreign_gids = frozenset(e.gid for e in others)
        self.owner_gid = owner
        self.foreign = tuple(names)
        return before != (self.owner_gid, self.foreign)

    def admit(self, gid: bytes | None) -> bool:
        """Whether to act on a sample of the publisher `gid`; counts what it refuses."""
        if gid is None or gid == self.owner_gid:
            return True
        if gid in self._foreign_gids:
            self.refused += 1
        else:
            self.unverified += 1
        return False
