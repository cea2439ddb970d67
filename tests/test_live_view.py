"""The live view's tables (live_view.py, ROS-free): every machine topic is a channel with the bag's
full ros2msg definition, the services carry their .srv parts, a missing definition is reported as
data; the launcher's and the CLI's side of `--foxglove`."""

from __future__ import annotations

import pytest

from pkm_controller import errors, live_view, parameters, topics
from pkm_controller.bag import schemas
from pkm_controller.launcher import LaunchOptions, viewer_argv


def test_every_machine_topic_is_a_channel_with_the_bags_definition():
    channels, problems = live_view.channel_table()
    assert problems == []
    assert [c.topic for c in channels] == [spec.name for spec in topics.MACHINE_TOPICS]
    for channel, spec in zip(channels, topics.MACHINE_TOPICS, strict=True):
        assert channel.type_name == schemas.normalise_type_name(spec.type)
        # The same text the recorder writes into a bag's schema record, dependencies included.
        assert channel.schema == schemas.full_definition(spec.type)
        assert channel.schema.encoding == live_view.SCHEMA_ENCODING == "ros2msg"
    joint_states = next(c for c in channels if c.topic == topics.JOINT_STATES.name)
    assert "MSG: std_msgs/Header" in joint_states.schema.text
    assert "MSG: builtin_interfaces/Time" in joint_states.schema.text


def test_a_topic_whose_type_is_not_installed_is_reported_not_raised():
    missing = topics.TopicSpec("/nowhere", "no_such_pkg/msg/Nothing", topics.COMMAND_QOS, "test")
    channels, problems = live_view.channel_table([topics.JOINT_STATES, missing])
    assert [c.topic for c in channels] == [topics.JOINT_STATES.name]
    assert len(problems) == 1 and "/nowhere" in problems[0] and "no_such_pkg/msg/Nothing" in problems[0]


def test_control_rate_streams_are_viewed_best_effort_and_the_rest_with_their_own_qos():
    for spec in topics.MACHINE_TOPICS:
        qos = live_view.view_qos(spec)
        if spec.qos is topics.STREAM_QOS:
            assert not qos.reliable and not qos.transient_local
        else:
            assert qos is spec.qos


def test_services_carry_the_request_and_response_of_their_srv_file():
    services, problems = live_view.service_table()
    assert problems == []
    assert [(s.name, s.type_name) for s in services] == list(live_view.VIEW_SERVICES)
    by_name = {s.name: s for s in services}
    enable = by_name[topics.CONTROLLER_ENABLE[0]]
    assert enable.request.type_name == "std_srvs/srv/SetBool_Request"
    assert enable.response.type_name == "std_srvs/srv/SetBool_Response"
    assert "bool data" in enable.request.text and "---" not in enable.request.text
    assert [line.split("#")[0].split() for line in enable.response.text.splitlines()] == [
        ["bool", "success"], ["string", "message"]]
    halt = by_name[topics.CONTROLLER_HALT[0]]
    assert halt.request.type_name == "std_srvs/srv/Trigger_Request"
    assert "bool" not in halt.request.text  # an empty request (only its comment)
    assert topics.CONTROLLER_RESUME[0] in by_name


def test_a_missing_service_definition_is_reported_not_raised():
    services, problems = live_view.service_table([("/x", "no_such_pkg/srv/Nothing")])
    assert services == [] and len(problems) == 1 and "/x" in problems[0]
    with pytest.raises(errors.InputError):
        schemas.service_definitions("pkm_interfaces/msg/ToolSetpoint")


def test_parameter_names_follow_foxglove_bridge():
    name = live_view.parameter_name(topics.CONTROLLER_NODE, "control_rate_hz")
    assert name == "/pkm_controller.control_rate_hz"
    assert live_view.split_parameter_name(name) == (topics.CONTROLLER_NODE, "control_rate_hz")
    assert live_view.split_parameter_name("diagnostic_updater.period") is None
    assert live_view.split_parameter_name("/node_only") is None


def test_server_address():
    assert live_view.server_address("127.0.0.1", 8765) == "ws://127.0.0.1:8765"
    assert live_view.server_address("::1", 9000) == "ws://[::1]:9000"


def test_the_viewer_binds_to_localhost_unless_asked():
    assert parameters.VIEWER["host"].default == live_view.DEFAULT_HOST == "127.0.0.1"
    assert parameters.VIEWER["port"].default == live_view.DEFAULT_PORT == 8765
    assert parameters.VIEWER["port"].problem(70000) != ""
    argv = viewer_argv(LaunchOptions(foxglove=True))
    assert argv[argv.index("--ros-args"):] == [
        "--ros-args", "-r", f"__node:={topics.VIEWER_NODE}", "-p", "host:=127.0.0.1", "-p", "port:=8765"]
    argv = viewer_argv(LaunchOptions(foxglove=True, foxglove_host="0.0.0.0", foxglove_port=0))
    assert "host:=0.0.0.0" in argv and "port:=0" in argv


def test_the_cli_flags_of_up_and_view():
    from pkm_controller.cli.main import build_parser
    from pkm_controller.cli.verb import discover_verbs

    parser = build_parser(discover_verbs())
    args = parser.parse_args(["up", "--foxglove", "--foxglove-port", "9001"])
    assert args.foxglove and args.foxglove_port == 9001 and args.foxglove_host is None
    assert not parser.parse_args(["up"]).foxglove
    args = parser.parse_args(["view", "--host", "0.0.0.0", "--port", "0"])
    assert args.foxglove_host == "0.0.0.0" and args.foxglove_port == 0
    with pytest.raises(SystemExit):
        parser.parse_args(["view", "--port", "65536"])


def test_the_tables_need_neither_rclpy_nor_foxglove():
    import json
    import subprocess
    import sys

    probe = ("import json, sys; import pkm_controller.live_view; "
             "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules} & {'rclpy', 'foxglove'})))")
    out = subprocess.run([sys.executable, "-c", probe], check=True, capture_output=True, text=True,
                         timeout=60)
    assert json.loads(out.stdout) == []
