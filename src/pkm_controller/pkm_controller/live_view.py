"""What the live view (`./pkm up --foxglove`, `./pkm view`) serves, as plain data (no rclpy, no
foxglove): the channel table built from topics.py, the services it offers, the names of the
parameters it shows. nodes/foxglove_node.py turns these into a Foxglove WebSocket server.

As foxglove_bridge does for ROS 2: each topic is a channel with message encoding "cdr" and the
topic type's complete `ros2msg` definition as its schema (the same text the bags carry,
bag/schemas.full_definition), and each message goes out as the raw CDR bytes that arrived, so the
Foxglove app decodes it as a ROS message. Each service is offered with encoding "cdr" and the
request and response definitions of its `.srv` file; parameters are named "<node>.<parameter>"
with the node's fully qualified name, as foxglove_bridge names them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass

from pkm_controller import errors, topics
from pkm_controller.bag import schemas

DEFAULT_HOST = "127.0.0.1"
"""Bind address: this host only, unless the user asks for another (the live view offers halt,
reset and enable to whoever connects)."""
DEFAULT_PORT = 8765
"""Foxglove's default WebSocket port (foxglove_bridge's and the app's default)."""
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
SERVICE_CALL_TIMEOUT_S = 5.0
"""How long a Foxglove service call waits for the ROS service (its discovery and its answer)
before it fails (s); a loaded 2-core host has taken seconds."""
MESSAGE_BACKLOG = 4096
"""Messages the server queues per client before dropping the oldest (~0.6 s of the machine's
~6.5 kHz of streams; the SDK's default 1024 is ~0.15 s, less than a descheduling here)."""

# A viewer may lose a sample of a control-rate stream; the control loops' writers must not keep
# history and wait for acknowledgements on its behalf. So the high-rate streams are taken best
# effort (compatible with the reliable writers), the rest with the topic's own QoS.
STREAM_VIEW_QOS = topics.QosSpec(False, 100, False,
                                 "live view of a control-rate stream: best effort, no acknowledgements "
                                 "asked of the control loops' writers")


@dataclass(frozen=True)
class ViewChannel:
    """One forwarded topic: its name and type, the schema the Foxglove channel carries, and the QoS
    the viewer subscribes with."""

    topic: str
    type_name: str
    schema: schemas.MessageDefinition
    qos: topics.QosSpec


def view_qos(spec: topics.TopicSpec) -> topics.QosSpec:
    """The QoS the viewer subscribes to a topic with: best effort for the control-rate streams."""
    return STREAM_VIEW_QOS if spec.qos is topics.STREAM_QOS else spec.qos


def channel_table(specs: Iterable[topics.TopicSpec] = topics.MACHINE_TOPICS,
                  definition: Callable[[str], schemas.MessageDefinition] = schemas.full_definition,
                  ) -> tuple[list[ViewChannel], list[str]]:
    """The channels of the given topics (default: every machine topic, the recorder's list) and,
    as data, why a topic could not be offered (its type's definition is not installed)."""
    channels: list[ViewChannel] = []
    problems: list[str] = []
    for spec in specs:
        try:
            schema = definition(spec.type)
        except errors.PkmError as error:
            problems.append(f"{spec.name} ({spec.type}) not offered: {error}")
            continue
        type_name = schemas.normalise_type_name(spec.type)
        channels.append(ViewChannel(spec.name, type_name, schema, view_qos(spec)))
    return channels, problems


@dataclass(frozen=True)
class ViewService:
    """One ROS service offered as a Foxglove service of the same name (encoding "cdr")."""

    name: str
    type_name: str
    request: schemas.MessageDefinition
    response: schemas.MessageDefinition


VIEW_SERVICES: tuple[tuple[str, str], ...] = (
    topics.CONTROLLER_HALT, topics.CONTROLLER_RESUME, topics.CONTROLLER_RESET_FAULTS,
    topics.CONTROLLER_ENABLE, topics.PLANT_RESET_FAULTS,
)
"""(name, type) of the services the live view offers (std_srvs types): halt, resume, reset and
enable of the controller, reset of the plant."""


def service_table(services: Iterable[tuple[str, str]] = VIEW_SERVICES,
                  definitions: Callable[[str], tuple[schemas.MessageDefinition, schemas.MessageDefinition]]
                  = schemas.service_definitions) -> tuple[list[ViewService], list[str]]:
    """The services to offer and, as data, why one could not be (its `.srv` is not installed)."""
    table: list[ViewService] = []
    problems: list[str] = []
    for name, type_name in services:
        try:
            request, response = definitions(type_name)
        except errors.PkmError as error:
            problems.append(f"service {name} ({type_name}) not offered: {error}")
            continue
        table.append(ViewService(name, type_name, request, response))
    return table, problems


PARAMETER_NODES: tuple[str, ...] = (
    topics.CONTROLLER_NODE, topics.WATCHDOG_NODE, topics.PLANT_NODE, topics.AGGREGATOR_NODE,
    topics.RECORDER_NODE,
)
"""The nodes whose parameters the live view shows (read-only)."""


def parameter_name(node: str, parameter: str) -> str:
    """"/pkm_controller.control_rate_hz": foxglove_bridge's name of a node's parameter."""
    return f"/{node.lstrip('/')}.{parameter}"


def split_parameter_name(name: str) -> tuple[str, str] | None:
    """(node, parameter) of a name made by `parameter_name`, or None when it is not one."""
    if not name.startswith("/") or "." not in name:
        return None
    node, parameter = name[1:].split(".", 1)
    return (node, parameter) if node and parameter else None


def server_address(host: str, port: int) -> str:
    """The URL a Foxglove client opens: ws://host:port (IPv6 literals bracketed)."""
    shown = f"[{host}]" if ":" in host and not host.startswith("[") else host
    return f"ws://{shown}:{port}"
