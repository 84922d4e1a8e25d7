"""Recover a bag after a crash, as ``ros2 bag reindex`` does: keep every complete chunk, rebuild the rest.

A recorder killed by SIGKILL or a power cut leaves an MCAP file without its summary and closing magic,
possibly ending in a partial record, and a ``metadata.yaml`` without counts. ``repair_bag`` reads the file
record by record with ``mcap``'s own ``StreamReader``, stops at the first record that is cut short, keeps
every chunk whose body is complete and whose CRC (when set) matches, drops (and counts) the others, and
writes a finished MCAP file with the recovered schemas, channels (their QoS and type-hash metadata
unchanged), messages and metadata records. The damaged original is kept beside it as
``<file>.damaged``. Finally ``metadata.yaml`` is rebuilt from what was recovered, keeping the
``custom_data`` of the old one. A file that is already complete is not rewritten; only
``metadata.yaml`` is rebuilt from it. No rclpy.
"""

from __future__ import annotations

import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from crs_pbvs.bag.errors import BagError, BagFormatError, BagMetadataError, BagWriteError
from crs_pbvs.bag.metadata import (
    METADATA_FILE,
    NO_START_NS,
    BagMetadata,
    FileMetadata,
    TopicMetadata,
    load_metadata,
    parse_metadata_yaml,
    serialized_metadata,
    write_metadata,
)
from crs_pbvs.bag.reader import MCAP_MAGIC, read_mcap_summary, topic_metadata_from_channel
from crs_pbvs.bag.writer import CUSTOM_DATA_RECORD, LIBRARY, PROFILE

DAMAGED_SUFFIX = ".damaged"
_PARSE_ERRORS = (McapError, CRCValidationError, struct.error, zlib.error, EOFError, ValueError, KeyError, IndexError)


@dataclass
class FileRepair:
    """What happened to one MCAP file."""

    name: str
    was_complete: bool
    recovered_messages: int = 0
    recovered_chunks: int = 0
    dropped_chunks: int = 0
    dropped_bytes: int = 0
    damaged_copy: Path | None = None
    problems: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class RepairReport:
    """Result of ``repair_bag``: per-file details, recovered counts and the rebuilt metadata."""

    path: Path
    files: tuple[FileRepair, ...]
    metadata: BagMetadata
    metadata_path: Path | None

    @property
    def message_count(self) -> int:
        return self.metadata.message_count

    @property
    def message_counts(self) -> dict[str, int]:
        return {t.name: t.message_count for t in self.metadata.topics}

    def summary(self) -> str:
        """One line per file, for a command line."""
        lines = []
        for f in self.files:
            state = "complete, reindexed" if f.was_complete else (
                f"recovered {f.recovered_messages} messages in {f.recovered_chunks} chunks, dropped "
                f"{f.dropped_chunks} chunks and {f.dropped_bytes} trailing bytes"
            )  # fmt: skip
            lines.append(f"{self.path / f.name}: {state}")
        return "\n".join(lines)


@dataclass
class _Recovered:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    first_ns: int | None = None
    last_ns: int | None = None
    compression: str = ""
    custom_data: dict[str, str] | None = None


class _CutShort(Exception):
    """The file ends inside a record."""


class _Tracked:
    """A file as ``StreamReader`` reads it, counting the bytes consumed; a short read raises :class:`_CutShort`.

    ``StreamReader`` asks for exact byte counts, so a short read means the file ends inside a record.
    """

    def __init__(self, stream: BinaryIO, position: int) -> None:
        stream.seek(position)
        self._stream = stream
        self.position = position

    def read(self, n: int = -1) -> bytes:
        data = self._stream.read(n)
        if n >= 0 and len(data) < n:
            raise _CutShort
        self.position += len(data)
        return data


def _records(path: Path, report: FileRepair) -> Iterator[tuple[int, McapRecord]]:
    """``(byte offset, record)`` of every complete record of the data section, chunks not broken up.

    Read by ``mcap``'s ``StreamReader``. The first record that the file cuts short ends the scan (its bytes
    and the rest are counted in ``report.dropped_bytes``). A record that does not parse is reported and
    skipped: the reader restarts after it, at the offset its record header gives (opcode u8, length u64).
    """
    size = path.stat().st_size
    with open(path, "rb") as stream:
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagFormatError(f"{path}: not an MCAP file (no MCAP magic at its start); nothing to repair")
        start = len(MCAP_MAGIC)
        while True:
            tracked = _Tracked(stream, start)
            reader = StreamReader(tracked, skip_magic=True, emit_chunks=True)  # type: ignore[arg-type]
            try:
                for record in reader.records:
                    if isinstance(record, DataEnd | Footer):
                        return
                    yield start, record
                    start = tracked.position
                return
            except _CutShort:
                report.dropped_bytes = size - start
                if size - start >= 9:
                    stream.seek(start)
                    report.problems.append(f"record at byte {start} (opcode {stream.read(1)[0]:#x}) is cut short")
                return
            except _PARSE_ERRORS as exc:
                stream.seek(start)
                opcode, length = struct.unpack("<BQ", stream.read(9))
                if opcode == Opcode.CHUNK:
                    report.dropped_chunks += 1
                report.problems.append(f"record at byte {start} (opcode {opcode:#x}) is corrupt: {exc}")
                start += 9 + length


