"""Read a rosbag2 MCAP bag (a bag folder or a bare ``.mcap`` file), raw CDR first, no rclpy needed.

``open_bag(path)`` checks the file before anything is read: the MCAP magic at both ends (a file
without the closing magic is truncated or unfinished: ``repair.repair_bag`` recovers it), the
``ros2`` profile, a summary with statistics, CRCs of every chunk as it is read, and, for a folder,
that ``metadata.yaml`` agrees with the MCAP statistics. Every problem is a ``BagError`` naming the file.

``BagReader.messages()`` yields raw ``BagMessage`` tuples in log-time order; ``read_messages()``
deserialises them with ``rclpy.serialization.deserialize_message`` (imported only there) for the types
installed here, and skips, but names in ``unavailable_types``, the others.
"""

from __future__ import annotations

import importlib
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Schema
from mcap.stream_reader import CRCValidationError

from crs_pbvs.bag.errors import BagError, BagFormatError, BagMetadataError
from crs_pbvs.bag.metadata import METADATA_FILE, BagMetadata, TopicMetadata, load_metadata, parse_metadata_yaml
from crs_pbvs.bag.msgdefs import split_type_name
from crs_pbvs.bag.qos import parse_profiles

MCAP_MAGIC = b"\x89MCAP0\r\n"
_READ_ERRORS = (McapError, CRCValidationError, struct.error, zlib.error, EOFError, ValueError, KeyError)


class BagMessage(NamedTuple):
    """One recorded message: topic, ``pkg/msg/Type``, CDR bytes, log time (ns), publish time (ns)."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


class DecodedMessage(NamedTuple):
    """One recorded message deserialised into its installed Python message class."""

    topic: str
    type_name: str
    message: Any
    log_time_ns: int
    publish_time_ns: int


@dataclass(frozen=True)
class BagContents:
    """What a bag, or one of its MCAP files, holds by its summary: topics (with their message counts),
    messages, first and last log time (ns; 0 without messages) and MCAP chunk compression."""

    topics: tuple[TopicMetadata, ...]
    message_count: int
    start_ns: int
    end_ns: int
    compression: tuple[str, ...]

    @property
    def duration_ns(self) -> int:
        return self.end_ns - self.start_ns if self.message_count else 0


@dataclass(frozen=True)
class McapSummary(BagContents):
    """One MCAP file's summary: its contents plus where it is, its chunks, rosbag2 record and writer."""

    path: Path
    chunk_count: int
    rosbag2_metadata: BagMetadata | None
    library: str


def _format_error(path: Path, what: str, exc: BaseException | None = None) -> BagFormatError:
    detail = f" ({type(exc).__name__}: {exc})" if exc is not None and str(exc) else ""
    return BagFormatError(f"{path}: {what}{detail}")


def check_magic(path: Path) -> None:
    """Raise ``BagFormatError`` unless ``path`` starts and ends with the MCAP magic."""
    try:
        size = path.stat().st_size
        with open(path, "rb") as stream:
            head = stream.read(len(MCAP_MAGIC))
            if size >= 2 * len(MCAP_MAGIC):
                stream.seek(size - len(MCAP_MAGIC))
            tail = stream.read(len(MCAP_MAGIC))
    except FileNotFoundError:
        raise BagFormatError(f"{path}: no such file") from None
    except OSError as exc:
        raise BagFormatError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if head != MCAP_MAGIC:
        raise BagFormatError(f"{path}: not an MCAP file (expected the magic {MCAP_MAGIC!r}, got {head!r})")
    if size < 2 * len(MCAP_MAGIC) or tail != MCAP_MAGIC:
        raise BagFormatError(
            f"{path}: incomplete MCAP file ({size} bytes, no closing magic): truncated, or the recorder did "
            "not finish; repair_bag (crs-pbvs bag repair) recovers every complete chunk"
        )


def topic_metadata_from_channel(channel: Channel, schema: Schema | None, count: int, path: Path) -> TopicMetadata:
    """A channel of a ``ros2`` MCAP file as rosbag2 topic metadata."""
    try:
        qos = tuple(parse_profiles(channel.metadata.get("offered_qos_profiles")))
    except BagError as exc:
        raise BagFormatError(f"{path}: channel {channel.topic}: {exc}") from None
    return TopicMetadata(
        name=channel.topic,
        type=schema.name if schema is not None else "",
        serialization_format=channel.message_encoding,
        offered_qos_profiles=qos,
        type_description_hash=channel.metadata.get("topic_type_hash", ""),
        message_count=count,
    )


