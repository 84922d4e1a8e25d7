"""``ros2 bag info`` for our bags and any rosbag2 MCAP bag: files, size, duration, start, end, topics.

``bag_info(path)`` reads only summaries (MCAP statistics and ``metadata.yaml``), so it is fast on large
bags; ``format_bag_info`` lays the result out as ``ros2 bag info`` on Jazzy does (service-event topics
``<service>/_service_event`` listed as services). No rclpy.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

from crs_pbvs.bag.metadata import TopicMetadata
from crs_pbvs.bag.reader import BagContents, open_bag

SERVICE_EVENT_SUFFIX = "/_service_event"


@dataclass(frozen=True)
class BagInfo(BagContents):
    """What ``ros2 bag info`` reports: the bag's contents (topics sorted by name) plus its files (size in
    bytes), storage, ROS distribution, custom data and the message types not installed here."""

    path: Path
    files: tuple[str, ...]
    size_bytes: int
    storage_identifier: str
    ros_distro: str
    custom_data: dict[str, str] | None
    unavailable_types: tuple[str, ...]

    @property
    def services(self) -> tuple[TopicMetadata, ...]:
        return tuple(t for t in self.topics if t.name.endswith(SERVICE_EVENT_SUFFIX))

    @property
    def plain_topics(self) -> tuple[TopicMetadata, ...]:
        return tuple(t for t in self.topics if not t.name.endswith(SERVICE_EVENT_SUFFIX))


def bag_info(path: str | os.PathLike[str]) -> BagInfo:
    """Inspect a bag folder or a bare ``.mcap`` file; a ``BagError`` naming the file if it is not a valid bag."""
    with open_bag(path) as reader:
        md = reader.metadata
        return BagInfo(
            topics=tuple(sorted(reader.topic_metadata.values(), key=lambda t: t.name)),
            message_count=reader.message_count,
            start_ns=reader.start_ns,
            end_ns=reader.end_ns,
            compression=tuple(sorted({c for s in reader.summaries for c in s.compression})),
            path=reader.path,
            files=tuple(p.name for p in reader.mcap_paths),
            size_bytes=sum(p.stat().st_size for p in reader.mcap_paths),
            storage_identifier=md.storage_identifier if md is not None else "mcap",
            ros_distro=md.ros_distro if md is not None else "",
            custom_data=reader.custom_data,
            unavailable_types=tuple(sorted(reader.unavailable_types())),
        )


def format_size(size_bytes: int) -> str:
    """``13.0 KiB`` style, as rosbag2 prints the bag size."""
    value = float(size_bytes)
    for unit in ("B", "KiB", "MiB", "GiB"):
        if value < 1024.0 or unit == "GiB":
            return f"{int(value)} B" if unit == "B" else f"{value:.1f} {unit}"
        value /= 1024.0
    raise AssertionError("unreachable")


def format_time(ns: int) -> str:
    """``Nov  7 2023 08:30:36.270074454 (1699345836.270074454)``, local time as rosbag2 prints it."""
    sec, nsec = divmod(ns, 1_000_000_000)
    return f"{time.strftime('%b %e %Y %H:%M:%S', time.localtime(sec))}.{nsec:09d} ({sec}.{nsec:09d})"


def _topic_line(t: TopicMetadata, service: bool) -> str:
    """One row of ``ros2 bag info``'s topic (or, for a service's event topic, service) information."""
    if service:
        kind, name, type_name = "Service", t.name.removesuffix(SERVICE_EVENT_SUFFIX), t.type.removesuffix("_Event")
    else:
        kind, name, type_name = "Topic", t.name, t.type
    count = "Event Count" if service else "Count"
    return (f"{kind}: {name} | Type: {type_name} | {count}: {t.message_count} | "
            f"Serialization Format: {t.serialization_format}")


def format_bag_info(info: BagInfo) -> str:
    """The text ``ros2 bag info`` prints for this bag (plus our chunk compression and custom data keys)."""
    pad = " " * 19

    def rows(label: str, lines: list[str]) -> list[str]:
        head = f"{label:<19}" if len(label) < 19 else label + " "
        if not lines:
            return [head.rstrip()]
        return [head + lines[0]] + [pad + line for line in lines[1:]]

    duration_s, duration_ns = divmod(info.duration_ns, 1_000_000_000)
    out = [""]
    out += rows("Files:", list(info.files))
    out.append(f"{'Bag size:':<19}{format_size(info.size_bytes)}")
    out.append(f"{'Storage id:':<19}{info.storage_identifier}")
    out.append(f"{'ROS Distro:':<19}{info.ros_distro or 'unknown'}")
    out.append(f"{'Duration:':<19}{duration_s}.{duration_ns:09d}s")
    if info.message_count:
        out.append(f"{'Start:':<19}{format_time(info.start_ns)}")
        out.append(f"{'End:':<19}{format_time(info.end_ns)}")
    out.append(f"{'Messages:':<19}{info.message_count}")
    out += rows("Topic information:", [_topic_line(t, service=False) for t in info.plain_topics])
    out.append(f"{'Services:':<19}{len(info.services)}")
    out += rows("Service information:", [_topic_line(t, service=True) for t in info.services])
    out.append(f"{'Compression:':<19}{', '.join(info.compression) or 'none'} (MCAP chunks)")
    if info.custom_data:
        out += rows("Custom data:", [f"{k}: {len(v)} characters" for k, v in sorted(info.custom_data.items())])
    if info.unavailable_types:
        out += rows("Not installed:", list(info.unavailable_types))
    return "\n".join(out) + "\n"
