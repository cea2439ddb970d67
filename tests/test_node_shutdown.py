"""Issue 9: a node's control loop never steps on a shut-down context. rclpy's own signal handlers
shut the context down at SIGINT while the loop thread still took and published (2 of 33 stops of
`./pkm up` ended with exit 1 and a traceback from take_message). This node's step reports any
period run after the context went; with rclpy's handlers it did in 2 of 3 stops here."""

from __future__ import annotations

import signal
import sys

import pytest

from conftest import wait_for

pytestmark = [pytest.mark.ros]

NODE = '''
from pkm_controller.nodes._runner import PkmNode, run_node


class Stepper(PkmNode):
    period_s = 0.001
    realtime_priority = 0

    def __init__(self):
        super().__init__("pkm_shutdown_probe")
        self.steps = 0
        self.create_timer(0.2, lambda: print(f"ready {self.steps}", flush=True))

    def realtime_step(self, now_ns):
        self.steps += 1
        if not self.context.ok():
            print("STEPPED WITH THE CONTEXT SHUT DOWN", flush=True)


run_node(Stepper)
print("exited cleanly", flush=True)
'''


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_the_loop_stops_before_the_context_goes(spawn, tmp_path, sig):
    script = tmp_path / "stepper.py"
    script.write_text(NODE)
    for attempt in range(3):
        node = spawn([sys.executable, str(script)], timeout_s=90, name=f"stepper-{attempt}")
        assert wait_for(lambda n=node: "ready" in n.output() or not n.running(), 60.0), node.output()
        node.send_signal(sig)
        node.popen.wait(30)
        out = node.output()
        assert node.popen.returncode == 0, out
        assert "exited cleanly" in out and "STEPPED WITH THE CONTEXT SHUT DOWN" not in out, out
        assert "Traceback" not in out, out
