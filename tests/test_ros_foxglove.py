"""The live view end to end, as the Foxglove app sees it: `./pkm up --foxglove` (and `./pkm view`
beside a machine that is already up) in its own process group, a real Foxglove WebSocket protocol
client under node (tests/foxglove_client: @foxglove/ws-protocol's FoxgloveClient over `ws`, the
schemas parsed by @foxglove/rosmsg, the CDR decoded by @foxglove/rosmsg2-serialization) that lists
the channels, subscribes, decodes, calls services and reads parameters.

The client's packages are pinned in tests/foxglove_client/package-lock.json and installed with
`npm ci` on first use (again when the lock file changes). Skipped only where node or npm is absent.
"""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
import sys

import pytest

from conftest import FAST_DISCOVERY, REPO_ROOT, wait_for
from pkm_controller import live_view, topics
from pkm_controller.bag import schemas
from pkm_controller.kinematics import JOINT_NAMES
from ros_client import STALL_TOLERANT_SAFETY, stall_tolerant_up_args

pytestmark = [pytest.mark.ros, pytest.mark.slow]

CLIENT_DIR = REPO_ROOT / "tests" / "foxglove_client"
UP = [sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY, *stall_tolerant_up_args()]
VIEW = [sys.executable, "-m", "pkm_controller.cli.main", "view"]
MACHINE_UP_S = 90.0  # a loaded 2-core machine (several test runs at once) takes this long at worst


def install_client() -> str:
    """node's path, after `npm ci` of the client when node_modules is missing or older than the
    lock file (npm ci writes node_modules/.package-lock.json, so this runs once per lock)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed for the Foxglove protocol client (tests/foxglove_client)")
    installed = CLIENT_DIR / "node_modules" / ".package-lock.json"
    lock = CLIENT_DIR / "package-lock.json"
    if not installed.is_file() or installed.stat().st_mtime < lock.stat().st_mtime:
        done = subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=CLIENT_DIR, capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, f"npm ci in {CLIENT_DIR} failed:\n{done.stdout}\n{done.stderr}"
    return node


@pytest.fixture(scope="module")
def node_binary() -> str:
    return install_client()


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port: int = probe.getsockname()[1]
        return port


def run_client(node: str, url: str, *args: str, timeout_s: float = 60.0) -> dict:
    """Run the node client (under a timeout; subprocess.run kills it by PID when it expires)."""
    done = subprocess.run([node, str(CLIENT_DIR / "client.mjs"), "--url", url, "--timeout",
                           str(int(timeout_s - 10)), *args], cwd=CLIENT_DIR, capture_output=True,
                          text=True, timeout=timeout_s)
    assert done.stdout.strip(), f"client printed nothing (exit {done.returncode}):\n{done.stderr}"
    result: dict = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def scene_topics() -> list[topics.TopicSpec]:
    """The scene publisher's topics, when topics.py has them (visualization types)."""
    return [spec for spec in topics.MACHINE_TOPICS
            if spec.type.startswith(("visualization_msgs/", "foxglove_msgs/", "tf2_msgs/"))]


