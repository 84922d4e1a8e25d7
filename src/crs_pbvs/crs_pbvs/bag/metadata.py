"""rosbag2 ``metadata.yaml`` (version 9): the bag's table of contents, written and read without rclpy.

Layout (as rosbag2 Jazzy writes it): ``rosbag2_bagfile_information`` with ``version``,
``storage_identifier`` (``mcap``), ``duration.nanoseconds`` (last minus first log time),
``starting_time.nanoseconds_since_epoch`` (first log time), ``message_count``,
``topics_with_message_count`` (each ``topic_metadata`` = name, type, serialization_format,
offered_qos_profiles (a list in v9), type_description_hash; plus ``message_count``),
``compression_format``/``compression_mode`` (rosbag2's file/message compression; MCAP chunk
compression is inside the storage file and leaves both empty), ``relative_file_paths``, ``files``,
``custom_data`` and ``ros_distro``. The same document without the top-level key is stored in the MCAP
file as the ``serialized_metadata`` of the ``rosbag2`` metadata record.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from crs_pbvs.bag.errors import BagMetadataError, BagWriteError
from crs_pbvs.bag.qos import QosProfile, parse_profiles, profiles_to_list

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
TOP_KEY = "rosbag2_bagfile_information"
NO_START_NS = 2**63 - 1  # rosbag2's starting time of a bag without messages


@dataclass(frozen=True)
class TopicMetadata:
    """One topic of a bag and its message count."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: tuple[QosProfile, ...] = ()
    type_description_hash: str = ""
    message_count: int = 0


@dataclass(frozen=True)
class FileMetadata:
    """One storage file of a bag: relative path, first log time (ns), duration (ns), messages."""

    path: str
    starting_time_ns: int
    duration_ns: int
    message_count: int


@dataclass(frozen=True)
class BagMetadata:
    """The contents of ``metadata.yaml``; times in nanoseconds since the epoch of the log clock."""

    topics: tuple[TopicMetadata, ...]
    files: tuple[FileMetadata, ...]
    starting_time_ns: int = NO_START_NS
    duration_ns: int = 0
    message_count: int = 0
    version: int = METADATA_VERSION
    storage_identifier: str = "mcap"
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: dict[str, str] | None = None
    ros_distro: str = ROS_DISTRO
    relative_file_paths: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        if not self.relative_file_paths:
            object.__setattr__(self, "relative_file_paths", tuple(f.path for f in self.files))

    @property
    def end_time_ns(self) -> int:
        """Last log time (ns); equal to the start for a bag of one message."""
        return self.starting_time_ns + self.duration_ns

    def with_custom_data(self, custom_data: dict[str, str] | None) -> BagMetadata:
        return replace(self, custom_data=None if custom_data is None else dict(custom_data))


class _IndentedDumper(yaml.SafeDumper):
    """Indent block sequences under their key, as yaml-cpp (rosbag2) does."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)


def metadata_to_dict(md: BagMetadata) -> dict[str, Any]:
    """The document (without the top-level key) in rosbag2's key order."""
    return {
        "version": md.version,
        "storage_identifier": md.storage_identifier,
        "duration": {"nanoseconds": md.duration_ns},
        "starting_time": {"nanoseconds_since_epoch": md.starting_time_ns},
        "message_count": md.message_count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": profiles_to_list(t.offered_qos_profiles),
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": t.message_count,
            }
            for t in md.topics
        ],
        "compression_format": md.compression_format,
        "compression_mode": md.compression_mode,
        "relative_file_paths": list(md.relative_file_paths),
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                "duration": {"nanoseconds": f.duration_ns},
                "message_count": f.message_count,
            }
            for f in md.files
        ],
        "custom_data": None if md.custom_data is None else dict(md.custom_data),
        "ros_distro": md.ros_distro,
    }


def _dump(document: Mapping[str, Any]) -> str:
    return yaml.dump(dict(document), Dumper=_IndentedDumper, sort_keys=False, default_flow_style=False, width=1000)


def serialized_metadata(md: BagMetadata) -> str:
    """The text of the MCAP ``rosbag2`` record's ``serialized_metadata`` key."""
    return _dump(metadata_to_dict(md)).rstrip("\n")


def metadata_to_yaml(md: BagMetadata) -> str:
    """The full ``metadata.yaml`` text."""
    return _dump({TOP_KEY: metadata_to_dict(md)})


