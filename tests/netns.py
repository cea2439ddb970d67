"""A lab of Linux network namespaces for tests of the machine split over hosts (issue 9).

Three hosts, each a network namespace with one veth link into a fourth namespace that holds a
Linux bridge (a switch):

    plant      10.77.0.1/24  eth0 ==== pa ┐
    controller 10.77.0.2/24  eth0 ==== pb ├ br0 (namespace <prefix>br)
    recorder   10.77.0.3/24  eth0 ==== pc ┘

Every host has `lo` up and a route for 224.0.0.0/4 on eth0, so that DDS discovery with
ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET finds the others over the link. Names carry the test run's
pid (unique per run); `close()` deletes every namespace (and with it every link and qdisc in
it), and is safe to call twice or after a half-made `create()`.

Impairments of one host's link, both directions (egress of its eth0 and of its bridge port):
- delay and loss: the kernels of these machines have no netem (CONFIG_NET_SCH_NETEM unset) and no
  fq/etf, so no qdisc delays a packet by a fixed time; tests/delay_line.py does it in user space:
  the host's port leaves the bridge and the delay line forwards every frame between it and a new
  port on the bridge, a fixed time later or not at all (random loss);
- bottleneck: a tbf (token bucket) of a given rate and queue: a tbf whose rate is below the
  offered load keeps a standing queue, and a packet waits up to queue/rate in it (queueing delay,
  with tail drops of the excess);
- cut: the host's port taken off the bridge (carrier stays up), and put back.

Requires root (CAP_NET_ADMIN) and iproute2; `unavailable_reason()` says why not.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from pkm_controller import parameters

SUBNET_PREFIX = "10.77.0."
HOSTS = ("plant", "controller", "recorder")
PORTS = {"plant": "pa", "controller": "pb", "recorder": "pc"}
DELAY_TAPS = {"plant": "da", "controller": "db", "recorder": "dc"}
"""The veth (in the bridge namespace) of a host's delay line; its peer, name + "b", is on br0."""
DELAY_LINE = Path(__file__).with_name("delay_line.py")
ADDRESSES = {"plant": SUBNET_PREFIX + "1", "controller": SUBNET_PREFIX + "2", "recorder": SUBNET_PREFIX + "3"}


def unavailable_reason() -> str | None:
    """Why the lab cannot run here (None when it can): root, `ip netns` and a veth link needed."""
    if os.geteuid() != 0:
        return "network namespace tests need root (CAP_NET_ADMIN); run the suite as root"
    if shutil.which("ip") is None:
        return "network namespace tests need iproute2's `ip` (apt-get install iproute2)"
    probe = f"pkmprobe{os.getpid()}"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"`ip netns add` failed: {made.stderr.strip()}"
    try:
        veth = subprocess.run(["ip", "-n", probe, "link", "add", "v0", "type", "veth", "peer", "name", "v1"],
                              capture_output=True, text=True)
        if veth.returncode != 0:
            return f"no veth links in this kernel: {veth.stderr.strip()}"
    finally:
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def _run(argv: Sequence[str], stdin: str | None = None) -> None:
    done = subprocess.run(list(argv), input=stdin, capture_output=True, text=True, timeout=20)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({done.returncode}): {done.stderr.strip()}")


