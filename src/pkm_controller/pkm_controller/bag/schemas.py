"""Message definitions and type hashes of installed ROS 2 interface packages, as rosbag2 stores them.

rosbag2 (rosbag2_cpp's LocalMessageDefinitionSource, Jazzy) stores for each topic type the
*complete* `ros2msg` definition: the root `.msg` file's text as it is on disk (comments kept),
then, depth first, for every dependency not yet written (dependencies of one file visited in
sorted order of their names): a newline, a line of 80 '=', a line `MSG: <name>` with the name as
it is spelled in the referencing file (`std_msgs/Header`; a same-package type gets its package
prefixed) and that dependency's text. This module reproduces that byte for byte.

Type hashes (REP 2011, `RIHS01_<sha256>`) are read from the `share/<pkg>/msg/<Type>.json` files
that rosidl generates next to the `.msg` files; no hash is computed here.
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from pkm_controller import errors

DELIMITER_LINE = "=" * 80
# Field types of a .msg definition: the first word of a line ("foo_msgs/Bar" in "foo_msgs/Bar[] bar").
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVE_TYPES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string",
})
_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TWO_PART = re.compile(rf"^({_NAME})/({_NAME})$")
_THREE_PART = re.compile(rf"^({_NAME})/({_NAME})/({_NAME})$")


def ament_prefixes() -> list[Path]:
    """The install prefixes of AMENT_PREFIX_PATH, in order (first wins)."""
    raw = os.environ.get("AMENT_PREFIX_PATH", "")
    return [Path(p) for p in raw.split(os.pathsep) if p]


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """("pkg", "msg", "Type") of "pkg/msg/Type" or "pkg/Type"; InputError on anything else."""
    match = _THREE_PART.match(type_name)
    if match:
        return match.group(1), match.group(2), match.group(3)
    match = _TWO_PART.match(type_name)
    if match:
        return match.group(1), "msg", match.group(2)
    raise errors.InputError(f"not a ROS interface type name: {type_name!r}")


def normalise_type_name(type_name: str) -> str:
    """"pkg/msg/Type" for "pkg/Type" or "pkg/msg/Type"."""
    package, namespace, name = split_type_name(type_name)
    return f"{package}/{namespace}/{name}"


def find_interface_file(type_name: str, suffix: str) -> Path | None:
    """share/<pkg>/<ns>/<Type><suffix> in the first prefix that has it, or None."""
    package, namespace, name = split_type_name(type_name)
    for prefix in ament_prefixes():
        candidate = prefix / "share" / package / namespace / f"{name}{suffix}"
        if candidate.is_file():
            return candidate
    return None


def msg_dependencies(text: str, package: str) -> set[str]:
    """Names of the non-primitive field types of a .msg text, as rosbag2 parses them."""
    found: set[str] = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        found.add(field_type if "/" in field_type else f"{package}/{field_type}")
    return found


@dataclass(frozen=True)
class MessageDefinition:
    """A topic type's definition as stored in the bag: encoding "ros2msg" and the full text."""

    type_name: str
    encoding: str
    text: str


@lru_cache(maxsize=256)
def _msg_text(type_name: str) -> str:
    path = find_interface_file(type_name, ".msg")
    if path is None:
        raise errors.BagError(
            f"no .msg definition of {type_name} under AMENT_PREFIX_PATH "
            f"({os.environ.get('AMENT_PREFIX_PATH', '<unset>')})")
    return path.read_text(encoding="utf-8")


@lru_cache(maxsize=256)
def full_definition(type_name: str) -> MessageDefinition:
    """The complete `ros2msg` definition of a message type, as rosbag2 writes it into a schema.

    Raises BagError when the type's `.msg` file (or one of its dependencies') is not installed.
    """
    return MessageDefinition(normalise_type_name(type_name), "ros2msg",
                             _with_dependencies(type_name, _msg_text(type_name)))


