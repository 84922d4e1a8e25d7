"""Write a rosbag2 bag: ``<bag_dir>/metadata.yaml`` + ``<bag_dir>/<bag_dir name>_0.mcap``, no rclpy.

The MCAP file has profile ``ros2``; one ``ros2msg`` schema per message type (full definition text from
``msgdefs``), one ``cdr`` channel per topic with the metadata keys ``offered_qos_profiles`` (v9 YAML) and
``topic_type_hash``, matching ``metadata.yaml`` exactly (readers pair channels with topics by them), and at
close the ``rosbag2`` metadata record with ``serialized_metadata``. Messages go into chunks (optionally
zstd-compressed) which are written with one unbuffered ``write`` each, and, with ``fsync``, synced, so
that after a crash (SIGKILL, power cut) every complete chunk is on disk and ``repair.repair_bag``
recovers it. A chunk is closed when it exceeds ``chunk_size`` bytes or ``flush_interval_s`` seconds
(wall clock) after its first message, which bounds the data a crash can lose.

Errors (existing bag, unwritable folder, full disk) raise ``BagWriteError`` naming the file, at open or
at the write that fails; after a failed write the writer refuses further messages, never leaving a
silent gap.
"""

from __future__ import annotations

import itertools
import os
import pickle
import struct
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import ChunkIndex, MessageIndex
from mcap.writer import CompressionType, Writer

from crs_pbvs.bag.errors import BagWriteError
from crs_pbvs.bag.metadata import (
    NO_START_NS,
    BagMetadata,
    FileMetadata,
    TopicMetadata,
    serialized_metadata,
    write_metadata,
)
from crs_pbvs.bag.msgdefs import MessageDefinition, message_definition, normalise_type_name
from crs_pbvs.bag.qos import QosProfile, profiles_to_yaml

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = "crs_pbvs.bag"
DEFAULT_CHUNK_SIZE = 1024 * 1024
CUSTOM_DATA_RECORD = "crs_pbvs.custom_data"
COMPRESSIONS = {"none": CompressionType.NONE, "zstd": CompressionType.ZSTD}


class _SyncedFile:
    """A write-only file without a user-space buffer: every ``write`` reaches the kernel at once.

    The MCAP writer writes a whole chunk (then its message indexes) per call, so a process killed
    between calls (SIGKILL) leaves only complete chunks and at most one partial record at the end. With
    ``fsync``, a background thread syncs the file after each write (coalescing writes that come while it
    syncs), so that a power cut loses at most the chunks of the last sync interval, without making the
    caller (the executor thread of a recorder) wait for the disk; a failed sync is raised by the next
    ``write`` and by ``close``, which syncs once more before closing.
    """

    def __init__(self, path: Path, fsync: bool) -> None:
        self.path = path
        self._position = 0
        self._sync_error: OSError | None = None
        self._pending = threading.Event()
        self._stopping = False
        try:
            self._fd: int | None = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except OSError as exc:
            raise BagWriteError(f"{path}: cannot create the bag file ({exc.strerror or exc})") from None
        self._syncer: threading.Thread | None = None
        if fsync:
            self._syncer = threading.Thread(target=self._sync_loop, args=(self._fd,), name="bag-fsync", daemon=True)
            self._syncer.start()

    def _sync_loop(self, fd: int) -> None:
        while True:
            self._pending.wait()
            self._pending.clear()
            if self._stopping:
                return
            try:
                os.fsync(fd)
            except OSError as exc:
                self._sync_error = exc
                return

    def _check_sync(self) -> None:
        if self._sync_error is not None:
            exc = self._sync_error
            raise BagWriteError(f"{self.path}: fsync failed after {self._position} bytes ({exc.strerror or exc})")

    def write(self, data: bytes | bytearray | memoryview) -> int:
        if self._fd is None:
            raise BagWriteError(f"{self.path}: write after close")
        self._check_sync()
        view = memoryview(data)
        total = len(view)
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
                self._position += n
        except OSError as exc:
            raise BagWriteError(
                f"{self.path}: write failed after {self._position} bytes ({exc.strerror or exc}); "
                "the bag is incomplete from here on"
            ) from None
        if total and self._syncer is not None:
            self._pending.set()
        return total

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        """Nothing is buffered here; present for the stream protocol."""

    def close(self) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if self._syncer is not None:
                self._stopping = True
                self._pending.set()
                self._syncer.join()
            self._check_sync()
            try:
                os.fsync(fd)
            except OSError as exc:
                raise BagWriteError(f"{self.path}: sync at close failed ({exc.strerror or exc})") from None
        finally:
            os.close(fd)