def write_metadata(bag_dir: str | os.PathLike[str], md: BagMetadata) -> Path:
    """Write ``<bag_dir>/metadata.yaml`` atomically (temporary file, fsync, rename)."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_name(METADATA_FILE + ".tmp")
    try:
        with open(tmp, "w", encoding="utf-8") as stream:
            stream.write(metadata_to_yaml(md))
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise BagWriteError(f"{path}: cannot write bag metadata ({exc.strerror or exc})") from None
    return path


def _get(mapping: Any, key: str, source: str, kind: type | tuple[type, ...]) -> Any:
    if not isinstance(mapping, Mapping) or key not in mapping:
        raise BagMetadataError(f"{source}: missing key {key!r}")
    value = mapping[key]
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise BagMetadataError(f"{source}: {key!r}: expected {getattr(kind, '__name__', kind)}, got {value!r:.80}")
    return value


def metadata_from_dict(doc: Any, source: str) -> BagMetadata:
    """Validate and convert one metadata document (versions 1 to 9); ``source`` names it in errors."""
    version = _get(doc, "version", source, int)
    if not 1 <= version <= METADATA_VERSION:
        raise BagMetadataError(f"{source}: expected metadata version 1..{METADATA_VERSION}, got {version}")
    topics = []
    for i, entry in enumerate(_get(doc, "topics_with_message_count", source, list)):
        where = f"{source}: topics_with_message_count[{i}]"
        tmd = _get(entry, "topic_metadata", where, Mapping)
        try:
            qos = tuple(parse_profiles(tmd.get("offered_qos_profiles")))
        except BagMetadataError as exc:
            raise BagMetadataError(f"{where}: {exc}") from None
        topics.append(
            TopicMetadata(
                name=_get(tmd, "name", where, str),
                type=_get(tmd, "type", where, str),
                serialization_format=_get(tmd, "serialization_format", where, str),
                offered_qos_profiles=qos,
                type_description_hash=str(tmd.get("type_description_hash", "")),
                message_count=_get(entry, "message_count", where, int),
            )
        )
    files = []
    for i, entry in enumerate(doc.get("files") or []):
        where = f"{source}: files[{i}]"
        files.append(
            FileMetadata(
                path=_get(entry, "path", where, str),
                starting_time_ns=_get(
                    _get(entry, "starting_time", where, Mapping), "nanoseconds_since_epoch", where, int
                ),
                duration_ns=_get(_get(entry, "duration", where, Mapping), "nanoseconds", where, int),
                message_count=_get(entry, "message_count", where, int),
            )
        )
    custom = doc.get("custom_data")
    if custom is not None and not isinstance(custom, Mapping):
        raise BagMetadataError(f"{source}: custom_data: expected a mapping of strings, got {custom!r:.80}")
    return BagMetadata(
        version=version,
        storage_identifier=_get(doc, "storage_identifier", source, str),
        duration_ns=_get(_get(doc, "duration", source, Mapping), "nanoseconds", source, int),
        starting_time_ns=_get(_get(doc, "starting_time", source, Mapping), "nanoseconds_since_epoch", source, int),
        message_count=_get(doc, "message_count", source, int),
        topics=tuple(topics),
        compression_format=str(doc.get("compression_format") or ""),
        compression_mode=str(doc.get("compression_mode") or ""),
        relative_file_paths=tuple(str(p) for p in _get(doc, "relative_file_paths", source, list)),
        files=tuple(files),
        custom_data=None if custom is None else {str(k): str(v) for k, v in custom.items()},
        ros_distro=str(doc.get("ros_distro") or ""),
    )


def parse_metadata_yaml(text: str, source: str, *, top_key: bool = True) -> BagMetadata:
    """Parse ``metadata.yaml`` text (``top_key``) or a ``serialized_metadata`` string (no top key)."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagMetadataError(f"{source}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if top_key:
        doc = _get(doc, TOP_KEY, source, Mapping)
    return metadata_from_dict(doc, source)


def load_metadata(bag_dir: str | os.PathLike[str]) -> BagMetadata:
    """Read and validate ``<bag_dir>/metadata.yaml``."""
    path = Path(bag_dir) / METADATA_FILE
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BagMetadataError(f"{path}: no such file (a rosbag2 bag folder holds metadata.yaml)") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BagMetadataError(f"{path}: cannot read ({exc})") from None
    return parse_metadata_yaml(text, str(path))
