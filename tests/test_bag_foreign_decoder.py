"""A second, independent client of our bags: the MCAP project's own ROS 2 decoder
(`mcap_ros2.decoder`), which, like Foxglove, knows no message types and decodes every message from
the `ros2msg` schema embedded in the bag alone. It therefore checks the concatenated definitions
(custom `pkm_interfaces` types and their dependencies included) as a viewer sees them, and its
results must equal rosbags' (which decodes with the types registered from the `.msg` files)."""

from __future__ import annotations

import types
from pathlib import Path
from typing import Any

from conftest import REPO_ROOT
from test_recorder_support import decode_bag, to_plain

REFERENCE_BAG = REPO_ROOT / "bags" / "reference" / "reference_moves.mcap"


def _plain(value: Any) -> Any:
    if isinstance(value, types.SimpleNamespace):
        return {name: _plain(getattr(value, name)) for name in value.__slots__}  # type: ignore[attr-defined]
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return to_plain(value)


def decode_with_embedded_schemas(path: Path) -> dict[str, list[Any]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list[Any]] = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, _message, decoded in reader.iter_decoded_messages():
            assert schema is not None and schema.encoding == "ros2msg"
            assert channel.message_encoding == "cdr"
            out.setdefault(channel.topic, []).append(_plain(decoded))
    return out


def test_reference_bag_decodes_from_its_own_schemas_like_rosbags():
    by_schema = decode_with_embedded_schemas(REFERENCE_BAG)
    by_rosbags = {topic: [plain for _t, _p, plain in messages]
                  for topic, messages in decode_bag(REFERENCE_BAG).items()}
    assert set(by_schema) == set(by_rosbags)
    assert {"/pkm/tool_setpoint", "/pkm_controller/joint_trajectory", "/diagnostics"} <= set(by_schema)
    for topic, messages in by_rosbags.items():
        assert by_schema[topic] == messages, topic
