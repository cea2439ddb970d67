"""The DDS transports of the machine's own processes, on request (`./pkm up --udp-only`): UDP only,
never Fast DDS's shared memory.

Why (issue 9, "a loop that never waits on a subscriber"): Fast DDS's shared-memory transport,
which rmw_fastrtps turns on for every participant of the LOCALHOST discovery range and which
Fast DDS uses by default otherwise, marks the port of a subscriber that has not read for 1 s as
dead. A writer publishing to that subscriber then reopens the port and waits for its listener,
up to 1 s a try and two tries, inside the publish call. Measured here with a subscriber of every
stream SIGSTOPped for 5 s (Ctrl-Z on `ros2 topic echo` does the same): the control loop 2.0 s
late, 1 249 periods skipped, every stream silent for 2 s. Over UDP a subscriber that does not
read only fills its own socket buffer, and the excess is dropped.

Why not by default: it costs the loops. Each publish then sends one UDP datagram per subscriber
(recorder, viewer, clients) from the loop thread, and on loopback the sender's thread also runs
the receiving side of the network stack. `bench_ros.py --moves 20 --layouts multi --rates 500
--foxglove`, three pairs alternated with shared memory (December 18): 446, 273, 351 Hz held
against 499.9, 401, 499.2 Hz; the controller's mean step 0.93-1.38 ms against 0.55-1.35 ms; the
machine nodes 118-133 % of a core against 98-127 %; 19 of 20 moves faulted in one run.

What the machine's processes get with udp_only, from the variables the user set (pure: the
launcher puts it into the environment of every process it starts; the launch file into each
node's):

- LOCALHOST (the default): ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT, under which rmw_fastrtps
  applies the XML profile as it is, and config/fastdds_machine_loopback.xml: UDP on 127.0.0.1
  only, unicast discovery on the participant ports of 127.0.0.1 as LOCALHOST does, so clients
  (which keep LOCALHOST and shared memory among themselves) find the machine as before.
- SUBNET or unset (rmw's default range; `./pkm up --network`): FASTDDS_BUILTIN_TRANSPORTS=UDPv4,
  which Fast DDS honours there (rmw leaves the built-in transports alone).
- Left as the user set them: their own FASTRTPS_DEFAULT_PROFILES_FILE, ROS_STATIC_PEERS (which
  only LOCALHOST and SUBNET apply), FASTDDS_BUILTIN_TRANSPORTS, the OFF and SYSTEM_DEFAULT
  ranges, and a non-Fast DDS RMW_IMPLEMENTATION.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

DISCOVERY_PROFILE = "fastdds_discovery.xml"
"""The profile scripts/env.sh sets for every pkm process (announcements every 0.2 s)."""
MACHINE_LOOPBACK_PROFILE = "fastdds_machine_loopback.xml"
"""The machine processes' profile in this-host-only discovery: the same announcements, UDP on
127.0.0.1 only."""
FASTDDS_RMWS = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")
"""RMW_IMPLEMENTATION values that mean Fast DDS (unset: Jazzy's default)."""
DEFAULT_DESCRIPTION = ("as the environment sets them (rmw_fastrtps: shared memory and UDP; --udp-only "
                       "leaves shared memory out)")
"""How `./pkm up` names the transport when udp_only is off."""


@dataclass(frozen=True)
class MachineTransport:
    """What the machine's processes run with: variables to set over the user's, and in words."""

    environment: dict[str, str]
    description: str


def _is_ours(profile: str, config_dir: Path) -> bool:
    """Whether a FASTRTPS_DEFAULT_PROFILES_FILE value is pkm's discovery profile (any copy of it:
    the source tree's or an install's), not a profile of the user's."""
    if not profile:
        return True
    try:
        return Path(profile).read_bytes() == (config_dir / DISCOVERY_PROFILE).read_bytes()
    except OSError:
        return False


def machine_transport(environ: Mapping[str, str], config_dir: Path, udp_only: bool) -> MachineTransport:
    """The transport settings of the machine's processes for the user's environment `environ`;
    config_dir holds the XML profiles (launcher.CONFIG_DIR). Without udp_only: nothing changed."""
    if not udp_only:
        return MachineTransport({}, DEFAULT_DESCRIPTION)
    scope = environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    kept = "the transports the environment sets"
    if environ.get("RMW_IMPLEMENTATION", "") not in FASTDDS_RMWS:
        return MachineTransport({}, f"{kept} (not Fast DDS)")
    if not _is_ours(environ.get("FASTRTPS_DEFAULT_PROFILES_FILE", ""), config_dir):
        return MachineTransport({}, f"{kept} (your FASTRTPS_DEFAULT_PROFILES_FILE)")
    if environ.get("FASTDDS_BUILTIN_TRANSPORTS", ""):
        return MachineTransport({}, f"{kept} (FASTDDS_BUILTIN_TRANSPORTS)")
    if environ.get("ROS_STATIC_PEERS", "") and scope == "LOCALHOST":
        return MachineTransport({}, "shared memory and UDP (rmw's LOCALHOST with static peers)")
    if scope == "LOCALHOST":
        profile = str(config_dir / MACHINE_LOOPBACK_PROFILE)
        return MachineTransport({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
                                 "FASTRTPS_DEFAULT_PROFILES_FILE": profile},
                                "UDP on 127.0.0.1 only, no shared memory")
    if scope in ("", "SUBNET"):
        return MachineTransport({"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}, "UDP only, no shared memory")
    return MachineTransport({}, f"{kept} ({scope})")
