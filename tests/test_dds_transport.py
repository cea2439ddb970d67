"""The machine processes' DDS transport settings (pkm_controller.dds_transport), pure: which
variables `./pkm up --udp-only` sets over the user's, and the loopback profile it points Fast DDS
at."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from pkm_controller import dds_transport
from pkm_controller.launcher import CONFIG_DIR

NS = {"p": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
OURS = str(CONFIG_DIR / dds_transport.DISCOVERY_PROFILE)


def test_localhost_gets_the_loopback_profile_under_the_system_default_range():
    environ = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "FASTRTPS_DEFAULT_PROFILES_FILE": OURS}
    transport = dds_transport.machine_transport(environ, CONFIG_DIR, True)
    assert transport.environment == {
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(CONFIG_DIR / dds_transport.MACHINE_LOOPBACK_PROFILE)}
    assert "127.0.0.1" in transport.description


@pytest.mark.parametrize("scope", ["", "LOCALHOST", "SUBNET"])
def test_by_default_nothing_changes(scope):
    transport = dds_transport.machine_transport({"ROS_AUTOMATIC_DISCOVERY_RANGE": scope}, CONFIG_DIR, False)
    assert transport.environment == {}
    assert "shared memory" in transport.description


@pytest.mark.parametrize("scope", ["", "SUBNET"])
def test_subnet_gets_udp_only_builtin_transports(scope):
    transport = dds_transport.machine_transport({"ROS_AUTOMATIC_DISCOVERY_RANGE": scope}, CONFIG_DIR, True)
    assert transport.environment == {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


def test_a_copy_of_our_discovery_profile_counts_as_ours(tmp_path):
    copy = tmp_path / "installed.xml"
    copy.write_bytes((CONFIG_DIR / dds_transport.DISCOVERY_PROFILE).read_bytes())
    environ = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "FASTRTPS_DEFAULT_PROFILES_FILE": str(copy)}
    transport = dds_transport.machine_transport(environ, CONFIG_DIR, True)
    assert transport.environment["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"


@pytest.mark.parametrize(("extra", "why"), [
    ({"FASTRTPS_DEFAULT_PROFILES_FILE": "mine.xml"}, "your FASTRTPS_DEFAULT_PROFILES_FILE"),
    ({"ROS_STATIC_PEERS": "192.168.1.5"}, "static peers"),
    ({"FASTDDS_BUILTIN_TRANSPORTS": "SHM"}, "FASTDDS_BUILTIN_TRANSPORTS"),
    ({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, "not Fast DDS"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "OFF"}, "OFF"),
    ({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT"}, "SYSTEM_DEFAULT"),
])
def test_what_the_user_chose_is_left_alone(extra, why):
    environ = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **extra}
    transport = dds_transport.machine_transport(environ, CONFIG_DIR, True)
    assert transport.environment == {}
    assert why in transport.description


def _profile(name: str) -> ET.Element:
    return ET.parse(CONFIG_DIR / name).getroot()


def test_the_loopback_profile_is_udp_on_127_0_0_1_only():
    root = _profile(dds_transport.MACHINE_LOOPBACK_PROFILE)
    (descriptor,) = root.findall("p:transport_descriptors/p:transport_descriptor", NS)
    assert descriptor.findtext("p:type", namespaces=NS) == "UDPv4"
    assert [a.text for a in descriptor.findall("p:interfaceWhiteList/p:address", NS)] == ["127.0.0.1"]
    (participant,) = root.findall("p:participant", NS)
    assert participant.get("is_default_profile") == "true"
    rtps = participant.find("p:rtps", NS)
    assert rtps is not None
    assert rtps.findtext("p:useBuiltinTransports", namespaces=NS) == "false"
    assert [t.text for t in rtps.findall("p:userTransports/p:transport_id", NS)] == \
        [descriptor.findtext("p:transport_id", namespaces=NS)]
    for locators in ("metatrafficUnicastLocatorList", "initialPeersList"):
        assert [a.text for a in rtps.findall(f"p:builtin/p:{locators}/p:locator/p:udpv4/p:address", NS)] == \
            ["127.0.0.1"], locators
    assert rtps.find("p:builtin/p:metatrafficMulticastLocatorList", NS) is None


def test_both_profiles_announce_at_the_same_period():
    """The announcement period is written in both files (Fast DDS reads one default profile per
    file): they must agree."""
    periods = set()
    for name in (dds_transport.DISCOVERY_PROFILE, dds_transport.MACHINE_LOOPBACK_PROFILE):
        announcement = _profile(name).find(".//p:leaseAnnouncement", NS)
        assert announcement is not None, name
        periods.add(tuple(announcement.findtext(f"p:{unit}", namespaces=NS) for unit in ("sec", "nanosec")))
    assert len(periods) == 1, periods


def test_the_profiles_are_installed():
    setup = (Path(CONFIG_DIR).parent / "setup.py").read_text()
    assert 'glob("config/*.xml")' in setup
