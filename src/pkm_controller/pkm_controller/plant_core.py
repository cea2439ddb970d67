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

Times: seconds on one clock (the node's: ROS time minus its start). Units: m, m/s.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

from pkm_controller import errors
from pkm_controller.kinematics import Vec3
from pkm_controller.plant_model import PlantModel, PlantState


@dataclass(frozen=True)
class SchedulerConfig:
    """extrapolation_horizon_s: a command is extrapolated by its velocity for at most this long,
    then held (s). input_wait_s: the simulation runs up to this far behind real time while it
    waits for late commands (s). max_queue: commands kept at most; older ones are dropped first
    (a controller publishing into a stalled plant must not grow its memory without bound)."""

    extrapolation_horizon_s: float = 0.01
    input_wait_s: float = 0.5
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
        self.dropped = 0
        self.state: PlantState | None = None
        self._queue: collections.deque[tuple[float, Vec3, Vec3]] = collections.deque()
        self._last_command: tuple[Vec3, Vec3] | None = None
        self._held = False

    def push(self, due_s: float, positions: Vec3, velocities: Vec3) -> None:
        """Queue one command due at due_s (s): positions (m), velocity feed-forward (m/s)."""
        if len(self._queue) >= self.config.max_queue:
            self._queue.popleft()
            self.dropped += 1
        self._queue.append((due_s, positions, velocities))
        self.commands += 1

    @property
    def queued(self) -> int:
        return len(self._queue)

    def update(self, wall_s: float) -> PlantState:
        """Run the model toward real time wall_s (s) and return the measured state."""
        newest = self._queue[-1][0] if self._queue else self.command_t
        target = min(wall_s, max(newest, wall_s - self.config.input_wait_s))
        while self._queue and self._queue[0][0] <= target:
            self._apply(*self._queue.popleft())
        return self._step_to(max(target, self.sim_t))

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