def read_mcap_summary(path: Path, stream: IO[bytes]) -> tuple[SeekingReader, McapSummary]:
    """Open ``stream`` (``path``) as a finished MCAP file and read its summary."""
    check_magic(path)
    try:
        reader = SeekingReader(stream, validate_crcs=True)
        header = reader.get_header()
        summary = reader.get_summary()
    except _READ_ERRORS as exc:
        raise _format_error(path, "corrupt MCAP header or summary", exc) from None
    if header.profile != "ros2":
        raise BagFormatError(f"{path}: expected an MCAP file of profile 'ros2', got {header.profile!r}")
    if summary is None or summary.statistics is None:
        raise BagFormatError(f"{path}: the MCAP file has no summary statistics; repair_bag rebuilds them")
    stats = summary.statistics
    topics = tuple(
        topic_metadata_from_channel(
            ch, summary.schemas.get(ch.schema_id), stats.channel_message_counts.get(cid, 0), path
        )
        for cid, ch in sorted(summary.channels.items())
    )
    rosbag2_md: BagMetadata | None = None
    try:
        for record in reader.iter_metadata():
            if record.name == "rosbag2" and "serialized_metadata" in record.metadata:
                rosbag2_md = parse_metadata_yaml(
                    record.metadata["serialized_metadata"], f"{path} (rosbag2 metadata record)", top_key=False
                )
    except _READ_ERRORS as exc:
        raise _format_error(path, "corrupt metadata record", exc) from None
    compression = tuple(sorted({ci.compression or "none" for ci in summary.chunk_indexes}))
    return reader, McapSummary(
        path=path,
        topics=topics,
        message_count=stats.message_count,
        start_ns=stats.message_start_time,
        end_ns=stats.message_end_time,
        chunk_count=stats.chunk_count,
        compression=compression,
        rosbag2_metadata=rosbag2_md,
        library=header.library,
    )


def message_class(type_name: str) -> Any | None:
    """The installed Python class of ``pkg/msg/Type``, or None when its package is not installed."""
    try:
        pkg, kind, name = split_type_name(type_name)
        module = importlib.import_module(f"{pkg}.{kind}")
        return getattr(module, name)
    except (BagError, ImportError, AttributeError):
        return None


