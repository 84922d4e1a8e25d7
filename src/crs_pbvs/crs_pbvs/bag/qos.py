"""QoS profiles as rosbag2 stores them (``offered_qos_profiles``), without rclpy.

A profile is the nine DDS QoS fields of ``rmw_qos_profile_t``. Metadata version 9 spells the enums as
lower-case names (``keep_last``, ``reliable``, ``volatile``, ``automatic``) and durations as
``{sec, nsec}``; the infinite duration is ``sec: 9223372036, nsec: 854775807`` (2^63 - 1 ns). The same
list is stored twice: as a YAML list in ``metadata.yaml`` and as YAML text in each MCAP channel's
``offered_qos_profiles`` metadata; readers (rosbags) match a channel to its topic only if both parse to
the same profiles, so both are produced here from one ``QosProfile`` list.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml

from crs_pbvs.bag.errors import BagMetadataError

INFINITE_NS = 2**63 - 1
# rmw enum values (rmw/types.h) -> v9 names; index = enum value.
HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
RELIABILITY = ("system_default", "reliable", "best_effort", "unknown", "best_available")
DURABILITY = ("system_default", "transient_local", "volatile", "unknown", "best_available")
LIVELINESS = ("system_default", "automatic", "manual_by_node", "manual_by_topic", "unknown", "best_available")


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile; durations in nanoseconds (``INFINITE_NS`` = infinite)."""

    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline_ns: int = INFINITE_NS
    lifespan_ns: int = INFINITE_NS
    liveliness: str = "automatic"
    liveliness_lease_duration_ns: int = INFINITE_NS
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        for field, names in (
            ("history", HISTORY),
            ("reliability", RELIABILITY),
            ("durability", DURABILITY),
            ("liveliness", LIVELINESS),
        ):
            if getattr(self, field) not in names:
                raise BagMetadataError(f"QoS {field}: expected one of {names}, got {getattr(self, field)!r}")
        for field in ("depth", "deadline_ns", "lifespan_ns", "liveliness_lease_duration_ns"):
            value = getattr(self, field)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise BagMetadataError(f"QoS {field}: expected an integer >= 0, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        """The v9 mapping of this profile (the order of rosbag2's YAML)."""
        return {
            "history": self.history,
            "depth": self.depth,
            "reliability": self.reliability,
            "durability": self.durability,
            "deadline": _duration_dict(self.deadline_ns),
            "lifespan": _duration_dict(self.lifespan_ns),
            "liveliness": self.liveliness,
            "liveliness_lease_duration": _duration_dict(self.liveliness_lease_duration_ns),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }


def _duration_dict(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _duration_ns(value: Any, field: str) -> int:
    if not isinstance(value, Mapping) or not {"sec", "nsec"} <= set(value):
        raise BagMetadataError(f"QoS {field}: expected a mapping with 'sec' and 'nsec', got {value!r}")
    return int(value["sec"]) * 1_000_000_000 + int(value["nsec"])


def _enum_name(value: Any, names: Sequence[str], field: str) -> str:
    if isinstance(value, bool):
        raise BagMetadataError(f"QoS {field}: expected one of {tuple(names)} or its number, got {value!r}")
    if isinstance(value, int):
        if 0 <= value < len(names):
            return names[value]
    elif isinstance(value, str) and value.lower() in names:
        return value.lower()
    raise BagMetadataError(f"QoS {field}: expected one of {tuple(names)} or its number, got {value!r}")


def profile_from_dict(item: Mapping[str, Any]) -> QosProfile:
    """Parse one v8 (enum numbers) or v9 (enum names) QoS mapping."""
    if not isinstance(item, Mapping):
        raise BagMetadataError(f"QoS profile: expected a mapping, got {item!r:.80}")
    try:
        return QosProfile(
            history=_enum_name(item["history"], HISTORY, "history"),
            depth=int(item["depth"]),
            reliability=_enum_name(item["reliability"], RELIABILITY, "reliability"),
            durability=_enum_name(item["durability"], DURABILITY, "durability"),
            deadline_ns=_duration_ns(item["deadline"], "deadline"),
            lifespan_ns=_duration_ns(item["lifespan"], "lifespan"),
            liveliness=_enum_name(item["liveliness"], LIVELINESS, "liveliness"),
            liveliness_lease_duration_ns=_duration_ns(item["liveliness_lease_duration"], "liveliness_lease_duration"),
            avoid_ros_namespace_conventions=bool(item["avoid_ros_namespace_conventions"]),
        )
    except KeyError as exc:
        raise BagMetadataError(f"QoS profile: missing key {exc.args[0]!r} in {dict(item)!r:.200}") from None


def parse_profiles(value: str | Sequence[Mapping[str, Any]] | None) -> list[QosProfile]:
    """Parse ``offered_qos_profiles`` given as YAML text (channel metadata, v8 metadata) or a list (v9)."""
    if value is None or value == "" or value == []:
        return []
    if isinstance(value, str):
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError as exc:
            raise BagMetadataError(f"offered_qos_profiles: not valid YAML ({exc})") from None
        if value is None:
            return []
    if not isinstance(value, list):
        raise BagMetadataError(f"offered_qos_profiles: expected a list of QoS mappings, got {value!r:.80}")
    return [profile_from_dict(item) for item in value]


def profiles_to_list(profiles: Iterable[QosProfile]) -> list[dict[str, Any]]:
    """The v9 ``metadata.yaml`` form: a list of mappings."""
    return [p.to_dict() for p in profiles]


def profiles_to_yaml(profiles: Iterable[QosProfile]) -> str:
    """The channel-metadata form: the same list as block-style YAML text, without a trailing newline."""
    items = profiles_to_list(profiles)
    if not items:
        return ""
    return yaml.safe_dump(items, sort_keys=False, default_flow_style=False).rstrip("\n")


def profile_from_rclpy(qos: Any) -> QosProfile:
    """Convert an ``rclpy.qos.QoSProfile`` (duck-typed: enum ``.value``, Duration ``.nanoseconds``)."""

    def enum_value(x: Any) -> int:
        return int(getattr(x, "value", x))

    def duration_ns(x: Any) -> int:
        ns = int(getattr(x, "nanoseconds", x))
        return INFINITE_NS if ns >= INFINITE_NS or ns < 0 else ns

    return QosProfile(
        history=HISTORY[enum_value(qos.history)],
        depth=int(qos.depth),
        reliability=RELIABILITY[enum_value(qos.reliability)],
        durability=DURABILITY[enum_value(qos.durability)],
        deadline_ns=duration_ns(qos.deadline),
        lifespan_ns=duration_ns(qos.lifespan),
        liveliness=LIVELINESS[enum_value(qos.liveliness)],
        liveliness_lease_duration_ns=duration_ns(qos.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(qos.avoid_ros_namespace_conventions),
    )


def adapted_profile(offered: Sequence[QosProfile], depth: int, *, latched_if_unknown: bool = False) -> QosProfile:
    """The one QoS adaptation of the project: a profile that matches every ``offered`` publisher profile.

    Reliable only if every publisher is reliable, transient-local only if every one is (as rosbag2 adapts
    its recorder and player); keep-last with ``depth``. With no publisher known: reliable, and
    transient-local when ``latched_if_unknown`` (the topic is latched in the interface table).
    """
    if not offered:
        return QosProfile(depth=depth, durability="transient_local" if latched_if_unknown else "volatile")
    reliable = all(p.reliability == "reliable" for p in offered)
    transient = all(p.durability == "transient_local" for p in offered)
    return QosProfile(
        history="keep_last",
        depth=depth,
        reliability="reliable" if reliable else "best_effort",
        durability="transient_local" if transient else "volatile",
    )


def playback_profile(offered: Sequence[QosProfile], min_depth: int = 100) -> QosProfile:
    """The profile a player offers for a topic recorded with ``offered`` (as ``ros2 bag play`` adapts).

    :func:`adapted_profile` with depth ``max(recorded depths, min_depth)``, so that a fast replay does not
    overwrite samples a reliable reader has not yet acknowledged.
    """
    return adapted_profile(offered, max([min_depth, *(p.depth for p in offered)]))