def _scan(path: Path, out: Writer | None, report: FileRepair) -> _Recovered:
    """Scan ``path`` record by record, copying what is complete into ``out`` (if given)."""
    rec = _Recovered()
    id_map_schema: dict[int, int] = {}
    id_map_channel: dict[int, int] = {}

    def take_schema(schema: Schema) -> None:
        if schema.id not in rec.schemas:
            rec.schemas[schema.id] = schema
            if out is not None:
                id_map_schema[schema.id] = out.register_schema(schema.name, schema.encoding, schema.data)

    def take_channel(channel: Channel) -> None:
        if channel.id not in rec.channels:
            rec.channels[channel.id] = channel
            rec.counts.setdefault(channel.id, 0)
            if out is not None:
                schema_id = id_map_schema.get(channel.schema_id, 0)
                id_map_channel[channel.id] = out.register_channel(
                    channel.topic, channel.message_encoding, schema_id, dict(channel.metadata)
                )

    def take_message(message: Message) -> bool:
        if message.channel_id not in rec.channels:
            return False
        rec.counts[message.channel_id] += 1
        rec.first_ns = message.log_time if rec.first_ns is None else min(rec.first_ns, message.log_time)
        rec.last_ns = message.log_time if rec.last_ns is None else max(rec.last_ns, message.log_time)
        if out is not None:
            out.add_message(
                id_map_channel[message.channel_id], message.log_time, message.data, message.publish_time,
                message.sequence,
            )  # fmt: skip
        return True

    def take(item: McapRecord) -> None:
        if isinstance(item, Schema):
            take_schema(item)
        elif isinstance(item, Channel):
            take_channel(item)
        elif isinstance(item, Message):
            take_message(item)

    for start, record in _records(path, report):
        try:
            if isinstance(record, Schema | Channel | Message):
                take(record)
            elif isinstance(record, Chunk):
                inner = breakup_chunk(record, validate_crc=True)
                rec.compression = rec.compression or record.compression
                n_before = sum(rec.counts.values())
                for item in inner:
                    take(item)
                report.recovered_chunks += 1
                report.recovered_messages += sum(rec.counts.values()) - n_before
            elif isinstance(record, Metadata):
                if record.name == CUSTOM_DATA_RECORD:
                    rec.custom_data = dict(record.metadata)
                if out is not None and record.name != "rosbag2":
                    out.add_metadata(record.name, dict(record.metadata))
            elif isinstance(record, Attachment):
                if out is not None:
                    out.add_attachment(record.create_time, record.log_time, record.name, record.media_type, record.data)
        except _PARSE_ERRORS as exc:
            if isinstance(record, Chunk):
                report.dropped_chunks += 1
            report.problems.append(f"record at byte {start} ({type(record).__name__}) is corrupt: {exc}")
    return rec


def _is_complete(path: Path) -> bool:
    try:
        with open(path, "rb") as stream:
            read_mcap_summary(path, stream)
        return True
    except BagError:
        return False


def _topics_of(path: Path, rec: _Recovered) -> list[TopicMetadata]:
    return [
        topic_metadata_from_channel(ch, rec.schemas.get(ch.schema_id), rec.counts.get(cid, 0), path)
        for cid, ch in sorted(rec.channels.items())
    ]


def _old_custom_data(bag_dir: Path) -> dict[str, str] | None:
    try:
        return load_metadata(bag_dir).custom_data
    except BagError:
        return None


def _mcap_files(bag_dir: Path) -> list[Path]:
    try:
        names = load_metadata(bag_dir).relative_file_paths
        files = [bag_dir / Path(n).name for n in names if (bag_dir / Path(n).name).is_file()]
        if files:
            return files
    except BagMetadataError:
        pass
    files = sorted(p for p in bag_dir.glob("*.mcap") if p.is_file())
    if not files:
        raise BagFormatError(f"{bag_dir}: no .mcap file to repair in this folder")
    return files


