"""Simulated plant node (pkm_plant): three prismatic servo axes plus the mechanism.

Every period of its loop (publish_rate_hz, the machine's control rate) the node takes every
JointTrajectory point the controller sent (raw CDR), queues each at its due time (header stamp +
time_from_start) in plant_core.CommandScheduler, which steps plant_model.PlantModel (sub-steps at
plant_rate_hz, default 1 kHz) up to real time, and publishes /joint_states (rho1..rho3: position
m, velocity m/s, effort N = actuator forces balancing the tool load through the Jacobian transpose)
and /pkm/tool_pose (geometry_msgs/PoseStamped in pkm_base: position (x, y, 0), orientation the
rotation by beta about j = (cos psi, sin psi, 0)) from direct kinematics of the measured joints,
both as CDR bytes stamped with the model time.

Faults: a following error beyond its bound latches a fault naming the axis; the plant then stops
all axes in a controlled way and holds, and reports it on /pkm_plant/state (PlantState.msg
STATE_FAULT: how the controller learns of it; 10 Hz and at once on a change) and as ERROR on
/diagnostics ("pkm_plant: axes", for people) until /pkm_plant/reset_faults clears it. Commands
older than command_timeout_s bring the axes to a controlled stop. When the controller's state
(/pkm_controller/controller_state, taken by the loop) shows MODE_FAULT, the plant drops its queued
commands, refuses new ones and brakes to rest until the controller leaves its fault (issue 9: the
plant never works through a backlog of old commands after a fault).

One owner: the plant executes joint commands only from its controller's publisher. Every taken
sample names its publisher (`_realtime.PublisherTake`); `plant_core.PublisherGate`, fed the
topic's publishers from the graph every graph_check_period_s, admits the controller's and refuses
the others, which are named on PlantState and /diagnostics ("pkm_plant: command source").

Fault injection by parameters, settable at run time: lost_feedback (joint_states carry NaN
positions), stuck_axis (-1 none, 0..2), noise_std (m).
"""

from __future__ import annotations

import dataclasses
import math
import threading
from typing import Any

from geometry_msgs.msg import PoseStamped
from pkm_interfaces.msg import ControllerState, PlantState
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from pkm_controller import (
    conversions,
    diagnostics,
    errors,
    kinematics,
    parameters,
    plant_core,
    plant_model,
    topics,
)
from pkm_controller.nodes._realtime import PublisherTake, TakenByLoop, graph_endpoints, never_called
from pkm_controller.nodes._runner import PkmNode, declare_parameters, run_node

# The plant's state is published at this rate (Hz) and at once on a change.
_STATE_RATE_HZ = 10.0
# The publishers of the command topics are looked up in the graph this often (s).
GRAPH_CHECK_PERIOD_S = 0.5
# At most this many controller states are taken per period (the newest counts).
_MAX_STATES_PER_PERIOD = 20


