"""`offered_qos_profiles`: the publishers' QoS as rosbag2 (Jazzy, metadata version 9) stores it.

rosbag2 serialises a list of profiles with yaml-cpp (rosbag2_storage/qos.cpp): one block sequence
item per publisher, keys in the order history, depth, reliability, durability, deadline, lifespan,
liveliness, liveliness_lease_duration, avoid_ros_namespace_conventions; policies as rmw's short
strings ("keep_last", "reliable", "volatile", "automatic", "unknown"), durations as {sec, nsec}
with RMW_DURATION_INFINITE written as sec 9223372036, nsec 854775807. The channel metadata holds
that YAML text; the `rosbag2` metadata record holds the same list as YAML structure.

Plain data only (no rclpy): the recorder converts rclpy's QoSProfile with `from_rclpy_profile`,
which reads attributes by duck typing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

from pkm_controller import errors

INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807
INFINITE: tuple[int, int] = (INFINITE_SEC, INFINITE_NSEC)
# Foxy-era "infinite" values that rosbag2 still maps to RMW_DURATION_INFINITE when reading.
_LEGACY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF), (9223372036, 854775807)}

HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown",
              "best_available")


@dataclass(frozen=True)
class QosProfileData:
    """One offered QoS profile. Durations are (seconds, nanoseconds); INFINITE when unset."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: str = "automatic"
    liveliness_lease_duration: tuple[int, int] = INFINITE
    avoid_ros_namespace_conventions: bool = False

    def as_dict(self) -> dict[str, Any]:
        """The profile as the YAML mapping rosbag2 writes (same key order)."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": {"sec": self.deadline[0], "nsec": self.deadline[1]},
            "lifespan": {"sec": self.lifespan[0], "nsec": self.lifespan[1]},
            "liveliness": self.liveliness,
            "liveliness_lease_duration": {"sec": self.liveliness_lease_duration[0],
                                          "nsec": self.liveliness_lease_duration[1]},
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


def duration_from_ns(nanoseconds: int) -> tuple[int, int]:
    """(sec, nsec) of a duration in ns; 0 (rmw's "unspecified") and huge values -> INFINITE."""
    if nanoseconds <= 0 or nanoseconds >= INFINITE_SEC * 1_000_000_000:
        return INFINITE
    return nanoseconds // 1_000_000_000, nanoseconds % 1_000_000_000


def _normalise_duration(sec: int, nsec: int) -> tuple[int, int]:
    if (sec, nsec) in _LEGACY_INFINITE or (sec == 0 and nsec == 0) or sec >= 0x7FFFFFFF:
        return INFINITE
    return sec, nsec


def _policy_name(value: Any, allowed: tuple[str, ...]) -> str:
    """rmw short name of an rclpy policy enum member (KEEP_LAST -> "keep_last")."""
    name = str(getattr(value, "name", value)).lower()
    return name if name in allowed else "unknown"


def from_rclpy_profile(profile: Any) -> QosProfileData:
    """QosProfileData of an rclpy QoSProfile (duck-typed, so this module needs no rclpy)."""
    def duration(attribute: str) -> tuple[int, int]:
        value = getattr(profile, attribute)
        return duration_from_ns(int(getattr(value, "nanoseconds", 0)))

    return QosProfileData(
        history=_policy_name(profile.history, HISTORY),
        depth=int(profile.depth),
        reliability=_policy_name(profile.reliability, RELIABILITY),
        durability=_policy_name(profile.durability, DURABILITY),
        deadline=duration("deadline"),
        lifespan=duration("lifespan"),
        liveliness=_policy_name(profile.liveliness, LIVELINESS),
        liveliness_lease_duration=duration("liveliness_lease_duration"),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def to_yaml(profiles: list[QosProfileData]) -> str:
    """The YAML text rosbag2 puts in a channel's `offered_qos_profiles` (yaml-cpp's layout).

    An empty list is "[]" (as yaml-cpp dumps an empty sequence); no trailing newline.
    """
    if not profiles:
        return "[]"
    lines: list[str] = []
    for profile in profiles:
        first = True
        for key, value in profile.as_dict().items():
            lead = "- " if first else "  "
            first = False
            if isinstance(value, dict):
                lines.append(f"{lead}{key}:")
                lines.extend(f"    {sub}: {subvalue}" for sub, subvalue in value.items())
            elif isinstance(value, bool):
                lines.append(f"{lead}{key}: {'true' if value else 'false'}")
            else:
                lines.append(f"{lead}{key}: {value}")
    return "\n".join(lines)


def _enum_text(raw: Any, allowed: tuple[str, ...], source: str) -> str:
    if isinstance(raw, int) and not isinstance(raw, bool):
        # Metadata version <= 8 stored rmw enum values as integers (same order as `allowed`).
        return allowed[raw] if 0 <= raw < len(allowed) else "unknown"
    text = str(raw).lower()
    if text not in allowed:
        raise errors.BagError(f"{source}: unknown QoS policy value {raw!r}")
    return text


def parse_profiles(document: Any, source: str = "offered_qos_profiles") -> list[QosProfileData]:
    """Profiles from YAML text (channel metadata) or an already-parsed list (bag metadata).

    Raises BagError on text that is not a list of profiles.
    """
    if isinstance(document, str):
        if not document.strip():
            return []
        try:
            document = yaml.safe_load(document)
        except yaml.YAMLError as error:
            raise errors.BagError(f"{source}: not YAML: {error}") from error
    if document is None:
        return []
    if not isinstance(document, list):
        raise errors.BagError(f"{source}: expected a list of QoS profiles, got {type(document).__name__}")
    profiles = []
    for entry in document:
        if not isinstance(entry, dict):
            raise errors.BagError(f"{source}: a QoS profile must be a mapping, got {entry!r}")

        def duration(key: str, item: dict[str, Any] = entry) -> tuple[int, int]:
            value = item.get(key) or {}
            return _normalise_duration(int(value.get("sec", 0)), int(value.get("nsec", 0)))

        profiles.append(QosProfileData(
            history=_enum_text(entry.get("history", "keep_last"), HISTORY, source),
            depth=int(entry.get("depth", 0)),
            reliability=_enum_text(entry.get("reliability", "reliable"), RELIABILITY, source),
            durability=_enum_text(entry.get("durability", "volatile"), DURABILITY, source),
            deadline=duration("deadline"),
            lifespan=duration("lifespan"),
            liveliness=_enum_text(entry.get("liveliness", "automatic"), LIVELINESS, source),
            liveliness_lease_duration=duration("liveliness_lease_duration"),
            avoid_ros_namespace_conventions=bool(entry.get("avoid_ros_namespace_conventions", False)),
        ))
    return profiles


def request_for_offers(offers: list[QosProfileData], depth: int) -> QosProfileData:
    """The QoS a recorder requests to receive from all these publishers (rosbag2's adaptation).

    Reliable only if every publisher offers reliable, transient local only if every publisher
    offers it; deadline and liveliness left unspecified so that every offer is compatible.
    """
    reliable = bool(offers) and all(p.reliability == "reliable" for p in offers)
    transient = bool(offers) and all(p.durability == "transient_local" for p in offers)
    return QosProfileData(history="keep_last", depth=depth,
                          reliability="reliable" if reliable else "best_effort",
                          durability="transient_local" if transient else "volatile")


def offer_for_replay(recorded: list[QosProfileData], depth: int) -> QosProfileData:
    """The QoS a player offers for a recorded topic (rosbag2's adapt_offer_to_recorded_offers).

    The recorded profile when all publishers agreed on the policies that matter for matching
    (reliability, durability, deadline, liveliness); rosbag2's default (reliable, volatile)
    otherwise. History becomes keep_last with the given depth, since DDS discovery does not carry
    the publisher's history (recorded as "unknown", depth 0).
    """
    default = QosProfileData(depth=depth)
    if not recorded:
        return default
    first = recorded[0]

    def key(p: QosProfileData) -> tuple[object, ...]:
        return (p.reliability, p.durability, p.deadline, p.liveliness, p.liveliness_lease_duration)

    if any(key(p) != key(first) for p in recorded[1:]):
        return default
    reliability = first.reliability if first.reliability in ("reliable", "best_effort") else "reliable"
    durability = first.durability if first.durability in ("volatile", "transient_local") else "volatile"
    return QosProfileData(history="keep_last", depth=depth, reliability=reliability,
                          durability=durability, deadline=first.deadline, lifespan=first.lifespan,
                          liveliness=first.liveliness if first.liveliness in ("automatic", "manual_by_topic")
                          else "automatic",
                          liveliness_lease_duration=first.liveliness_lease_duration)