@dataclass
class _Topic:
    name: str
    type_name: str
    channel_id: int
    qos: tuple[QosProfile, ...]
    type_hash: str
    count: int = 0


class _SpooledChunkIndexes:
    """The MCAP writer's chunk indexes (one per chunk, written into the summary at close), in an anonymous
    temporary file instead of memory.

    As Python objects they take ~870 B per chunk, and a recorder closes a chunk every ``flush_interval_s``
    (1 s): memory grew ~3 MB per hour of recording, linearly (``scripts/soak.py`` found it with
    tracemalloc). ``mcap.writer.Writer`` only appends to the list and iterates it in ``finish()``.
    """

    def __init__(self) -> None:
        self._file = tempfile.TemporaryFile(prefix="crs_bag_chunk_index_")
        self._count = 0

    def append(self, index: ChunkIndex) -> None:
        pickle.dump(
            (index.chunk_length, index.chunk_start_offset, index.compression, index.compressed_size,
             index.message_end_time, index.message_index_length, index.message_index_offsets,
             index.message_start_time, index.uncompressed_size),
            self._file,
        )
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[ChunkIndex]:
        self._file.flush()
        self._file.seek(0)
        for _ in range(self._count):
            (length, start, compression, compressed, end_time, mi_length, mi_offsets, start_time,
             uncompressed) = pickle.load(self._file)
            yield ChunkIndex(
                chunk_length=length, chunk_start_offset=start, compression=compression, compressed_size=compressed,
                message_end_time=end_time, message_index_length=mi_length, message_index_offsets=mi_offsets,
                message_start_time=start_time, uncompressed_size=uncompressed,
            )
        self._file.seek(0, os.SEEK_END)

    def close(self) -> None:
        self._file.close()


def _spool_chunk_indexes(writer: Writer) -> _SpooledChunkIndexes:
    """Replace ``writer``'s in-memory chunk index list (mcap 1.6's ``Writer.__chunk_indices``)."""
    if not isinstance(getattr(writer, "_Writer__chunk_indices", None), list):
        raise BagWriteError(
            "mcap.writer.Writer: expected a list attribute _Writer__chunk_indices (mcap==1.6.0 of requirements.txt), "
            "found none: the installed mcap differs"
        )
    spool = _SpooledChunkIndexes()
    writer._Writer__chunk_indices = spool  # type: ignore[attr-defined]
    return spool


#: A Message record's opcode and record length, then its fields before the data (channel, sequence, log, publish).
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - 9  # the record length without the data: 22 bytes
_MESSAGE = int(Opcode.MESSAGE)


class _MessageIndex(MessageIndex):
    """The library's MessageIndex record, its (log time, offset) pairs packed in one ``struct`` call instead of two
    calls per message when the chunk is closed; the same bytes (``test_bag_lean_writer``)."""

    def write(self, stream: RecordBuilder) -> None:
        records = self.records
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(records) * 16)
        stream.write(struct.pack(f"<{2 * len(records)}Q", *itertools.chain.from_iterable(records)))
        stream.finish_record()