def repair_file(
    path: Path,
) -> tuple[FileRepair, list[TopicMetadata], int | None, int | None, dict[str, str] | None]:
    """Repair one MCAP file in place (original kept as ``.damaged`` if it had to be rewritten).

    Returns the report, the recovered topics with counts, first and last log time (ns) and the custom data
    found in the file (its ``rosbag2`` record, else the ``crs_pbvs.custom_data`` record written at open).
    """
    report = FileRepair(name=path.name, was_complete=_is_complete(path))
    if report.was_complete:
        rec = _scan(path, None, report)
        with open(path, "rb") as stream:
            rosbag2_md = read_mcap_summary(path, stream)[1].rosbag2_metadata
        custom = rosbag2_md.custom_data if rosbag2_md is not None and rosbag2_md.custom_data else rec.custom_data
        return report, _topics_of(path, rec), rec.first_ns, rec.last_ns, custom
    tmp = path.with_name(path.name + ".repairing")
    try:
        with open(tmp, "wb") as out_stream:
            probe = _scan(path, None, FileRepair(name=path.name, was_complete=False))  # learn the compression
            writer = Writer(
                out_stream,
                compression=CompressionType.ZSTD if probe.compression == "zstd" else CompressionType.NONE,
            )
            writer.start(profile=PROFILE, library=f"{LIBRARY} (repaired)")
            rec = _scan(path, writer, report)
            md = _file_metadata(path.name, rec, _topics_of(path, rec), rec.custom_data)
            writer.add_metadata("rosbag2", {"serialized_metadata": serialized_metadata(md)})
            writer.finish()
            out_stream.flush()
            os.fsync(out_stream.fileno())
        damaged = path.with_name(path.name + DAMAGED_SUFFIX)
        os.replace(path, damaged)
        os.replace(tmp, path)
        report.damaged_copy = damaged
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise BagWriteError(f"{path}: cannot write the repaired file ({exc.strerror or exc})") from None
    return report, _topics_of(path, rec), rec.first_ns, rec.last_ns, rec.custom_data


def _file_metadata(
    name: str, rec: _Recovered, topics: list[TopicMetadata], custom: dict[str, str] | None
) -> BagMetadata:
    count = sum(t.message_count for t in topics)
    start = NO_START_NS if rec.first_ns is None else rec.first_ns
    duration = 0 if rec.first_ns is None or rec.last_ns is None else rec.last_ns - rec.first_ns
    return BagMetadata(
        topics=tuple(topics),
        files=(FileMetadata(name, start, duration, count),),
        starting_time_ns=start,
        duration_ns=duration,
        message_count=count,
        custom_data=custom,
    )


def repair_bag(path: str | os.PathLike[str]) -> RepairReport:
    """Repair a bag folder (or the folder of a given ``.mcap`` file) and rebuild its ``metadata.yaml``.

    A bare ``.mcap`` file outside a bag folder is repaired in place and no ``metadata.yaml`` is written.
    """
    target = Path(path)
    if target.is_dir():
        bag_dir, files, lone = target, _mcap_files(target), False
    elif target.is_file():
        lone = not (target.parent / METADATA_FILE).exists()
        bag_dir, files = target.parent, [target]
    else:
        raise BagError(f"{target}: no such bag folder or file")
    custom = _old_custom_data(bag_dir)
    reports: list[FileRepair] = []
    topics: dict[str, TopicMetadata] = {}
    file_mds: list[FileMetadata] = []
    first: int | None = None
    last: int | None = None
    for file in files:
        report, file_topics, f_first, f_last, file_custom = repair_file(file)
        if custom is None:
            custom = file_custom
        reports.append(report)
        for tmd in file_topics:
            prev = topics.get(tmd.name)
            topics[tmd.name] = tmd if prev is None else TopicMetadata(
                tmd.name, tmd.type, tmd.serialization_format, tmd.offered_qos_profiles,
                tmd.type_description_hash, prev.message_count + tmd.message_count,
            )  # fmt: skip
        n = sum(t.message_count for t in file_topics)
        f_start = NO_START_NS if f_first is None else f_first
        f_duration = 0 if f_first is None or f_last is None else f_last - f_first
        file_mds.append(FileMetadata(file.name, f_start, f_duration, n))
        if f_first is not None:
            first = f_first if first is None else min(first, f_first)
        if f_last is not None:
            last = f_last if last is None else max(last, f_last)
    md = BagMetadata(
        topics=tuple(topics.values()),
        files=tuple(file_mds),
        starting_time_ns=NO_START_NS if first is None else first,
        duration_ns=0 if first is None or last is None else last - first,
        message_count=sum(t.message_count for t in topics.values()),
        custom_data=custom,
    )
    md_path = None if lone else write_metadata(bag_dir, md)
    return RepairReport(path=bag_dir if not lone else target, files=tuple(reports), metadata=md, metadata_path=md_path)


__all__ = ["DAMAGED_SUFFIX", "FileRepair", "RepairReport", "parse_metadata_yaml", "repair_bag"]