def test_a_foxglove_client_lists_subscribes_and_decodes_the_machine(spawn, node_binary):
    port = free_port()
    up = spawn([*UP, "--foxglove", "--foxglove-port", str(port), "--no-record",
                "--ready-timeout", str(int(MACHINE_UP_S))], timeout_s=240, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), MACHINE_UP_S + 10), up.output()
    url = live_view.server_address("127.0.0.1", port)
    assert f"Foxglove live view on {url}" in up.output()
    assert "started viewer (pid" in up.output()

    watched = [topics.JOINT_STATES.name, topics.MARGINS_MEASURED.name, *(s.name for s in scene_topics())]
    result = run_client(node_binary, url, "--topics", ",".join(watched), "--count", "3",
                        "--call", '/pkm_controller/enable={"data":true}', "--call", "/pkm_controller/halt",
                        "--parameters", "--set", "/pkm_controller.command_timeout_s=2.0", timeout_s=90)
    assert [e for e in result["errors"] if not e.startswith("status")] == [], result["errors"]
    # foxglove-sdk 0.30 speaks foxglove.sdk.v1, which the client offered beside foxglove.websocket.v1.
    assert result["subprotocol"] == "foxglove.sdk.v1"

    # Every machine topic is a channel as foxglove_bridge advertises it: CDR with its ros2msg schema.
    channels = {c["topic"]: c for c in result["channels"]}
    assert set(channels) == {spec.name for spec in topics.MACHINE_TOPICS}
    for spec in topics.MACHINE_TOPICS:
        channel = channels[spec.name]
        assert (channel["encoding"], channel["schemaEncoding"]) == ("cdr", "ros2msg"), channel
        assert channel["schemaName"] == schemas.normalise_type_name(spec.type)

    joint_states = result["samples"][topics.JOINT_STATES.name]
    assert len(joint_states) == 3
    for sample in joint_states:
        assert sample["name"] == list(JOINT_NAMES)
        assert len(sample["position"]) == len(sample["velocity"]) == len(sample["effort"]) == 3
        assert sample["header"]["stamp"]["sec"] > 0
    # The machine starts at rest at the isotropic point: rho = (-L, -L, -L2) of the default machine.
    assert joint_states[0]["position"] == pytest.approx([-1.0, -1.0, -1.8], abs=1e-3)
    margins = result["samples"][topics.MARGINS_MEASURED.name]
    assert len(margins) == 3
    for sample in margins:
        assert sample["source"] == "measured" and sample["header"]["frame_id"] == topics.BASE_FRAME
        assert 0.0 < sample["margin"] <= 1.0 + 1e-9 and sample["reason"] == "ok"
    for spec in scene_topics():
        assert result["samples"][spec.name], f"no decoded message on the scene topic {spec.name}"

    # Services: the controller's and the plant's, CDR requests built from the advertised schema.
    advertised = {s["name"]: s for s in result["services"]}
    assert set(advertised) == {name for name, _ in live_view.VIEW_SERVICES}
    enable_schema = advertised["/pkm_controller/enable"]["requestSchemaName"]
    assert enable_schema == "std_srvs/srv/SetBool_Request"
    calls = result["calls"]
    assert calls["/pkm_controller/enable"].get("response", {}).get("success") is True, calls
    halt = calls["/pkm_controller/halt"].get("response", {})
    assert halt["success"] is True and halt["message"]

    # Parameters: the machine nodes', named as foxglove_bridge names them.
    values = {p["name"]: p["value"] for p in result["parameters"]}
    assert values["/pkm_controller.control_rate_hz"] == 500.0
    assert values["/pkm_plant.publish_rate_hz"] == 500.0
    assert "/pkm_watchdog.loop_rate_hz" in values
    # Read-only: a set is answered with the unchanged value and a warning that says why.
    unchanged = {"name": "/pkm_controller.command_timeout_s", "type": "float64",
                 "value": STALL_TOLERANT_SAFETY["command_timeout_s"]}
    assert result["setResult"] == [unchanged]
    assert any("read-only" in status["message"] for status in result["statuses"]), result["statuses"]


def test_view_serves_a_machine_that_is_already_up(spawn, node_binary):
    up = spawn([*UP, "--no-record", "--ready-timeout", str(int(MACHINE_UP_S))], timeout_s=240, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), MACHINE_UP_S + 10), up.output()
    port = free_port()
    view = spawn([*VIEW, "--port", str(port)], timeout_s=200, name="view")
    url = live_view.server_address("127.0.0.1", port)
    listening = f"foxglove server on {url}"
    assert wait_for(lambda: listening in view.output() or not view.running(), MACHINE_UP_S), view.output()
    result = run_client(node_binary, url, "--topics", topics.CONTROLLER_STATE.name, "--count", "2",
                        "--call", "/pkm_controller/halt", timeout_s=60)
    assert [e for e in result["errors"] if not e.startswith("status")] == [], result["errors"]
    states = result["samples"][topics.CONTROLLER_STATE.name]
    assert len(states) == 2 and all(s["joint_names"] == list(JOINT_NAMES) for s in states), states[0]
    assert result["calls"]["/pkm_controller/halt"].get("response", {}).get("success") is True, result["calls"]
    # The viewer stops cleanly on SIGINT, and the machine is untouched by it.
    assert view.stop() == 0, view.output()
    assert up.running()


def test_a_port_in_use_is_a_clear_error(spawn):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        view = spawn([*VIEW, "--port", str(port)], timeout_s=60, name="view")
        assert wait_for(lambda: not view.running(), 45), view.output()
    assert view.popen.returncode == 6, view.output()  # EXIT_ROS
    assert f"cannot serve the live view on 127.0.0.1:{port}" in view.output()