class _ChunkMessages:
    """``mcap.writer.Writer.add_message`` of a chunked writer, the per-message work in one function.

    The library's ``add_message`` builds a ``Message`` object and serialises it field by field (seven calls of its
    ``RecordBuilder``, each a ``struct.pack`` and a buffer write, then a seek back to patch the length): per message
    that was most of what recording costs. Here the same Message record (one ``struct`` for its head, then the
    data) goes into the library's open chunk, and the library's own state is updated exactly as ``add_message``
    updates it: the file statistics, the chunk's time range, message count and message index. The library does
    everything else (schemas, channels, closing a chunk over ``chunk_size``, its CRC and compression, the message
    and chunk indexes (a message index packed at once: :class:`_MessageIndex`), the summary). The file is byte
    for byte what ``Writer.add_message`` writes (``test_bag_lean_writer``). Uses private attributes of mcap 1.6
    (requirements.txt pins mcap==1.6.0), checked at open.
    """

    def __init__(self, writer: Writer) -> None:
        try:
            self._builder = writer._Writer__chunk_builder  # type: ignore[attr-defined]
            self._statistics = writer._Writer__statistics  # type: ignore[attr-defined]
            self._chunk_size = int(writer._Writer__chunk_size)  # type: ignore[attr-defined]
            self._finalize_chunk = writer._Writer__finalize_chunk  # type: ignore[attr-defined]
            for have in (self._builder.record_writer._buffer.tell, self._builder.message_indices.get,
                         self._statistics.channel_message_counts.get):
                callable(have)
            self._builder.num_messages + self._builder.message_start_time + self._builder.message_end_time
            self._statistics.message_count + self._statistics.message_start_time + self._statistics.message_end_time
        except AttributeError as exc:
            raise BagWriteError(
                "mcap.writer.Writer: expected the chunk builder, statistics and chunk size of mcap==1.6.0 "
                f"(requirements.txt), missing {exc.name!r}: the installed mcap differs"
            ) from None

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        """``Writer.add_message(channel_id, log_time, data, publish_time, sequence)``."""
        statistics = self._statistics
        if statistics.message_count == 0 or log_time < statistics.message_start_time:
            statistics.message_start_time = log_time
        if log_time > statistics.message_end_time:
            statistics.message_end_time = log_time
        statistics.channel_message_counts[channel_id] += 1
        statistics.message_count += 1
        builder = self._builder
        if builder.num_messages == 0 or log_time < builder.message_start_time:
            builder.message_start_time = log_time
        if log_time > builder.message_end_time:
            builder.message_end_time = log_time
        buffer = builder.record_writer._buffer  # a new one for each chunk
        offset = buffer.tell()
        index = builder.message_indices.get(channel_id)
        if index is None:
            index = builder.message_indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, offset))
        builder.num_messages += 1
        buffer.write(_MESSAGE_HEAD.pack(_MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time,
                                        publish_time))
        buffer.write(data)
        if buffer.tell() > self._chunk_size:
            self._finalize_chunk()

    def add_batch(self, messages: Sequence[tuple[int, bytes, int, int]], log_time: int) -> None:
        """:meth:`add` of each ``(channel_id, data, publish_time, sequence)`` of ``messages`` in turn, all at
        ``log_time``: the same bytes, with what does not depend on the message done once per batch (the file's time
        range and count) or once per chunk (the chunk's time range and buffer) instead of per message."""
        if not messages:
            return
        statistics = self._statistics
        if statistics.message_count == 0 or log_time < statistics.message_start_time:
            statistics.message_start_time = log_time
        if log_time > statistics.message_end_time:
            statistics.message_end_time = log_time
        statistics.message_count += len(messages)
        channel_counts = statistics.channel_message_counts
        builder, chunk_size, pack = self._builder, self._chunk_size, _MESSAGE_HEAD.pack
        indices = builder.message_indices  # the same dict for every chunk (cleared when one is closed)
        chunk_open = False
        for channel_id, data, publish_time, sequence in messages:
            if not chunk_open:  # the batch's first message, or the first after a chunk was closed
                if builder.num_messages == 0 or log_time < builder.message_start_time:
                    builder.message_start_time = log_time
                if log_time > builder.message_end_time:
                    builder.message_end_time = log_time
                buffer = builder.record_writer._buffer  # a new one for each chunk
                write, tell = buffer.write, buffer.tell
                chunk_open = True
            channel_counts[channel_id] += 1
            index = indices.get(channel_id)
            if index is None:
                index = indices[channel_id] = _MessageIndex(channel_id=channel_id, records=[])
            index.records.append((log_time, tell()))
            builder.num_messages += 1
            write(pack(_MESSAGE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time, publish_time))
            write(data)
            if tell() > chunk_size:
                self._finalize_chunk()
                chunk_open = False


