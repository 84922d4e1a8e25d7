"""What the recorder records, decided without rclpy: its configuration and the topic selection.

``RecorderConfig`` is the recorder node's parameters, validated (``make_recorder_config``);
``select_topics`` picks, from the topics the ROS graph announces (name -> types), those to record:
the listed ``topics`` plus every name matching ``topic_regex`` (or every topic with ``all_topics``),
minus ``exclude_regex``, only message types (``pkg/msg/Type``) and only topics with one type.
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from crs_common.ros import interfaces as itf
from crs_pbvs.bag.errors import BagError
from crs_pbvs.bag.writer import COMPRESSIONS

#: The topics recorded by default and their types, from the interface table: the graph's data topics and
#: the rendered camera image. /clock is not among them (the log time of every message already is the
#: simulated time, and the player regenerates /clock from it).
GRAPH_TOPIC_TYPES: dict[str, str] = {
    t.name: t.type_name for t in (*itf.GRAPH_TOPICS.values(), itf.CAMERA_IMAGE)
}


class RecorderConfigError(BagError):
    """An invalid recorder parameter; the message names it, what was expected and what was received."""


@dataclass(frozen=True)
class RecorderConfig:
    """Validated recorder parameters (units: bytes, seconds of wall-clock time)."""

    output: Path
    topics: tuple[str, ...] = tuple(GRAPH_TOPIC_TYPES)
    topic_regex: str = ""
    exclude_regex: str = ""
    all_topics: bool = False
    compression: str = "none"
    custom_data: Mapping[str, str] | None = None
    chunk_size: int = 1024 * 1024
    flush_interval_s: float = 1.0
    fsync: bool = True
    discovery_period_s: float = 0.5
    queue_depth: int = 1000

    @property
    def fixed_topics_only(self) -> bool:
        """True when the topic set is a fixed list, so discovery can stop once all are subscribed."""
        return not self.all_topics and not self.topic_regex


def default_output(now: float | None = None, root: str | Path = "bags") -> Path:
    """``bags/rosbag2_YYYY_MM_DD-HH_MM_SS`` (local time), rosbag2's default bag name."""
    return Path(root) / time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S", time.localtime(now))


def software_version() -> str:
    """``crs_pbvs <version>`` of the installed package, as every bag records it in ``custom_data``."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"crs_pbvs {version('crs_pbvs')}"
    except PackageNotFoundError:
        return "crs_pbvs (not installed as a distribution)"


def parse_custom_data(items: Sequence[str]) -> dict[str, str] | None:
    """``["key=value", ...]`` (split at the first ``=``; the value may hold ``=`` and newlines) -> dict."""
    out: dict[str, str] = {}
    for item in items:
        if not isinstance(item, str) or "=" not in item or not item.split("=", 1)[0].strip():
            raise RecorderConfigError(f"custom_data: expected 'key=value' strings, got {item!r:.80}")
        key, value = item.split("=", 1)
        out[key.strip()] = value
    return out or None


def _regex(value: Any, name: str) -> str:
    if not isinstance(value, str):
        raise RecorderConfigError(f"{name}: expected a regular expression string, got {value!r}")
    try:
        re.compile(value)
    except re.error as exc:
        raise RecorderConfigError(f"{name}: invalid regular expression {value!r} ({exc})") from None
    return value


def make_recorder_config(
    values: Mapping[str, Any], extra_custom_data: Mapping[str, str] | None = None
) -> RecorderConfig:
    """Validate the recorder node's parameter values (``extra_custom_data`` from the constructor wins)."""
    topics = tuple(t for t in values.get("topics", ()) if t != "")
    for t in topics:
        if not isinstance(t, str) or not t.startswith("/"):
            raise RecorderConfigError(f"topics: expected absolute topic names '/...', got {t!r}")
    compression = values.get("compression", "none")
    if compression not in COMPRESSIONS:
        raise RecorderConfigError(f"compression: expected one of {sorted(COMPRESSIONS)}, got {compression!r}")
    custom = parse_custom_data([c for c in values.get("custom_data", ()) if c != ""])
    if extra_custom_data:
        custom = {**(custom or {}), **dict(extra_custom_data)}
    custom = {"software_version": software_version(), **(custom or {})}
    numbers = {
        "chunk_size": (int, 1024, 2**30),
        "flush_interval": (float, 0.001, 3600.0),
        "discovery_period": (float, 0.01, 60.0),
        "queue_depth": (int, 1, 100_000),
    }
    checked: dict[str, Any] = {}
    for name, (kind, low, high) in numbers.items():
        v = values.get(name)
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, int | float) or not low <= v <= high:
            raise RecorderConfigError(f"{name}: expected a number in [{low}, {high}], got {v!r}")
        checked[name] = kind(v)
    output = values.get("output", "")
    if not isinstance(output, str):
        raise RecorderConfigError(f"output: expected a folder path string, got {output!r}")
    all_topics = bool(values.get("all_topics", False))
    regex = _regex(values.get("topic_regex", ""), "topic_regex")
    if not topics and not regex and not all_topics:
        raise RecorderConfigError("topics: expected at least one topic, a topic_regex or all_topics:=true, got none")
    return RecorderConfig(
        output=Path(output) if output else default_output(),
        topics=topics,
        topic_regex=regex,
        exclude_regex=_regex(values.get("exclude_regex", ""), "exclude_regex"),
        all_topics=all_topics,
        compression=compression,
        custom_data=custom,
        chunk_size=checked.get("chunk_size", RecorderConfig.chunk_size),
        flush_interval_s=checked.get("flush_interval", RecorderConfig.flush_interval_s),
        fsync=bool(values.get("fsync", True)),
        discovery_period_s=checked.get("discovery_period", RecorderConfig.discovery_period_s),
        queue_depth=checked.get("queue_depth", RecorderConfig.queue_depth),
    )


@dataclass(frozen=True)
class TopicChoice:
    """A topic to subscribe to (``type_name``), or one that is wanted but cannot be recorded (``problem``)."""

    name: str
    type_name: str | None
    problem: str | None = None


def wanted(config: RecorderConfig, name: str) -> bool:
    """Whether ``config`` asks for topic ``name`` (before type checks)."""
    if config.exclude_regex and re.search(config.exclude_regex, name):
        return False
    return (
        config.all_topics or name in config.topics or bool(config.topic_regex and re.search(config.topic_regex, name))
    )


def select_topics(config: RecorderConfig, available: Mapping[str, Sequence[str]]) -> list[TopicChoice]:
    """Decide for each announced topic (name -> its types) that ``config`` wants what to do with it."""
    choices = []
    for name in sorted(available):
        if not wanted(config, name):
            continue
        types = list(dict.fromkeys(available[name]))
        if len(types) != 1:
            choices.append(TopicChoice(name, None, f"announced with {len(types)} types {types}; not recorded"))
        elif "/msg/" not in types[0]:
            choices.append(TopicChoice(name, None, f"type {types[0]} is not a message type; not recorded"))
        else:
            choices.append(TopicChoice(name, types[0]))
    return choices