def _with_dependencies(type_name: str, root_text: str) -> str:
    """root_text followed by every dependency's text, depth first, as rosbag2 concatenates them."""
    seen: set[str] = set()

    def append_recursive(name: str, text: str, depth: int) -> str:
        if depth <= 0:
            raise errors.BagError(f"definition of {type_name} nests too deeply")
        package = split_type_name(name)[0]
        result = text
        for dependency in sorted(msg_dependencies(text, package)):
            if dependency not in seen:
                seen.add(dependency)
                result += f"\n{DELIMITER_LINE}\nMSG: {dependency}\n"
                result += append_recursive(dependency, _msg_text(dependency), depth - 1)
        return result

    return append_recursive(type_name, root_text, 50)


SERVICE_SEPARATOR = re.compile(r"^---[ \t]*$", re.MULTILINE)


@lru_cache(maxsize=64)
def service_definitions(type_name: str) -> tuple[MessageDefinition, MessageDefinition]:
    """The complete `ros2msg` definitions of a service's request and response, named
    "pkg/srv/Type_Request" and "pkg/srv/Type_Response" (as rosidl names the generated messages and
    as foxglove_bridge advertises a service's schemas): each part of the `.srv` file with its
    dependencies appended as `full_definition` appends them.

    Raises BagError when the `.srv` file (or a dependency's `.msg`) is not installed.
    """
    package, namespace, name = split_type_name(type_name)
    if namespace != "srv":
        raise errors.InputError(f"not a service type name: {type_name!r}")
    path = find_interface_file(type_name, ".srv")
    if path is None:
        raise errors.BagError(
            f"no .srv definition of {type_name} under AMENT_PREFIX_PATH "
            f"({os.environ.get('AMENT_PREFIX_PATH', '<unset>')})")
    parts = SERVICE_SEPARATOR.split(path.read_text(encoding="utf-8"), maxsplit=1)
    if len(parts) != 2:
        raise errors.BagError(f"{path}: no '---' line between request and response")
    request, response = (f"{package}/srv/{name}_{suffix}" for suffix in ("Request", "Response"))
    return (MessageDefinition(request, "ros2msg", _with_dependencies(request, parts[0].rstrip("\n") + "\n")),
            MessageDefinition(response, "ros2msg", _with_dependencies(response, parts[1].lstrip("\n"))))


@lru_cache(maxsize=256)
def type_hash(type_name: str) -> str:
    """The RIHS01 hash of a type from its installed .json, or "" when there is none."""
    path = find_interface_file(type_name, ".json")
    if path is None:
        return ""
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    wanted = normalise_type_name(type_name)
    for entry in document.get("type_hashes", []):
        if entry.get("type_name") == wanted:
            return str(entry.get("hash_string", ""))
    return ""


def split_definition(text: str) -> list[tuple[str, str]]:
    """Split a full `ros2msg` definition into (type name, text) parts; the root's name is ""."""
    parts: list[tuple[str, str]] = []
    current_name = ""
    current: list[str] = []
    lines = text.split("\n")
    index = 0
    while index < len(lines):
        line = lines[index]
        if line == DELIMITER_LINE and index + 1 < len(lines) and lines[index + 1].startswith("MSG: "):
            parts.append((current_name, "\n".join(current)))
            current_name = lines[index + 1][len("MSG: "):].strip()
            current = []
            index += 2
            continue
        current.append(line)
        index += 1
    parts.append((current_name, "\n".join(current)))
    return parts


def message_class(type_name: str) -> type:
    """The generated Python class of "pkg/msg/Type" (imports `pkg.msg`; needs the ROS env).

    Raises InputError when the package or the type is not installed.
    """
    import importlib

    package, namespace, name = split_type_name(type_name)
    try:
        module = importlib.import_module(f"{package}.{namespace}")
        cls: type = getattr(module, name)
        return cls
    except (ImportError, AttributeError) as error:
        raise errors.InputError(f"message type {type_name} is not installed: {error}") from error