class PlantNode(PkmNode):
    """The simulated machine. Units: m, m/s, N, s. Parameters: parameters.PLANT (fault injection
    settable at run time)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(topics.PLANT_NODE, **kwargs)
        self.lock = threading.Lock()  # the model between the loop and the executor's callbacks
        declared = declare_parameters(self, parameters.PLANT, on_change=self._apply_faults)
        value = declared.values
        rate = value["plant_rate_hz"]
        publish_rate = value["publish_rate_hz"]
        self.realtime_priority: int = value["realtime_priority"]
        servo_period_s = 1.0 / rate
        self.geometry = declared.machine
        self.psi = float(self.geometry.psi)
        self.faults = plant_model.FaultInjection(lost_feedback=value["lost_feedback"],
                                                 stuck_axis=value["stuck_axis"],
                                                 noise_std=value["noise_std"], seed=value["seed"])
        self.extrapolation_horizon_s: float = value["extrapolation_horizon_s"]
        headroom = value["drive_headroom"]
        base = plant_model.PlantConfig.from_geometry(self.geometry)
        axes = tuple(dataclasses.replace(axis, position_gain=value["position_gain"],
                                         drive_lag_s=value["drive_lag_s"],
                                         max_velocity=axis.max_velocity * headroom,
                                         max_acceleration=axis.max_acceleration * headroom,
                                         encoder_resolution=value["encoder_resolution"],
                                         following_error_limit=value["following_error_limit"])
                     for axis in base.axes)
        load = value["tool_load"]
        self.config = dataclasses.replace(base, axes=(axes[0], axes[1], axes[2]), period_s=servo_period_s,
                                          command_timeout_s=value["command_timeout_s"],
                                          tool_load=(float(load[0]), float(load[1]), float(load[2])),
                                          faults=self.faults)
        if self.geometry.workspace is None:
            raise errors.ConfigError(f"machine '{self.geometry.name}' has no useful workspace square, "
                                     "whose centre the plant starts at")
        centre = self.geometry.workspace.center
        ik = kinematics.inverse_kinematics(self.geometry, centre[0], centre[1], 0.0)
        if ik.status != kinematics.Status.OK or ik.joints is None:
            raise errors.ConfigError(f"the workspace centre is not reachable: {ik.reason}")
        self.model = plant_model.PlantModel(self.config, self.geometry, ik.joints)
        self.scheduler = plant_core.CommandScheduler(
            plant_core.SchedulerConfig(extrapolation_horizon_s=self.extrapolation_horizon_s,
                                       input_wait_s=value["input_wait_s"]), self.model)
        # Model time (s) = ROS time - t_base; commands are dated by their header stamp plus
        # time_from_start, so that after either process was descheduled the plant replays them
        # in order instead of integrating a stretch with a stale one.
        self.t_base_ns = int(self.get_clock().now().nanoseconds)
        self.known_faults: tuple[Any, ...] = ()
        self.joint_encoder = conversions.JointStateEncoder()
        self.pose_encoder = conversions.ToolPoseEncoder(self.psi)
        self.rate_check = diagnostics.FrequencyStatus(min(publish_rate, rate), min(publish_rate, rate))

        stream = conversions.qos_profile(topics.STREAM_QOS)  # lossless at the plant rate
        self.joint_pub = self.create_publisher(JointState, topics.JOINT_STATES.name, stream)
        self.pose_pub = self.create_publisher(PoseStamped, topics.TOOL_POSE.name, stream)
        # Every command is replayed in time order: the deep stream queue, taken by the loop.
        loop = TakenByLoop()
        self.command_sub = self.create_subscription(
            JointTrajectory, topics.JOINT_COMMANDS.name, never_called,
            conversions.qos_profile(conversions.CONTROL_STREAM_INPUT_QOS), raw=True, callback_group=loop)
        # The controller's mode: FAULT stops the plant (newest sample only).
        self.controller_state_sub = self.create_subscription(
            ControllerState, topics.CONTROLLER_STATE.name, never_called,
            conversions.qos_profile(conversions.CONTROL_INPUT_QOS), raw=True, callback_group=loop)
        self.command_take = PublisherTake(self.command_sub)
        self.controller_state_take = PublisherTake(self.controller_state_sub)
        namespace = self.get_namespace().rstrip("/")
        controller = f"{namespace}/{topics.CONTROLLER_NODE}"
        self.command_gate = plant_core.PublisherGate(controller)
        self.controller_state_gate = plant_core.PublisherGate(controller)
        if not self.command_take.available:
            self.get_logger().warning("librcl not loadable: the publisher of each joint command cannot be "
                                      "checked; foreign publishers are only reported")
        self.state_pub = self.create_publisher(PlantState, topics.PLANT_STATE.name,
                                               conversions.qos_profile(topics.PLANT_STATE.qos))
        self.state_every = max(1, round(1.0 / (_STATE_RATE_HZ * (1.0 / min(publish_rate, rate)))))
        self.periods = 0
        self.published_key: tuple[Any, ...] | None = None
        self.create_timer(GRAPH_CHECK_PERIOD_S, self._check_publishers)
        self.create_service(Trigger, topics.PLANT_RESET_FAULTS[0], self._on_reset)
        self.updater = diagnostics.Updater(self, hardware_id=f"pkm/{self.geometry.name}/axes")
        self.updater.add("axes", self._diag_axes)
        self.updater.add("servo loop", self._diag_loop)
        self.updater.add("command source", self._diag_source)
        self._check_publishers()
        self.period_s = 1.0 / min(publish_rate, rate)  # the loop's period
        start = tuple(round(v, 5) for v in ik.joints)
        self.get_logger().info(f"plant rate {rate:g} Hz (publishing at {min(publish_rate, rate):g} Hz), "
                               f"start joints {start} m")

    def _wall(self, now_ns: int) -> float:
        """Model time (s) of a ROS time (ns)."""
        return (now_ns - self.t_base_ns) * 1e-9

    def _apply_faults(self, changes: dict[str, Any]) -> None:
        """Fault injection (the plant's settable parameters, checked by their table) at run time."""
        self.faults = dataclasses.replace(self.faults, **changes)
        with self.lock:
            self.model.set_faults(self.faults)
        self.get_logger().warning(f"fault injection now {self.faults}")

    def close(self) -> None:
        """Free the take buffers (the loop has stopped; called before destroy_node)."""
        self.command_take.close()
        self.controller_state_take.close()

    def _check_publishers(self) -> None:
        """Who publishes joint commands and controller states (executor thread, 2 Hz)."""
        self.controller_state_gate.update_graph(graph_endpoints(self, topics.CONTROLLER_STATE.name))
        if self.command_gate.update_graph(graph_endpoints(self, topics.JOINT_COMMANDS.name)):
            gate = self.command_gate
            if gate.foreign:
                self.get_logger().warning(
                    f"foreign publisher(s) on {topics.JOINT_COMMANDS.name}: {', '.join(gate.foreign)}: "
                    f"their commands are refused; executing only {gate.owner_name}'s")
            else:
                self.get_logger().info(f"joint commands from {gate.owner or '(no controller yet)'}")
            self.updater.force_update()

    def _on_reset(self, request: Any, response: Any) -> Any:
        with self.lock:
            ok, message = self.model.reset_faults()
        response.success, response.message = bool(ok), message
        self.known_faults = ()
        self.updater.force_update()
        return response

    # --- the loop period ---------------------------------------------------------------------

    def realtime_step(self, now_ns: int) -> None:
        """Queue the commands that arrived, run the model to now, publish the measured state."""
        self.rate_check.tick()
        scheduler = self.scheduler
        # The controller's mode first: a fault refuses this period's commands too.
        newest_state = None
        for data, gid in self.controller_state_take.take_all(_MAX_STATES_PER_PERIOD):
            if self.controller_state_gate.admit(gid):
                newest_state = data
        if newest_state is not None:
            fault = conversions.controller_fault_from_cdr(newest_state)
            if fault is not None and fault != scheduler.controller_fault:
                with self.lock:
                    scheduler.set_controller_fault(fault)
                if fault:
                    self.get_logger().warning(f"controller in fault ({fault}): queued commands dropped, "
                                              "braking to rest")
        gate = self.command_gate
        for data, gid in self.command_take.take_all():
            if not gate.admit(gid):
                continue
            command = conversions.joint_command_from_cdr(data)
            if command is None:
                self.get_logger().warning("unusable joint command ignored (missing joints or non-finite)",
                                          throttle_duration_sec=1.0)
                continue
            stamp_ns, offset_s, positions, velocities = command
            # An unstamped command is due on receipt.
            due = self._wall(stamp_ns) + offset_s if stamp_ns else self._wall(now_ns)
            scheduler.push(due, positions, velocities)
        with self.lock:
            state = scheduler.update(self._wall(now_ns))
        if tuple(state.faults) != self.known_faults:
            new = [f for f in state.faults if f not in self.known_faults]
            self.known_faults = tuple(state.faults)
            for _axis, reason in new:
                self.get_logger().error(f"fault: {reason}")
            if new:
                self.updater.force_update()  # the controller learns of the fault now, not in 1 s
        # Stamped with the model time: the controller compares it with its reference at that time.
        stamp_ns = self.t_base_ns + round(scheduler.sim_t * 1e9)
        # Lost feedback: NaN positions, what a broken encoder gives.
        positions = state.positions if state.feedback_valid else (math.nan, math.nan, math.nan)
        self.joint_pub.publish(self.joint_encoder.encode(stamp_ns, positions, state.velocities,
                                                         state.efforts))
        if state.feedback_valid and state.pose is not None and all(math.isfinite(v) for v in state.pose):
            self.pose_pub.publish(self.pose_encoder.encode(stamp_ns, state.pose))
        self._publish_state(stamp_ns)

    def _publish_state(self, stamp_ns: int) -> None:
        """PlantState at _STATE_RATE_HZ, and at once when what it says changes."""
        self.periods += 1
        status = self.scheduler.status()
        gate = self.command_gate
        key = (status.mode, status.fault, status.reason, gate.owner, gate.foreign)
        if key == self.published_key and self.periods % self.state_every:
            return
        self.published_key = key
        age = self.scheduler.sim_t - self.scheduler.command_t
        self.state_pub.publish(conversions.plant_state_cdr(
            stamp_ns, status, controller=gate.owner, foreign_publishers=gate.foreign,
            foreign_commands_refused=gate.refused, command_age_s=age))

    def _diag_axes(self, status: diagnostics.StatusBuilder) -> None:
        state = self.scheduler.state
        if state is None:
            status.summary(diagnostics.STALE, "not started")
            return
        plant = self.scheduler.status()
        if plant.mode == plant_core.PlantMode.FAULT:
            status.summary(diagnostics.ERROR, plant.reason + (" (clear the cause, then ./pkm reset)"
                                                              if state.faults else ""))
        elif plant.mode == plant_core.PlantMode.STOPPING:
            status.summary(diagnostics.WARN, plant.reason)
        else:
            status.summary(diagnostics.OK, "axes ok")
        age = self.scheduler.sim_t - self.scheduler.command_t
        status.add("command age [s]", round(age, 4) if math.isfinite(age) else "never")
        for name, pos, vel, err, eff in zip(topics.JOINT_NAMES, state.positions, state.velocities,
                                             state.following_errors, state.efforts, strict=True):
            status.add(f"{name} position [m]", float(pos))
            status.add(f"{name} velocity [m/s]", float(vel))
            status.add(f"{name} following error [m]", float(err))
            status.add(f"{name} effort [N]", float(eff))
        status.add("stuck axis [-]", self.faults.stuck_axis)
        status.add("noise std [m]", self.faults.noise_std)
        status.add("lost feedback", self.faults.lost_feedback)

    def _diag_source(self, status: diagnostics.StatusBuilder) -> None:
        gate = self.command_gate
        if gate.foreign:
            status.summary(diagnostics.WARN, f"foreign publisher(s) of joint commands refused: "
                                             f"{', '.join(gate.foreign)}")
        elif not gate.owner:
            status.summary(diagnostics.WARN, f"no {gate.owner_name} publishing joint commands")
        else:
            status.summary(diagnostics.OK, f"joint commands from {gate.owner}")
        status.add("controller", gate.owner or "none")
        status.add("foreign publishers", ", ".join(gate.foreign) or "none")
        status.add("foreign commands refused [-]", gate.refused)
        status.add("unverified commands dropped [-]", gate.unverified)
        status.add("publisher check", "per sample (GID)" if self.command_take.available else "graph only")

    def _diag_loop(self, status: diagnostics.StatusBuilder) -> None:
        self.rate_check.run(status)
        status.add("commands received [-]", self.scheduler.commands)
        status.add("commands queued [-]", self.scheduler.queued)
        status.add("stale commands superseded [-]", self.scheduler.stale_dropped)
        status.add("own stalls longer than the input wait [-]", self.scheduler.stalls)
        status.add("commands refused (controller fault) [-]", self.scheduler.refused)
        loop = getattr(self, "loop_stats", None)
        if loop is not None:
            status.add("periods [-]", loop.periods)
            status.add("periods skipped [-]", loop.skipped)
            status.add("max lateness [s]", loop.max_late_s)


def main(args: list[str] | None = None) -> None:
    run_node(PlantNode, args)


if __name__ == "__main__":
    main()
