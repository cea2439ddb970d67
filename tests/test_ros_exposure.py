"""Issue 9, exposure: the ROS variables the README documents reach every node `./pkm up` starts
(read from /proc/<pid>/environ of the real children), `--network` is the explicit way onto the
subnet, and DDS security, which the PyPI Fast DDS is built without, fails closed when enforced."""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

import pytest

from conftest import FAST_DISCOVERY, wait_for

pytestmark = [pytest.mark.ros, pytest.mark.slow]

UP = [sys.executable, "-m", "pkm_controller.cli.main", "up", *FAST_DISCOVERY,
      "--no-record", "--realtime-priority", "0", "--ready-timeout", "90"]
SECURITY_FILES = ("identity_ca.cert.pem", "cert.pem", "key.pem", "permissions_ca.cert.pem",
                  "governance.p7s", "permissions.p7s")


def _pids(output: str) -> dict[str, int]:
    return {name: int(pid) for name, pid in re.findall(r"started (\w+) \(pid (\d+)\)", output)}


def _environ(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes()
    return dict(entry.split("=", 1) for entry in raw.decode(errors="replace").split("\0") if "=" in entry)


def _stop(proc) -> None:
    proc.send_signal(signal.SIGINT)
    proc.popen.wait(40)
    assert proc.popen.returncode == 0, proc.output()


def test_the_documented_variables_reach_every_node(spawn, tmp_path):
    documented = {
        "ROS_DOMAIN_ID": os.environ["ROS_DOMAIN_ID"],
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_STATIC_PEERS": "127.0.0.1",
        "ROS_SECURITY_KEYSTORE": str(tmp_path / "keystore"),
        "ROS_SECURITY_ENABLE": "false",  # true needs a Fast DDS with security (see below)
        "ROS_SECURITY_STRATEGY": "Permissive",
        "ROS_SECURITY_ENCLAVE_OVERRIDE": "/pkm",
    }
    up = spawn(UP, timeout_s=120, name="up-env", env={**os.environ, **documented})
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 120.0), up.output()
    assert "discovery: LOCALHOST (this host only), static peers 127.0.0.1" in up.output()
    pids = _pids(up.output())
    assert set(pids) == {"controller", "watchdog", "plant", "aggregator", "scene"}, up.output()
    for name, pid in pids.items():
        environ = _environ(pid)
        assert {key: environ.get(key) for key in documented} == documented, name
    _stop(up)


def test_network_is_an_explicit_choice_that_sets_subnet(spawn):
    up = spawn([*UP, "--network", "--only", "aggregator"], timeout_s=90, name="up-network")
    assert wait_for(lambda: "machine up" in up.output() or not up.running(), 120.0), up.output()
    assert "discovery: SUBNET (the local network)" in up.output()
    (pid,) = _pids(up.output()).values()
    assert _environ(pid)["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    _stop(up)


def test_enforced_security_fails_closed_with_the_pypi_fast_dds(spawn, tmp_path):
    # The files rcl looks for (contents are not checked before the middleware): the node then
    # gets as far as Fast DDS, which refuses. Nothing runs unsecured under Enforce.
    enclave = tmp_path / "keystore" / "enclaves" / "pkm"
    enclave.mkdir(parents=True)
    for name in SECURITY_FILES:
        (enclave / name).write_text("placeholder\n")
    env = {**os.environ, "ROS_SECURITY_ENABLE": "true", "ROS_SECURITY_STRATEGY": "Enforce",
           "ROS_SECURITY_KEYSTORE": str(tmp_path / "keystore"), "ROS_SECURITY_ENCLAVE_OVERRIDE": "/pkm"}
    up = spawn([*UP, "--only", "aggregator", "--ready-timeout", "40"], timeout_s=90, name="up-secure",
               env=env)
    assert wait_for(lambda: not up.running(), 80.0), up.output()
    out = up.output()
    assert up.popen.returncode != 0 and "machine up" not in out, out
    assert "doesn't have the security libraries" in out, out