class BagWriter:
    """rosbag2 MCAP bag writer (a context manager); see the module docstring for the format.

    ``bag_dir`` must not exist or be an empty folder; its parents are created. ``compression`` is
    ``"none"`` or ``"zstd"`` (per chunk). ``custom_data`` (string to string) goes into ``metadata.yaml`` and,
    at open, into an MCAP metadata record ``crs_pbvs.custom_data`` (so that it survives a crash).
    ``metadata.yaml`` is written at close only, as rosbag2 does: a folder without it is a bag that was not
    finished, which every reader reports instead of reading it as empty; ``repair_bag`` rebuilds it.
    """

    def __init__(
        self,
        bag_dir: str | os.PathLike[str],
        *,
        compression: str = "none",
        custom_data: Mapping[str, str] | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        fsync: bool = True,
        flush_interval_s: float | None = 1.0,
    ) -> None:
        self.bag_dir = Path(bag_dir)
        if compression not in COMPRESSIONS:
            raise BagWriteError(
                f"{self.bag_dir}: compression: expected one of {sorted(COMPRESSIONS)}, got {compression!r}"
            )
        if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
            raise BagWriteError(f"{self.bag_dir}: chunk_size: expected an integer >= 1 byte, got {chunk_size!r}")
        if flush_interval_s is not None and not flush_interval_s > 0:
            raise BagWriteError(f"{self.bag_dir}: flush_interval_s: expected > 0 s or None, got {flush_interval_s!r}")
        self.custom_data = _check_custom_data(custom_data, self.bag_dir)
        self.compression = compression
        self.path = self.bag_dir / f"{self.bag_dir.name}_0.mcap"
        self._lock = threading.Lock()
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._first_ns: int | None = None
        self._last_ns: int | None = None
        self._count = 0
        self._chunk_started: float | None = None
        self._flush_interval_s = flush_interval_s
        self._failure: BagWriteError | None = None
        self._closed = False

        _prepare_folder(self.bag_dir)
        self._file = _SyncedFile(self.path, fsync)
        try:
            self._mcap = Writer(
                self._file,  # type: ignore[arg-type]
                chunk_size=chunk_size,
                compression=COMPRESSIONS[compression],
            )
            self._chunk_indexes = _spool_chunk_indexes(self._mcap)
            chunk_messages = _ChunkMessages(self._mcap)
            self._add_message, self._add_batch = chunk_messages.add, chunk_messages.add_batch
            self._mcap.start(profile=PROFILE, library=LIBRARY)
            if self.custom_data:  # on disk at once, so that repair_bag finds it after a crash
                self._mcap.add_metadata(CUSTOM_DATA_RECORD, dict(self.custom_data))
        except BagWriteError:
            if hasattr(self, "_chunk_indexes"):
                self._chunk_indexes.close()
            self._file.close()
            raise

    # -- topics and messages ---------------------------------------------------------------------------
    def add_topic(
        self,
        topic: str,
        type_name: str,
        qos_profiles: Iterable[QosProfile] = (QosProfile(),),
        definition: MessageDefinition | None = None,
    ) -> int:
        """Register ``topic`` of ``pkg/msg/Type`` with its publishers' offered QoS; returns the channel id.

        ``definition`` defaults to the installed one (``msgdefs.message_definition``). Registering the
        same topic and type again is a no-op; another type on a known topic is an error.
        """
        with self._lock:
            self._check_open()
            if not isinstance(topic, str) or not topic.startswith("/"):
                raise BagWriteError(f"{self.path}: topic: expected an absolute name '/...', got {topic!r}")
            long_type = normalise_type_name(type_name)
            known = self._topics.get(topic)
            if known is not None:
                if known.type_name != long_type:
                    raise BagWriteError(
                        f"{self.path}: topic {topic} is already recorded as {known.type_name}, got {long_type}"
                    )
                return known.channel_id
            definition = definition or message_definition(long_type)
            qos = tuple(qos_profiles)
            if not all(isinstance(q, QosProfile) for q in qos):
                raise BagWriteError(
                    f"{self.path}: qos_profiles of {topic}: expected QosProfile items, got {qos!r:.120}"
                )
            schema_id = self._schemas.get(long_type)
            try:
                if schema_id is None:
                    schema_id = self._mcap.register_schema(long_type, SCHEMA_ENCODING, definition.text.encode())
                    self._schemas[long_type] = schema_id
                channel_id = self._mcap.register_channel(
                    topic,
                    MESSAGE_ENCODING,
                    schema_id,
                    {"offered_qos_profiles": profiles_yaml(qos), "topic_type_hash": definition.type_hash},
                )
            except BaseException as exc:
                self._failure = _as_write_failure(exc, self.path)
                raise
            self._topics[topic] = _Topic(topic, long_type, channel_id, qos, definition.type_hash)
            return channel_id

    def write(self, topic: str, cdr: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one CDR-serialised message of a registered topic.

        ``log_time_ns`` is the receive time (ns, the recorder's clock: simulated under use_sim_time),
        ``publish_time_ns`` the sender's (defaults to the log time).
        """
        publish = log_time_ns if publish_time_ns is None else publish_time_ns
        with self._lock:
            entry = self._topics.get(topic)
            if (entry is None or self._closed or self._failure is not None or type(cdr) is not bytes
                    or type(log_time_ns) is not int or type(publish) is not int or log_time_ns < 0 or publish < 0):
                cdr = self._checked(topic, cdr, log_time_ns, publish)  # the unusual case: raises or converts
                entry = self._topics[topic]
            entry.count += 1
            try:
                self._add_message(entry.channel_id, log_time_ns, cdr, publish, entry.count)
                self._close_chunk_if_due()
            except BaseException as exc:
                self._failure = _as_write_failure(exc, self.path)
                entry.count -= 1
                raise
            self._count += 1
            if self._first_ns is None or log_time_ns < self._first_ns:
                self._first_ns = log_time_ns
            if self._last_ns is None or log_time_ns > self._last_ns:
                self._last_ns = log_time_ns

    def write_batch(self, messages: Sequence[tuple[str, bytes, int | None]], log_time_ns: int) -> None:
        """:meth:`write` of each ``(topic, cdr, publish_time_ns)`` of ``messages`` in turn, all with the log time
        ``log_time_ns`` (a publish time None: the log time). The same bag as those calls, the per-message work in one
        loop: for a caller that takes a batch of messages at one time (the in-process graph records a tick of
        simulated time at once). A message that :meth:`write` would refuse raises the same error after the messages
        before it were written."""
        with self._lock:
            usable = not self._closed and self._failure is None and type(log_time_ns) is int and log_time_ns >= 0
            topics = self._topics
            batch: list[tuple[int, bytes, int, int]] = []
            refused: BagWriteError | None = None
            for topic, cdr, publish in messages:
                if publish is None:
                    publish = log_time_ns
                entry = topics.get(topic)
                if not usable or entry is None or type(cdr) is not bytes or type(publish) is not int or publish < 0:
                    try:
                        cdr = self._checked(topic, cdr, log_time_ns, publish)  # raises or converts
                    except BagWriteError as exc:
                        refused = exc
                        break
                    entry = topics[topic]
                entry.count += 1
                batch.append((entry.channel_id, cdr, publish, entry.count))
            if batch:
                try:
                    self._add_batch(batch, log_time_ns)
                    self._close_chunk_if_due()
                except BaseException as exc:
                    self._failure = _as_write_failure(exc, self.path)
                    raise
                self._count += len(batch)
                if self._first_ns is None or log_time_ns < self._first_ns:
                    self._first_ns = log_time_ns
                if self._last_ns is None or log_time_ns > self._last_ns:
                    self._last_ns = log_time_ns
            if refused is not None:
                raise refused

    def _close_chunk_if_due(self) -> None:
        """After a message (lock held): close the chunk when its first message is ``flush_interval_s`` old."""
        if self._flush_interval_s is not None:
            now = time.monotonic()
            if self._chunk_started is None:
                self._chunk_started = now
            elif now - self._chunk_started >= self._flush_interval_s:
                self._mcap.flush()
                self._chunk_started = None

    def _checked(self, topic: str, cdr: Any, log_time_ns: Any, publish: Any) -> bytes:
        """The checks of :meth:`write` one by one (lock held): raise the first that fails, else the data as bytes."""
        self._check_open()
        if topic not in self._topics:
            raise BagWriteError(f"{self.path}: topic {topic!r} was not added (add_topic first)")
        if not isinstance(cdr, bytes | bytearray | memoryview):
            raise BagWriteError(f"{self.path}: message on {topic}: expected CDR bytes, got {type(cdr).__name__}")
        if isinstance(log_time_ns, bool) or not isinstance(log_time_ns, int) or log_time_ns < 0:
            raise BagWriteError(f"{self.path}: log time on {topic}: expected an integer >= 0 ns, got {log_time_ns!r}")
        if isinstance(publish, bool) or not isinstance(publish, int) or publish < 0:
            raise BagWriteError(f"{self.path}: publish time on {topic}: expected an integer >= 0 ns, got {publish!r}")
        return bytes(cdr)

    def flush(self) -> None:
        """Close the current chunk and write it now (it is then recoverable after a crash)."""
        with self._lock:
            self._check_open()
            self._flush_chunk()

    def flush_if_due(self) -> bool:
        """Write the current chunk if its first message is ``flush_interval_s`` or more old; True if written.

        Called from a timer, so that at low message rates a chunk does not wait for the next message.
        """
        with self._lock:
            if self._closed or self._failure is not None or self._flush_interval_s is None:
                return False
            if self._chunk_started is None or time.monotonic() - self._chunk_started < self._flush_interval_s:
                return False
            self._flush_chunk()
            return True

    # -- state -----------------------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, str]:
        """Registered topics: name -> ``pkg/msg/Type``."""
        return {t.name: t.type_name for t in self._topics.values()}

    @property
    def message_counts(self) -> dict[str, int]:
        return {t.name: t.count for t in self._topics.values()}

    @property
    def message_count(self) -> int:
        return self._count

    @property
    def closed(self) -> bool:
        return self._closed

    def metadata(self) -> BagMetadata:
        """The metadata of what has been written so far."""
        start = NO_START_NS if self._first_ns is None else self._first_ns
        duration = 0 if self._first_ns is None or self._last_ns is None else self._last_ns - self._first_ns
        return BagMetadata(
            topics=tuple(
                TopicMetadata(t.name, t.type_name, MESSAGE_ENCODING, t.qos, t.type_hash, t.count)
                for t in self._topics.values()
            ),
            files=(FileMetadata(self.path.name, start, duration, self._count),),
            starting_time_ns=start,
            duration_ns=duration,
            message_count=self._count,
            custom_data=self.custom_data,
        )

    def _flush_chunk(self) -> None:
        """Write the current chunk (lock held); a failure is remembered (the writer then refuses more) and raised."""
        try:
            self._mcap.flush()
        except BaseException as exc:
            self._failure = _as_write_failure(exc, self.path)
            raise
        self._chunk_started = None

    def _check_open(self) -> None:
        if self._closed:
            raise BagWriteError(f"{self.path}: the bag writer is closed")
        if self._failure is not None:
            raise BagWriteError(f"{self.path}: the bag writer failed earlier: {self._failure}")

    # -- closing ---------------------------------------------------------------------------------------
    def close(self) -> BagMetadata:
        """Finish the MCAP file (last chunk, ``rosbag2`` record, summary) and write ``metadata.yaml``.

        Idempotent. After a failed write the file is closed as it is (repairable) and the error raised.
        """
        with self._lock:
            if self._closed:
                return self.metadata()
            self._closed = True
            md = self.metadata()
            try:
                if self._failure is None:
                    self._mcap.add_metadata("rosbag2", {"serialized_metadata": serialized_metadata(md)})
                    self._mcap.finish()
            except BaseException as exc:
                self._failure = _as_write_failure(exc, self.path)
            finally:
                self._chunk_indexes.close()
                try:
                    self._file.close()
                except BagWriteError as exc:
                    self._failure = self._failure or exc
            if self._failure is not None:
                raise BagWriteError(f"{self._failure} (bag closed unfinished; repair_bag recovers complete chunks)")
            write_metadata(self.bag_dir, md)
            return md

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if exc is None:
            self.close()
        else:
            try:
                self.close()
            except BagWriteError:
                if not isinstance(exc, BagWriteError):
                    raise


@lru_cache(maxsize=64)
def profiles_yaml(profiles: tuple[QosProfile, ...]) -> str:
    """``profiles_to_yaml``, once per distinct list (a recorder adds its topics at their first messages, mid-run, and
    formats the lists it expects when it starts: ``BagRecorderNode``)."""
    return profiles_to_yaml(profiles)


def _as_write_failure(exc: BaseException, path: Path) -> BagWriteError:
    """The failure a writer keeps after ``exc`` interrupted it inside the MCAP library.

    An exception there (a write error, or ``KeyboardInterrupt`` arriving in the middle of a chunk) can leave
    a chunk on disk that is not in the writer's index; finishing the file would then write a summary that
    silently misses it. So the writer stops, and ``close`` leaves the file for ``repair_bag``.
    """
    if isinstance(exc, BagWriteError):
        return exc
    return BagWriteError(f"{path}: a write was interrupted ({type(exc).__name__}); the bag is incomplete from here on")


def _check_custom_data(custom_data: Mapping[str, Any] | None, bag_dir: Path) -> dict[str, str] | None:
    if custom_data is None:
        return None
    if not isinstance(custom_data, Mapping) or not all(
        isinstance(k, str) and isinstance(v, str) for k, v in custom_data.items()
    ):
        raise BagWriteError(f"{bag_dir}: custom_data: expected a mapping of str to str, got {custom_data!r:.120}")
    return dict(custom_data)


def _prepare_folder(bag_dir: Path) -> None:
    """Create ``bag_dir`` (and parents); refuse an existing non-empty folder or a file in the way."""
    if bag_dir.exists():
        if not bag_dir.is_dir():
            raise BagWriteError(f"{bag_dir}: expected a folder for the bag, found an existing file")
        if any(bag_dir.iterdir()):
            raise BagWriteError(f"{bag_dir}: the bag folder already exists and is not empty; choose a new output")
    try:
        bag_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BagWriteError(f"{bag_dir}: cannot create the bag folder ({exc.strerror or exc})") from None
    if not os.access(bag_dir, os.W_OK | os.X_OK):
        raise BagWriteError(f"{bag_dir}: the bag folder is not writable")