class BagReader:
    """An open bag; see ``open_bag``. ``topics`` maps every topic to ``pkg/msg/Type``."""

    def __init__(self, path: Path, mcap_paths: list[Path], metadata: BagMetadata | None) -> None:
        self.path = path
        self.mcap_paths = mcap_paths
        self.metadata = metadata
        self._streams: list[IO[bytes]] = []
        self._readers: list[SeekingReader] = []
        self.summaries: list[McapSummary] = []
        try:
            for mcap_path in mcap_paths:
                stream = open(mcap_path, "rb")
                self._streams.append(stream)
                reader, summary = read_mcap_summary(mcap_path, stream)
                self._readers.append(reader)
                self.summaries.append(summary)
            if metadata is None:
                self.metadata = self.summaries[0].rosbag2_metadata if len(self.summaries) == 1 else None
            else:
                self._check_counts(metadata)
        except BaseException:
            self.close()
            raise
        merged: dict[str, TopicMetadata] = {}
        for summary in self.summaries:
            for tmd in summary.topics:
                prev = merged.get(tmd.name)
                if prev is not None and prev.type != tmd.type:
                    raise BagFormatError(f"{self.path}: topic {tmd.name} has two types, {prev.type} and {tmd.type}")
                count = tmd.message_count + (prev.message_count if prev else 0)
                merged[tmd.name] = TopicMetadata(
                    tmd.name, tmd.type, tmd.serialization_format, tmd.offered_qos_profiles,
                    tmd.type_description_hash, count,
                )  # fmt: skip
        self.topic_metadata: dict[str, TopicMetadata] = merged

    def _check_counts(self, metadata: BagMetadata) -> None:
        counts: dict[str, int] = {}
        for summary in self.summaries:
            for tmd in summary.topics:
                counts[tmd.name] = counts.get(tmd.name, 0) + tmd.message_count
        md_file = self.path / METADATA_FILE
        for tmd in metadata.topics:
            if tmd.name not in counts:
                raise BagMetadataError(f"{md_file}: topic {tmd.name} is listed but has no channel in the MCAP file")
            if counts[tmd.name] != tmd.message_count:
                raise BagMetadataError(
                    f"{md_file}: topic {tmd.name}: metadata.yaml says {tmd.message_count} messages, "
                    f"the MCAP file holds {counts[tmd.name]}; repair_bag rebuilds metadata.yaml"
                )
        total = sum(s.message_count for s in self.summaries)
        if metadata.message_count != total:
            raise BagMetadataError(
                f"{md_file}: metadata.yaml says {metadata.message_count} messages, the MCAP files hold {total}"
            )

    # -- contents --------------------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, str]:
        """Topic name -> ``pkg/msg/Type``."""
        return {name: tmd.type for name, tmd in self.topic_metadata.items()}

    @property
    def message_counts(self) -> dict[str, int]:
        return {name: tmd.message_count for name, tmd in self.topic_metadata.items()}

    @property
    def message_count(self) -> int:
        return sum(s.message_count for s in self.summaries)

    @property
    def start_ns(self) -> int:
        """First log time (ns); 0 for an empty bag."""
        starts = [s.start_ns for s in self.summaries if s.message_count]
        return min(starts) if starts else 0

    @property
    def end_ns(self) -> int:
        """Last log time (ns); 0 for an empty bag."""
        ends = [s.end_ns for s in self.summaries if s.message_count]
        return max(ends) if ends else 0

    @property
    def custom_data(self) -> dict[str, str] | None:
        return None if self.metadata is None else self.metadata.custom_data

    def unavailable_types(self) -> dict[str, list[str]]:
        """Message types of the bag whose Python classes are not installed -> their topics."""
        missing: dict[str, list[str]] = {}
        for name, type_name in sorted(self.topics.items()):
            if message_class(type_name) is None:
                missing.setdefault(type_name, []).append(name)
        return missing

    def messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[BagMessage]:
        """Raw messages in log-time order, optionally only ``topics`` and log times in ``[start_ns, end_ns)``."""
        wanted = None if topics is None else set(topics)
        if wanted is not None and (unknown := wanted - set(self.topics)):
            raise BagError(f"{self.path}: topics not in the bag: {sorted(unknown)}; it has {sorted(self.topics)}")
        for reader, summary in zip(self._readers, self.summaries, strict=True):
            try:
                for schema, channel, message in reader.iter_messages(
                    topics=None if wanted is None else sorted(wanted),
                    log_time_order=True,
                    starting_at=start_ns,
                    ending_before=end_ns,
                ):
                    yield BagMessage(
                        channel.topic,
                        schema.name if schema is not None else "",
                        message.data,
                        message.log_time,
                        message.publish_time,
                    )
            except _READ_ERRORS as exc:
                raise _format_error(summary.path, "corrupt chunk", exc) from None

    def read_messages(
        self, topics: Iterable[str] | None = None, start_ns: int | None = None, end_ns: int | None = None
    ) -> Iterator[DecodedMessage]:
        """Deserialised messages (types installed here only; see ``unavailable_types`` for the rest)."""
        from rclpy.serialization import deserialize_message

        classes: dict[str, Any] = {}
        for raw in self.messages(topics, start_ns, end_ns):
            if raw.type_name not in classes:
                classes[raw.type_name] = message_class(raw.type_name)
            cls = classes[raw.type_name]
            if cls is None:
                continue
            try:
                message = deserialize_message(raw.data, cls)
            except Exception as exc:  # rclpy raises plain RuntimeError/TypeError for bad CDR
                raise BagFormatError(
                    f"{self.path}: message on {raw.topic} at {raw.log_time_ns} ns is not a valid {raw.type_name} "
                    f"({exc})"
                ) from None
            yield DecodedMessage(raw.topic, raw.type_name, message, raw.log_time_ns, raw.publish_time_ns)

    # -- lifetime --------------------------------------------------------------------------------------
    def close(self) -> None:
        for stream in self._streams:
            stream.close()
        self._streams.clear()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def resolve_bag(path: str | os.PathLike[str]) -> tuple[Path, list[Path], BagMetadata | None]:
    """Folder -> (folder, its MCAP files from metadata.yaml, metadata); file -> (file, [file], None)."""
    bag = Path(path)
    if bag.is_dir():
        md_path = bag / METADATA_FILE
        if not md_path.is_file():
            mcaps = sorted(bag.glob("*.mcap"))
            hint = f"; it holds {[p.name for p in mcaps]}: repair_bag rebuilds metadata.yaml" if mcaps else ""
            raise BagMetadataError(f"{bag}: not a rosbag2 bag folder (no {METADATA_FILE}){hint}")
        metadata = load_metadata(bag)
        if metadata.storage_identifier != "mcap":
            raise BagMetadataError(
                f"{md_path}: expected storage_identifier 'mcap', got {metadata.storage_identifier!r}"
            )
        if metadata.compression_mode not in ("", "none", "NONE"):
            raise BagMetadataError(
                f"{md_path}: rosbag2 {metadata.compression_mode}-mode compression is not supported "
                "(MCAP chunk compression is)"
            )
        paths = [bag / Path(p).name for p in metadata.relative_file_paths]
        if not paths:
            raise BagMetadataError(f"{md_path}: relative_file_paths is empty")
        if missing := [str(p) for p in paths if not p.is_file()]:
            raise BagMetadataError(f"{md_path}: storage files listed but missing: {missing}")
        return bag, paths, metadata
    if bag.is_file():
        return bag, [bag], None
    raise BagError(f"{bag}: no such bag (expected a rosbag2 folder or an .mcap file)")


def open_bag(path: str | os.PathLike[str]) -> BagReader:
    """Open a bag folder (``metadata.yaml`` + MCAP files) or a bare ``.mcap`` file for reading."""
    bag, paths, metadata = resolve_bag(path)
    return BagReader(bag, paths, metadata)
