"""Issue 9: `./pkm replay` onto a live machine plays only the command topics by default (they go
through the controller); any other topic must be named and confirmed (--onto-live-machine).
A default replay of the reference bag (joint commands, margins, diagnostics and setpoints) used
to feed /pkm_controller/joint_trajectory straight into the plant, which faulted."""

from __future__ import annotations

import signal
import sys
import time

import pytest

from conftest import FAST_DISCOVERY, python_module, wait_for
from pkm_controller import topics
from pkm_controller.cli.api.exit_codes import EXIT_MACHINE_UP
from ros_client import MachineClient, max_joint_motion, now_ns, stall_tolerant_up_args
from test_replay import reference_bag

pytestmark = [pytest.mark.ros, pytest.mark.slow]

UP = [sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY,
      "--no-record", "--realtime-priority", "0", "--ready-timeout", "90", *stall_tolerant_up_args()]


def test_replay_onto_a_live_machine_plays_only_the_commands(spawn):
    up = spawn(UP, timeout_s=150, name="up")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 120.0), up.output()
    bag = reference_bag()
    with MachineClient("replay_live_client", streams=("state", "joints")) as client:
        assert client.wait_ready(15.0)
        # Refused without the flag: the joint commands and the watchdog's margins the bag holds
        # (a topic the bag does not hold is an input error before that, exit 4).
        for topic in (topics.JOINT_COMMANDS.name, topics.MARGINS_COMMANDED.name):
            refused = spawn(python_module("pkm_controller.cli.main", "replay", str(bag), "--topics", topic),
                            timeout_s=60, name="replay-refused")
            assert wait_for(lambda p=refused: not p.running(), 45.0), refused.output()
            out = refused.output()
            assert refused.popen.returncode == EXIT_MACHINE_UP, out
            assert topic in out and "--onto-live-machine" in out and "Nothing was played" in out, out
            assert "replayed" not in out, out
        # The default: the setpoints only, which the controller executes.
        since = now_ns(client)
        player = spawn(python_module("pkm_controller.cli.main", "replay", str(bag), "--rate", "4"),
                       timeout_s=90, name="replay-default")
        foreign: set[str] = set()
        while player.running():
            for spec in (topics.JOINT_COMMANDS, topics.JOINT_STATES, topics.MARGINS_COMMANDED):
                foreign |= {info.node_name for info in client.node.get_publishers_info_by_topic(spec.name)
                            if info.node_name not in (topics.CONTROLLER_NODE, topics.PLANT_NODE,
                                                      topics.WATCHDOG_NODE)}
            time.sleep(0.1)
        out = player.output()
        assert player.popen.returncode == 0, out
        assert "a machine is up: playing /pkm/tool_setpoint" in out, out
        assert "playing /pkm/tool_setpoint ->" in out, out
        for topic in (topics.JOINT_COMMANDS.name, topics.MARGINS_COMMANDED.name, topics.DIAGNOSTICS.name):
            assert f"playing {topic} ->" not in out, out
        assert foreign == set(), foreign  # no one but the machine published its streams
        assert client.wait_for(lambda: max_joint_motion(client, since) > 1e-3, 20.0)
    assert up.running(), up.output()
    up.send_signal(signal.SIGINT)
    up.popen.wait(40)
    assert up.popen.returncode == 0, up.output()