class NetnsLab:
    """The three hosts and their bridge; create() builds them, close() deletes them."""

    def __init__(self, tag: str | int | None = None) -> None:
        tag = os.getpid() if tag is None else tag
        self.prefix = f"pkm{tag}"
        self.namespaces = {host: f"{self.prefix}{host[0]}" for host in HOSTS}
        self.bridge_ns = f"{self.prefix}br"

    def netns(self, host: str) -> str:
        return self.namespaces[host]

    def exec_argv(self, host: str, argv: Sequence[str]) -> list[str]:
        """argv that runs `argv` inside the host's namespace (`ip netns exec` execs it: same pid)."""
        return ["ip", "netns", "exec", self.namespaces[host], *argv]

    def create(self) -> NetnsLab:
        try:
            _run(["ip", "netns", "add", self.bridge_ns])
            br = ["ip", "-n", self.bridge_ns]
            # No IGMP snooping: the switch floods multicast, whatever the hosts joined.
            _run([*br, "link", "add", "br0", "type", "bridge", "mcast_snooping", "0"])
            _run([*br, "link", "set", "br0", "up"])
            for host in HOSTS:
                ns = self.namespaces[host]
                _run(["ip", "netns", "add", ns])
                _run(["ip", "-n", ns, "link", "add", "eth0", "type", "veth",
                      "peer", "name", PORTS[host], "netns", self.bridge_ns])
                _run([*br, "link", "set", PORTS[host], "master", "br0"])
                _run([*br, "link", "set", PORTS[host], "up"])
                _run(["ip", "-n", ns, "link", "set", "lo", "up"])
                _run(["ip", "-n", ns, "addr", "add", f"{ADDRESSES[host]}/24", "dev", "eth0"])
                _run(["ip", "-n", ns, "link", "set", "eth0", "up"])
                _run(["ip", "-n", ns, "route", "add", "224.0.0.0/4", "dev", "eth0"])
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Delete every namespace of the lab (links and qdiscs go with them)."""
        for ns in (*self.namespaces.values(), self.bridge_ns):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20)

    def existing(self) -> list[str]:
        listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=20).stdout
        names = {line.split()[0] for line in listed.splitlines() if line.strip()}
        return sorted(names & {*self.namespaces.values(), self.bridge_ns})

    def __enter__(self) -> NetnsLab:
        return self.create()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- impairments of one host's link ----------------------------------------------------

    def link_bytes(self, host: str) -> tuple[int, int]:
        """(sent, received) bytes of the host's eth0 so far."""
        shown = subprocess.run(["ip", "-n", self.namespaces[host], "-s", "-j", "link", "show", "eth0"],
                               capture_output=True, text=True, timeout=20)
        stats = json.loads(shown.stdout)[0]["stats64"]
        return int(stats["tx"]["bytes"]), int(stats["rx"]["bytes"])

    def link_rates_kbit(self, host: str, seconds: float = 1.0) -> tuple[float, float]:
        """Measured (sent, received) rates of the host's eth0 over `seconds`, kbit/s."""
        before = self.link_bytes(host)
        time.sleep(seconds)
        after = self.link_bytes(host)
        return 8e-3 * (after[0] - before[0]) / seconds, 8e-3 * (after[1] - before[1]) / seconds

    def set_bottleneck(self, host: str, out_kbit: float, in_kbit: float, latency_ms: float) -> None:
        """A tbf on each direction of the host's link: out_kbit kbit/s on its eth0 (what it sends),
        in_kbit kbit/s on its bridge port (what it receives), each with a queue that holds
        latency_ms of traffic at its rate (tbf's `latency`: the longest a packet waits)."""
        self.clear_bottleneck(host)
        for where, rate in ((["-n", self.namespaces[host], "qdisc", "add", "dev", "eth0"], out_kbit),
                            (["-n", self.bridge_ns, "qdisc", "add", "dev", PORTS[host]], in_kbit)):
            _run(["tc", *where, "root", "tbf", "rate", f"{max(8, int(rate))}kbit", "burst", "4kb",
                  "latency", f"{latency_ms:g}ms"])

    def qdisc_stats(self, host: str) -> str:
        """`tc -s qdisc` of both directions of the host's link (sent, dropped, backlog)."""
        mine = subprocess.run(["tc", "-n", self.namespaces[host], "-s", "qdisc", "show", "dev", "eth0"],
                              capture_output=True, text=True, timeout=20).stdout
        port = subprocess.run(["tc", "-n", self.bridge_ns, "-s", "qdisc", "show", "dev", PORTS[host]],
                              capture_output=True, text=True, timeout=20).stdout
        return f"out: {' '.join(mine.split())}; in: {' '.join(port.split())}"

    def clear_bottleneck(self, host: str) -> None:
        subprocess.run(["tc", "-n", self.namespaces[host], "qdisc", "del", "dev", "eth0", "root"],
                       capture_output=True, timeout=20)
        subprocess.run(["tc", "-n", self.bridge_ns, "qdisc", "del", "dev", PORTS[host], "root"],
                       capture_output=True, timeout=20)

    def insert_delay_line(self, host: str, delay_ms: float, loss_percent: float, seed: int = 1) -> list[str]:
        """Put a delay line (tests/delay_line.py) into the host's link: its port leaves the bridge,
        a new veth joins it, and the returned argv (run it in the bridge namespace, stop it with
        SIGTERM) forwards frames between the two, each delay_ms later (both directions) or dropped
        with probability loss_percent %. What `tc netem delay D loss L` on the link would do."""
        port, tap = PORTS[host], DELAY_TAPS[host]
        br = ["ip", "-n", self.bridge_ns]
        _run([*br, "link", "add", tap, "type", "veth", "peer", "name", tap + "b"])
        _run([*br, "link", "set", tap + "b", "master", "br0"])
        for device in (tap, tap + "b", port):
            _run([*br, "link", "set", device, "up", "promisc", "on"])
        _run([*br, "link", "set", port, "nomaster"])
        # Above the machine's SCHED_FIFO loops (parameters.DEFAULT_REALTIME_PRIORITY): a wire is
        # never descheduled. At normal scheduling the machine's threads held it off for over a
        # second (lateness p99 1.1 s, 6 335 frames lost in the kernel), so the link it made was
        # far worse than 20 ms, and a move in CI timed out.
        priority = str(parameters.DEFAULT_REALTIME_PRIORITY + 10)
        return ["ip", "netns", "exec", self.bridge_ns, "chrt", "--fifo", priority, sys.executable,
                str(DELAY_LINE), "--a", port,
                "--b", tap, "--delay-ms", f"{delay_ms:g}", "--loss-percent", f"{loss_percent:g}",
                "--seed", str(seed)]

    def remove_delay_line(self, host: str) -> None:
        """The host's port back on the bridge and the delay line's veth gone (stop its process
        first)."""
        subprocess.run(["ip", "-n", self.bridge_ns, "link", "del", DELAY_TAPS[host]], capture_output=True,
                       timeout=20)
        _run(["ip", "-n", self.bridge_ns, "link", "set", PORTS[host], "master", "br0"])

    def cut(self, host: str) -> None:
        """Cut the host's link: its port leaves the bridge, so nothing passes between the host and
        the others. Not `ip link set ... down`: a veth that loses carrier also stopped DDS traffic
        between two processes inside the host (measured: the plant's joint_states to an observer
        on its own host paused for the 4.5 s of such a cut)."""
        _run(["ip", "-n", self.bridge_ns, "link", "set", PORTS[host], "nomaster"])

    def restore(self, host: str) -> None:
        _run(["ip", "-n", self.bridge_ns, "link", "set", PORTS[host], "master", "br0"])

    def ping_ms(self, source: str, target: str, count: int = 5) -> list[float]:
        """Round-trip times (ms) of `count` pings from one host to another (lost ones left out;
        none without iputils' `ping`)."""
        if shutil.which("ping") is None:
            return []
        done = subprocess.run(self.exec_argv(source, ["ping", "-n", "-c", str(count), "-i", "0.2",
                                                      "-W", "1", ADDRESSES[target]]),
                              capture_output=True, text=True, timeout=30)
        return [float(part.split("=")[1]) for line in done.stdout.splitlines()
                for part in line.split() if part.startswith("time=")]
