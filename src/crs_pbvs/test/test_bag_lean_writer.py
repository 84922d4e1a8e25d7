"""The writer's per-message path (``writer._ChunkMessages``) against the library's ``Writer.add_message``."""

from __future__ import annotations

import io
import random
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from crs_pbvs.bag.errors import BagWriteError
from crs_pbvs.bag.writer import BagWriter, _ChunkMessages


def _random_messages(seed: int, count: int) -> list[tuple[int, int, bytes, int, int]]:
    rng = random.Random(seed)
    out = []
    for i in range(count):
        log = rng.randrange(0, 10**12)  # not in order: the time ranges take min and max
        size = rng.choice((0, 1, 7, 64, 300, rng.randrange(0, 6000)))
        out.append((rng.randrange(1, 6), log, rng.randbytes(size), rng.randrange(0, 2**63), i % 2**32))
    return out


def _mcap_file(messages: list[tuple[int, int, bytes, int, int]], lean: bool, compression: CompressionType,
               chunk_size: int) -> bytes:
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=chunk_size, compression=compression)
    writer.start(profile="ros2", library="test")
    schema = writer.register_schema("pkg/msg/T", "ros2msg", b"int32 a")
    for i in range(1, 6):
        assert writer.register_channel(f"/t{i}", "cdr", schema) == i
    add = _ChunkMessages(writer).add if lean else writer.add_message
    for n, (channel, log, data, publish, sequence) in enumerate(messages):
        add(channel, log, data, publish, sequence)
        if n % 997 == 996:
            writer.flush()  # a chunk closed by the flush interval, between the size-closed ones
    writer.finish()
    return stream.getvalue()


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD])
@pytest.mark.parametrize("chunk_size", [1, 4096, 1024 * 1024])
def test_lean_messages_are_the_bytes_of_add_message(compression: CompressionType, chunk_size: int) -> None:
    messages = _random_messages(chunk_size, 3000)
    lean = _mcap_file(messages, True, compression, chunk_size)
    assert lean == _mcap_file(messages, False, compression, chunk_size)
    # and read back by the library's reader with CRC checks: every message, in order of writing per channel
    reader = make_reader(io.BytesIO(lean), validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == len(messages)
    assert summary.statistics.message_start_time == min(m[1] for m in messages)
    assert summary.statistics.message_end_time == max(m[1] for m in messages)
    got = sorted((m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)
                 for _, _, m in reader.iter_messages(log_time_order=False))
    assert got == sorted((c, s, log, p, d) for c, log, d, p, s in messages)


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_bag_writer_file_is_that_of_the_library_path(tmp_path: Path, compression: str) -> None:
    messages = _random_messages(7, 2000)
    files = []
    for variant in ("lean", "library"):
        writer = _five_topic_writer(tmp_path / variant / "bag", compression, custom_data={"k": "v"})
        if variant == "library":
            writer._add_message = writer._mcap.add_message  # type: ignore[method-assign]
        for channel, log, data, publish, _ in messages:
            writer.write(f"/t{channel}", data, log, publish)
        files.append(_closed_files(writer))
    assert files[0] == files[1]


def _five_topic_writer(bag: Path, compression: str, **options: Any) -> BagWriter:
    """A writer of small chunks, no fsync or flush interval, with topics /t1 ... /t5 (channels 1-5)."""
    writer = BagWriter(bag, compression=compression, chunk_size=8192, fsync=False, flush_interval_s=None, **options)
    for i in range(1, 6):
        writer.add_topic(f"/t{i}", "std_msgs/msg/String")
    return writer


def _closed_files(writer: BagWriter) -> tuple[bytes, bytes]:
    """Close ``writer``; the bytes of its MCAP file and of its metadata.yaml."""
    writer.close()
    return writer.path.read_bytes(), (writer.bag_dir / "metadata.yaml").read_bytes()


def test_a_writer_without_the_expected_internals_is_refused() -> None:
    writer = Writer(io.BytesIO(), use_chunking=False)
    with pytest.raises(BagWriteError, match=r"mcap==1\.6\.0.*the installed mcap differs"):
        _ChunkMessages(writer)


def _batches(seed: int, count: int) -> list[tuple[int, list[tuple[int, bytes, int, int]]]]:
    """Random batches of (channel, data, publish, sequence) with one log time each (not in order), 1-60 long."""
    rng = random.Random(seed)
    messages = _random_messages(seed, count)
    out, i = [], 0
    while i < len(messages):
        n = rng.randrange(1, 61)
        log = messages[i][1]
        out.append((log, [(c, d, p, s) for c, _, d, p, s in messages[i:i + n]]))
        i += n
    return out


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD])
@pytest.mark.parametrize("chunk_size", [1, 4096, 1024 * 1024])
def test_lean_batches_are_the_bytes_of_add_message(compression: CompressionType, chunk_size: int) -> None:
    batches = _batches(chunk_size + 1, 3000)
    files = []
    for lean in (True, False):
        stream = io.BytesIO()
        writer = Writer(stream, chunk_size=chunk_size, compression=compression)
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema("pkg/msg/T", "ros2msg", b"int32 a")
        for i in range(1, 6):
            writer.register_channel(f"/t{i}", "cdr", schema)
        chunk = _ChunkMessages(writer)
        for n, (log, batch) in enumerate(batches):
            if lean:
                chunk.add_batch(batch, log)
            else:
                for channel, data, publish, sequence in batch:
                    writer.add_message(channel, log, data, publish, sequence)
            if n % 31 == 30:
                writer.flush()  # a chunk closed by the flush interval, between batches
        writer.finish()
        files.append(stream.getvalue())
    assert files[0] == files[1]
    reader = make_reader(io.BytesIO(files[0]), validate_crcs=True)
    got = sorted((m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)
                 for _, _, m in reader.iter_messages(log_time_order=False))
    assert got == sorted((c, s, log, p, d) for log, batch in batches for c, d, p, s in batch)


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_write_batch_makes_the_bag_of_write(tmp_path: Path, compression: str) -> None:
    batches = _batches(11, 2000)
    files = []
    for variant in ("write", "batch"):
        writer = _five_topic_writer(tmp_path / variant / "bag", compression)
        for k, (log, batch) in enumerate(batches):
            publish_of = [None if (k + j) % 3 == 0 else p for j, (_, _, p, _) in enumerate(batch)]  # None: log time
            if variant == "batch":
                writer.write_batch([(f"/t{c}", d, p) for (c, d, _, _), p in zip(batch, publish_of, strict=True)], log)
            else:
                for (c, d, _, _), p in zip(batch, publish_of, strict=True):
                    writer.write(f"/t{c}", d, log, p)
        files.append(_closed_files(writer))
    assert files[0] == files[1]


