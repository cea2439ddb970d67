"""Message definitions, type hashes and offered_qos_profiles as rosbag2 (Jazzy) writes them."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from pkm_controller import errors
from pkm_controller.bag import qos, schemas

DELIMITER = "=" * 80


def share() -> Path:
    for prefix in os.environ["AMENT_PREFIX_PATH"].split(":"):
        if (Path(prefix) / "share" / "diagnostic_msgs").is_dir():
            return Path(prefix) / "share"
    raise AssertionError("no common_interfaces under AMENT_PREFIX_PATH")


def test_full_definition_is_root_text_then_each_dependency_once_depth_first_sorted():
    text = schemas.full_definition("diagnostic_msgs/msg/DiagnosticArray").text
    root = (share() / "diagnostic_msgs" / "msg" / "DiagnosticArray.msg").read_text()
    assert text.startswith(root)  # the file as it is, comments kept
    headers = [line for line in text.split("\n") if line.startswith("MSG: ")]
    # DiagnosticArray depends on DiagnosticStatus (-> KeyValue) and std_msgs/Header (-> Time):
    # rosbag2 visits a file's dependencies in sorted order, depth first, each type once.
    assert headers == ["MSG: diagnostic_msgs/DiagnosticStatus", "MSG: diagnostic_msgs/KeyValue",
                       "MSG: std_msgs/Header", "MSG: builtin_interfaces/Time"]
    assert text.count(DELIMITER + "\nMSG: ") == 4
    key_value = (share() / "diagnostic_msgs" / "msg" / "KeyValue.msg").read_text()
    assert f"\n{DELIMITER}\nMSG: diagnostic_msgs/KeyValue\n{key_value}" in text


def test_custom_type_definition_parses_in_rosbags():
    from rosbags.typesys import get_types_from_msg

    definition = schemas.full_definition("pkm_interfaces/msg/ControllerState")
    assert definition.type_name == "pkm_interfaces/msg/ControllerState"
    assert definition.encoding == "ros2msg"
    # Time is a dependency of both the root and Header: written once.
    assert definition.text.count("MSG: builtin_interfaces/Time") == 1
    types = get_types_from_msg(definition.text, definition.type_name)
    assert {"pkm_interfaces/msg/ControllerState", "std_msgs/msg/Header",
            "builtin_interfaces/msg/Time"} <= set(types)


def test_type_hash_comes_from_the_rosidl_json():
    # REP 2011's hash of std_msgs/msg/String, as published in ROS 2 Jazzy.
    assert schemas.type_hash("std_msgs/msg/String") == (
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18")
    expected = json.loads((share() / "sensor_msgs" / "msg" / "JointState.json").read_text())
    assert schemas.type_hash("sensor_msgs/JointState") == expected["type_hashes"][0]["hash_string"]
    assert schemas.type_hash("no_such_pkg/msg/Nothing") == ""


def test_unknown_or_malformed_types_are_errors():
    with pytest.raises(errors.BagError):
        schemas.full_definition("no_such_pkg/msg/Nothing")
    with pytest.raises(errors.InputError):
        schemas.split_type_name("not a type")


def test_offered_qos_yaml_has_rosbag2s_layout():
    profile = qos.QosProfileData(history="unknown", depth=0, reliability="reliable",
                                 durability="transient_local")
    assert qos.to_yaml([profile]) == (
        "- history: unknown\n"
        "  depth: 0\n"
        "  reliability: reliable\n"
        "  durability: transient_local\n"
        "  deadline:\n"
        "    sec: 9223372036\n"
        "    nsec: 854775807\n"
        "  lifespan:\n"
        "    sec: 9223372036\n"
        "    nsec: 854775807\n"
        "  liveliness: automatic\n"
        "  liveliness_lease_duration:\n"
        "    sec: 9223372036\n"
        "    nsec: 854775807\n"
        "  avoid_ros_namespace_conventions: false")
    assert qos.to_yaml([]) == "[]"


durations = st.one_of(st.just(qos.INFINITE), st.tuples(st.integers(0, 10**6), st.integers(1, 999_999_999)))
profiles = st.builds(
    qos.QosProfileData,
    history=st.sampled_from(["keep_last", "keep_all", "unknown", "system_default"]),
    depth=st.integers(0, 100000),
    reliability=st.sampled_from(["reliable", "best_effort", "system_default"]),
    durability=st.sampled_from(["volatile", "transient_local"]),
    deadline=durations, lifespan=durations,
    liveliness=st.sampled_from(["automatic", "manual_by_topic"]),
    liveliness_lease_duration=durations, avoid_ros_namespace_conventions=st.booleans())


@given(st.lists(profiles, max_size=4))
def test_offered_qos_round_trips(values):
    assert qos.parse_profiles(qos.to_yaml(values)) == values


def test_metadata_version_8_integer_policies_are_read():
    legacy = ("- history: 1\n  depth: 5\n  reliability: 1\n  durability: 2\n"
              "  deadline: {sec: 2147483647, nsec: 4294967295}\n"
              "  lifespan: {sec: 0, nsec: 0}\n  liveliness: 1\n"
              "  liveliness_lease_duration: {sec: 0, nsec: 0}\n  avoid_ros_namespace_conventions: false\n")
    (profile,) = qos.parse_profiles(legacy)
    assert (profile.history, profile.reliability, profile.durability) == ("keep_last", "reliable", "volatile")
    assert profile.deadline == qos.INFINITE  # Fast DDS's Foxy "infinite" is normalised


def test_request_and_replay_offer_follow_rosbag2s_adaptation():
    reliable = qos.QosProfileData(reliability="reliable", durability="transient_local")
    best_effort = qos.QosProfileData(reliability="best_effort", durability="volatile")
    mixed = qos.request_for_offers([reliable, best_effort], 100)
    assert (mixed.reliability, mixed.durability) == ("best_effort", "volatile")
    latched = qos.request_for_offers([reliable, reliable], 100)
    assert (latched.reliability, latched.durability, latched.depth) == ("reliable", "transient_local", 100)
    recorded = qos.QosProfileData(history="unknown", depth=0, reliability="best_effort")
    offer = qos.offer_for_replay([recorded], 50)
    assert (offer.history, offer.depth, offer.reliability) == ("keep_last", 50, "best_effort")
    # Publishers that disagree: rosbag2's default offer (reliable).
    assert qos.offer_for_replay([reliable, best_effort], 10).reliability == "reliable"


def test_bad_qos_text_is_a_bag_error():
    with pytest.raises(errors.BagError):
        qos.parse_profiles("{not: a list}")
    with pytest.raises(errors.BagError):
        qos.parse_profiles("- reliability: sometimes\n")
