"""Property test of the controller core over random command streams, with simulated time (no ROS):
whatever arrives (poses inside and far outside the workspace, NaN, bad feeds and frames, stale
stamps, trajectories, watchdog halts, feedback dropouts), no joint command is outside the joint
limits and no commanded pose is outside the useful workspace, the beta range or the margin band."""

from __future__ import annotations

import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pkm_controller import safety
from sim_machine import SimulatedMachine, setpoint, trajectory_command

coordinate = st.one_of(st.floats(-1.2, 1.2), st.sampled_from([math.nan, math.inf, -math.inf, 0.936, -0.936]))
angle = st.one_of(st.floats(-2.0, 1.0), st.just(math.nan))
feed = st.one_of(st.floats(0.0, 0.3), st.sampled_from([-1.0, math.nan, 0.0]))
pose = st.tuples(coordinate, coordinate, angle)
# Inside the useful workspace of the default machine (|x| + |y| <= 0.936 m, beta in [-1.53, 0.75]),
# so that streams also move, toward the band's edge and away from it.
inside = st.tuples(st.floats(-0.45, 0.45), st.floats(-0.45, 0.45), st.floats(-1.4, 0.7))

event = st.one_of(
    st.tuples(st.just("setpoint"), pose, feed, st.sampled_from(["pkm_base", "world", ""]),
              st.sampled_from([0, -1, -10**9])),
    st.tuples(st.just("setpoint"), inside, st.floats(0.0, 0.2), st.just("pkm_base"), st.just(0)),
    st.tuples(st.just("trajectory"), st.lists(st.tuples(st.floats(0.0, 2.0), pose, feed), max_size=4)),
    st.tuples(st.just("halt")),
    st.tuples(st.just("resume")),
    st.tuples(st.just("drop_feedback"), st.booleans()),
    st.tuples(st.just("run"), st.integers(1, 400)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(event, min_size=3, max_size=12))
def test_no_command_outside_the_limits_or_the_safe_region(events):
    machine = SimulatedMachine()
    geometry = machine.geometry
    limits = geometry.joint_limits
    assert limits is not None
    machine.run(0.02)
    for e in events:
        kind = e[0]
        if kind == "setpoint":
            _, (x, y, beta), f, frame, age = e
            stamp = 0 if age == 0 else machine.now_ns + age
            machine.send(setpoint(x, y, beta, feed=f, stamp_ns=stamp, frame_id=frame))
        elif kind == "trajectory":
            points = [(t, *p, f) for t, p, f in e[1]]
            points.sort(key=lambda q: q[0])
            machine.send(trajectory_command(points, stamp_ns=machine.now_ns))
        elif kind == "halt":
            machine.controller.halt()
        elif kind == "resume":
            machine.controller.resume()
        elif kind == "drop_feedback":
            machine.deliver_feedback = not e[1]
        else:
            machine.run(e[1] * machine.period_s)
        machine.step()
    machine.deliver_feedback = True
    machine.run(0.1)
    watchdog = machine.controller_config.watchdog
    assert machine.states, "nothing was commanded"
    for state in machine.states:
        joints = state.reference_joints
        assert all(a.lower <= q <= a.upper for a, q in zip(limits.axes, joints, strict=True)), joints
        verdict = safety.check_pose(geometry, *state.reference_tool, watchdog)
        assert verdict.status == safety.CommandStatus.OK, (state.reference_tool, verdict.reason)