def test_write_batch_writes_the_messages_before_a_refused_one(tmp_path: Path) -> None:
    writer = BagWriter(tmp_path / "bag", fsync=False, flush_interval_s=None)
    writer.add_topic("/a", "std_msgs/msg/String")
    good = b"\x00\x01\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00"
    with pytest.raises(BagWriteError, match=r"topic '/b' was not added"):
        writer.write_batch([("/a", good, None), ("/a", good, 5), ("/b", good, None), ("/a", good, None)], 10)
    with pytest.raises(BagWriteError, match=r"publish time on /a: expected an integer >= 0 ns, got -1"):
        writer.write_batch([("/a", good, -1)], 20)
    with pytest.raises(BagWriteError, match=r"log time on /a: expected an integer >= 0 ns, got -3"):
        writer.write_batch([("/a", good, None)], -3)
    writer.write_batch([("/a", bytearray(good), None)], 30)  # converted as write converts it
    md = writer.close()
    assert md.message_count == 3 and writer.message_counts == {"/a": 3}
    reader = make_reader(io.BytesIO((tmp_path / "bag" / "bag_0.mcap").read_bytes()), validate_crcs=True)
    got = [(m.sequence, m.log_time, m.publish_time) for _, _, m in reader.iter_messages(log_time_order=False)]
    assert got == [(1, 10, 10), (2, 10, 5), (3, 30, 30)]
    with pytest.raises(BagWriteError, match="closed"):
        writer.write_batch([("/a", good, None)], 40)
