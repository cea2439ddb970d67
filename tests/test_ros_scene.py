"""The 3D scene over real DDS: `./pkm up` starts pkm_scene with the machine; after a move the scene
topic carries the machine's markers in pkm_base (two PPa legs, one PUU leg, closed on the
kinematics), the transform pkm_base -> tool is the measured tool pose, the path ends at the goal;
the recorder's bag holds the three scene topics and rosbags decodes every message."""

from __future__ import annotations

import math
import signal
import sys
import threading
from pathlib import Path

import pytest

from conftest import FAST_DISCOVERY, wait_for
from pkm_controller import conversions, scene, topics
from pkm_controller.machine import load_machine
from ros_client import MachineClient, stall_tolerant_up_args
from test_recorder_support import decode_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]

UP = [sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY, *stall_tolerant_up_args()]


class SceneListener:
    """The newest /pkm/scene, /pkm/scene/path and /pkm/tool_transform, on a MachineClient's node."""

    def __init__(self, client: MachineClient) -> None:
        from geometry_msgs.msg import TransformStamped
        from visualization_msgs.msg import MarkerArray

        self.lock = threading.Lock()
        self.latest: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        for spec, msg_type in ((topics.SCENE, MarkerArray), (topics.SCENE_PATH, MarkerArray),
                               (topics.TOOL_TRANSFORM, TransformStamped)):
            client.node.create_subscription(msg_type, spec.name, self._store(spec.name),
                                            conversions.qos_profile(spec.qos))

    def _store(self, topic: str):
        def callback(msg: object) -> None:
            with self.lock:
                self.latest[topic] = msg
                self.counts[topic] = self.counts.get(topic, 0) + 1
        return callback

    def get(self, topic: str):
        with self.lock:
            return self.latest.get(topic)

    def count(self, topic: str) -> int:
        with self.lock:
            return self.counts.get(topic, 0)


def test_scene_is_published_live_and_recorded(spawn, tmp_path: Path):
    geometry = load_machine(None)
    ws = geometry.workspace
    goal = (ws.center[0] + 0.2 * ws.side, ws.center[1] - 0.1 * ws.side, 0.2)
    bag = tmp_path / "scene.mcap"
    up = spawn([*UP, "--run-name", "scenetest", "--bag", str(bag)], timeout_s=150, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 60.0), up.output()
    assert "started scene" in up.output()
    with MachineClient("scene_test_client", streams=("state", "pose")) as client:
        listener = SceneListener(client)
        assert client.wait_ready(20.0, keys=("state", "pose"))
        # Generous waits: discovery and a 20 Hz timer are slow on a loaded 2-core host.
        assert wait_for(lambda: listener.count(topics.SCENE.name) > 0, 30.0)
        result = client.move(*goal, feed=0.1, timeout_s=40.0)
        assert result.outcome == "arrived", result
        # Samples taken after arrival: at rest, so the scene, the transform and the pose agree.
        seen = listener.count(topics.SCENE.name)
        paths_seen = listener.count(topics.SCENE_PATH.name)
        assert wait_for(lambda: listener.count(topics.SCENE.name) >= seen + 10
                        and listener.count(topics.SCENE_PATH.name) >= paths_seen + 2, 30.0)
        markers = {(m.ns, m.id): m for m in listener.get(topics.SCENE.name).markers}
        transform = listener.get(topics.TOOL_TRANSFORM.name)
        pose = client.get("pose")
        path = listener.get(topics.SCENE_PATH.name).markers

    assert {m.header.frame_id for m in markers.values()} == {topics.BASE_FRAME}
    assert sorted(k for k in markers if k[0] == scene.NS_PPA_LEGS) == [(scene.NS_PPA_LEGS, 1),
                                                                       (scene.NS_PPA_LEGS, 2)]
    assert [k for k in markers if k[0] == scene.NS_PUU_LEG] == [(scene.NS_PUU_LEG, 3)]
    # The transform pkm_base -> tool is the measured tool pose, and the pose is at the goal.
    assert transform.header.frame_id == topics.BASE_FRAME and transform.child_frame_id == topics.TOOL_FRAME
    t, q = transform.transform.translation, transform.transform.rotation
    p, o = pose.pose.position, pose.pose.orientation
    assert (t.x, t.y, t.z) == pytest.approx((p.x, p.y, p.z), abs=1e-6)
    assert (q.x, q.y, q.z, q.w) == pytest.approx((o.x, o.y, o.z, o.w), abs=1e-6)
    assert conversions.pose_from_pose_stamped(pose, geometry.psi) == pytest.approx(goal, abs=2e-3)
    # The drawn legs close on the kinematics: |P - A_i| = L, |B3 - A3| = L2 (measured joints).
    tcp = markers[(scene.NS_TCP, 0)].pose.position
    assert (tcp.x, tcp.y) == pytest.approx(goal[:2], abs=2e-3)
    a1, a2, a3 = ((v.x, v.y, v.z) for v in markers[(scene.NS_SLIDERS, 0)].points)
    a3_leg, b3, _, p_leg = ((v.x, v.y, v.z) for v in markers[(scene.NS_PUU_LEG, 3)].points)
    assert a3_leg == a3
    assert math.dist(p_leg, a1) == pytest.approx(geometry.L, abs=1e-3)
    assert math.dist(p_leg, a2) == pytest.approx(geometry.L, abs=1e-3)
    assert math.dist(b3, a3) == pytest.approx(geometry.L2, abs=1e-3)
    # The path travelled ends at the goal, inside the band (green).
    (strip,) = path
    assert strip.ns == scene.NS_PATH and len(strip.points) >= 3 and len(strip.colors) == len(strip.points)
    assert (strip.points[-1].x, strip.points[-1].y) == pytest.approx(goal[:2], abs=6e-3)
    last = strip.colors[-1]
    assert (last.r, last.g, last.b, last.a) == pytest.approx(scene.BAND_COLOURS[scene.MarginBand.INSIDE])

    up.send_signal(signal.SIGINT)
    up.popen.wait(60)
    assert up.popen.returncode == 0, up.output()
    recorded = decode_bag(bag)  # rosbags opens the bag and decodes every message
    for spec in (topics.SCENE, topics.SCENE_PATH, topics.TOOL_TRANSFORM):
        assert recorded.get(spec.name), f"{spec.name} not in the bag: {sorted(recorded)}"
    last_scene = recorded[topics.SCENE.name][-1][2]
    assert {m["header"]["frame_id"] for m in last_scene["markers"]} == {topics.BASE_FRAME}
    namespaces = {m["ns"] for m in last_scene["markers"]}
    assert {scene.NS_PPA_LEGS, scene.NS_PUU_LEG, scene.NS_TOOL, scene.NS_WORKSPACE} <= namespaces
    assert recorded[topics.TOOL_TRANSFORM.name][-1][2]["child_frame_id"] == topics.TOOL_FRAME
