"""Bags written by ``BagWriter`` read back by three independent readers; metadata, errors, repair.

No DDS here: messages are built in Python and encoded with ``crs_pbvs.bag.cdr``; ``rosbags`` (folder via
``AnyReader`` and the bare .mcap) and ``mcap_ros2``'s decoder must decode every one of them.
"""

from __future__ import annotations

import resource
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from crs_pbvs.bag.cdr import serialize
from crs_pbvs.bag.errors import BagError, BagFormatError, BagMetadataError, BagWriteError, MessageTypeError
from crs_pbvs.bag.info import bag_info, format_bag_info
from crs_pbvs.bag.metadata import load_metadata, metadata_to_yaml, parse_metadata_yaml
from crs_pbvs.bag.msgdefs import SEPARATOR, message_definition
from crs_pbvs.bag.qos import QosProfile, parse_profiles, profiles_to_yaml
from crs_pbvs.bag.reader import open_bag
from crs_pbvs.bag.repair import repair_bag
from crs_pbvs.bag.testing import SAMPLE_TOPIC_TYPES, same_message, sample_message
from crs_pbvs.bag.writer import BagWriter

INTEROP = Path(__file__).resolve().parents[3] / "../shared/interop/rosbag2_jazzy_topics_and_service_events.mcap"
INTEROP = INTEROP if INTEROP.exists() else Path("/work/shared/interop/rosbag2_jazzy_topics_and_service_events.mcap")


def write_sample_bag(bag_dir: Path, n: int = 12, **kwargs) -> list[tuple[str, object, int, int]]:
    """Write ``n`` messages of every graph topic; return what was written (topic, msg, log, publish)."""
    rng = np.random.default_rng(7)
    written = []
    qos = (QosProfile(depth=5, durability="transient_local"),)
    with BagWriter(bag_dir, custom_data={"scenario": "gain: 0.5\nseed: 3\n", "version": "0.1.0"}, **kwargs) as w:
        for topic, type_name in SAMPLE_TOPIC_TYPES.items():
            w.add_topic(topic, type_name, qos if topic == "/camera/camera_info" else (QosProfile(),))
        for i in range(n):
            for k, topic in enumerate(SAMPLE_TOPIC_TYPES):
                msg = sample_message(topic, i, rng)
                log_ns = 5_000_000_000 + 10_000_000 * i + k
                written.append((topic, msg, log_ns, log_ns - 1000))
                w.write(topic, serialize(msg, SAMPLE_TOPIC_TYPES[topic]), log_ns, log_ns - 1000)
    return written


# -- message definitions --------------------------------------------------------------------------------
@pytest.mark.parametrize("type_name", sorted(set(SAMPLE_TOPIC_TYPES.values())))
def test_definition_layout_and_hash_match_independent_parsers(type_name: str) -> None:
    d = message_definition(type_name)
    pkg, _, name = type_name.split("/")
    root = (Path(__import__(pkg).__path__[0]).parents[3] / "share" / pkg / "msg" / f"{name}.msg").read_text()
    sections = d.text.split(f"\n{SEPARATOR}\n")
    assert sections[0] == root  # the root definition verbatim
    deps = [s.split("\n", 1)[0].removeprefix("MSG: ") for s in sections[1:]]
    assert len(deps) == len(set(deps))  # each dependency once
    # rosbags parses the whole text into types; its RIHS01 hash of the root equals the installed one.
    store = get_typestore(Stores.EMPTY)
    types = get_types_from_msg(sections[0], type_name)
    for dep, section in zip(deps, sections[1:], strict=True):
        dpkg, dname = dep.split("/")
        types.update(get_types_from_msg(section.split("\n", 1)[1], f"{dpkg}/msg/{dname}"))
    store.register(types)
    assert store.hash_rihs01(type_name) == d.type_hash
    # the closure of dependencies is complete: every nested type of every field is in the text
    assert {t for t in types if t != type_name} == {f"{p}/msg/{n}" for p, n in (x.split("/") for x in deps)}


def test_bad_type_names_are_rejected() -> None:
    for bad in ("JointState", "sensor_msgs/msg/", "a/b/c/d", 3):
        with pytest.raises(MessageTypeError, match="expected 'pkg/msg/Type'"):
            message_definition(bad)  # type: ignore[arg-type]
    with pytest.raises(MessageTypeError, match="not installed"):
        message_definition("no_such_pkg/msg/Thing")


# -- QoS and metadata -------------------------------------------------------------------------------------
def test_qos_yaml_round_trip_and_v8_numbers() -> None:
    profiles = [QosProfile(), QosProfile(history="keep_all", depth=0, reliability="best_effort", deadline_ns=5)]
    assert parse_profiles(profiles_to_yaml(profiles)) == profiles
    v8 = (
        "- history: 1\n  depth: 10\n  reliability: 1\n  durability: 2\n  deadline: {sec: 9223372036, nsec: 854775807}\n"
    )
    v8 += "  lifespan: {sec: 0, nsec: 7}\n  liveliness: 1\n  liveliness_lease_duration: {sec: 1, nsec: 0}\n"
    v8 += "  avoid_ros_namespace_conventions: false"
    (p,) = parse_profiles(v8)
    assert (p.history, p.reliability, p.durability, p.lifespan_ns, p.liveliness_lease_duration_ns) == (
        "keep_last", "reliable", "volatile", 7, 1_000_000_000,
    )  # fmt: skip
    with pytest.raises(BagError, match="reliability"):
        parse_profiles(v8.replace("reliability: 1", "reliability: 9"))


def test_metadata_yaml_round_trip(tmp_path: Path) -> None:
    write_sample_bag(tmp_path / "bag", n=3)
    md = load_metadata(tmp_path / "bag")
    assert parse_metadata_yaml(metadata_to_yaml(md), "x") == md
    assert md.version == 9 and md.message_count == 3 * len(SAMPLE_TOPIC_TYPES)
    assert md.custom_data == {"scenario": "gain: 0.5\nseed: 3\n", "version": "0.1.0"}
    with pytest.raises(BagMetadataError, match="x: missing key 'version'"):
        parse_metadata_yaml("rosbag2_bagfile_information: {storage_identifier: mcap}", "x")


# -- the round trip through three readers ------------------------------------------------------------------
@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_every_message_read_back_by_three_readers(tmp_path: Path, compression: str) -> None:
    bag = tmp_path / "run"
    written = write_sample_bag(bag, compression=compression, chunk_size=4096)
    md = load_metadata(bag)
    mcap_file = bag / "run_0.mcap"
    assert md.relative_file_paths == ("run_0.mcap",)
    expected_counts = {t: sum(1 for w in written if w[0] == t) for t in SAMPLE_TOPIC_TYPES}
    assert {t.name: t.message_count for t in md.topics} == expected_counts

    # 1. our reader, deserialised with rclpy's deserialize_message
    with open_bag(bag) as reader:
        got = list(reader.read_messages())
    assert len(got) == len(written)
    for (topic, msg, log_ns, pub_ns), dec in zip(written, got, strict=True):
        assert (dec.topic, dec.log_time_ns, dec.publish_time_ns) == (topic, log_ns, pub_ns)
        assert same_message(dec.message, msg), topic

    # 2. rosbags, on the folder (needs matching QoS/type-hash metadata) and on the bare file
    for source in (bag, mcap_file):
        with AnyReader([source]) as ar:
            assert {c.topic: c.msgcount for c in ar.connections} == expected_counts or source == mcap_file
            decoded = [(c.topic, t, ar.deserialize(raw, c.msgtype)) for c, t, raw in ar.messages()]
        assert [(d[0], d[1]) for d in decoded] == [(w[0], w[2]) for w in written]
        for (_, msg, _, _), (topic, _, obj) in zip(written, decoded, strict=True):
            if topic == "/joint_states":
                assert np.array_equal(obj.position, msg.position) and obj.name == msg.name
            elif topic == "/camera/features":
                xy = np.array([[p.x, p.y] for p in obj.polygon.points])
                ref = np.array([[p.x, p.y] for p in msg.polygon.points], dtype=np.float32)
                assert np.array_equal(xy, ref, equal_nan=True)
            elif topic == "/diagnostics":
                assert obj.status[0].values[1].value == msg.status[0].values[1].value
            elif topic == "/object_pose_with_covariance":
                assert np.array_equal(obj.pose.covariance, msg.pose.covariance)

    # 3. mcap_ros2's decoder on the bare file
    with open(mcap_file, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded2 = [(ch.topic, m.log_time, obj) for _, ch, m, obj in reader.iter_decoded_messages()]
        summary = reader.get_summary()
        assert summary is not None
        for ch in summary.channels.values():  # the channel metadata agrees with metadata.yaml
            (tmd,) = [t for t in md.topics if t.name == ch.topic]
            assert parse_profiles(ch.metadata["offered_qos_profiles"]) == list(tmd.offered_qos_profiles)
            assert ch.metadata["topic_type_hash"] == tmd.type_description_hash
        assert {ci.compression for ci in summary.chunk_indexes} == {"" if compression == "none" else "zstd"}
        assert [m.name for m in reader.iter_metadata()] == ["crs_pbvs.custom_data", "rosbag2"]
    assert [(d[0], d[1]) for d in decoded2] == [(w[0], w[2]) for w in written]
    for (topic, msg, _, _), (_, _, obj) in zip(written, decoded2, strict=True):
        if topic == "/pbvs/error":
            assert obj.twist.angular.z == msg.twist.angular.z
        elif topic == "/camera/camera_info":
            assert list(obj.k) == list(msg.k) and obj.distortion_model == "plumb_bob"


def test_info_counts_and_layout(tmp_path: Path) -> None:
    write_sample_bag(tmp_path / "b", n=4)
    info = bag_info(tmp_path / "b")
    assert info.message_count == 4 * len(SAMPLE_TOPIC_TYPES)
    assert {t.name: t.message_count for t in info.topics} == dict.fromkeys(SAMPLE_TOPIC_TYPES, 4)
    assert info.duration_ns == info.end_ns - info.start_ns == 30_000_000 + len(SAMPLE_TOPIC_TYPES) - 1
    text = format_bag_info(info)
    assert "Files:             b_0.mcap" in text and f"Messages:          {4 * len(SAMPLE_TOPIC_TYPES)}" in text
    assert (
        "Topic: /camera/features | Type: geometry_msgs/msg/PolygonStamped | Count: 4 | Serialization Format: cdr"
        in text
    )
    assert f"Duration:          0.0300000{len(SAMPLE_TOPIC_TYPES) - 1:02d}s" in text


# -- a bag written by rosbag2 itself ------------------------------------------------------------------------
@pytest.mark.skipif(not INTEROP.exists(), reason="the rosbag2 interop bag is not on this machine")
def test_interop_bag_from_rosbag2() -> None:
    info = bag_info(INTEROP)
    assert info.message_count == 10
    assert {t.name: t.message_count for t in info.topics}["/test_service1/_service_event"] == 4
    assert "rosbag2_interfaces/msg/WriteSplitEvent" in info.unavailable_types
    text = format_bag_info(info)
    assert "Service: /test_service1 | Type: test_msgs/srv/BasicTypes | Event Count: 4" in text
    with open_bag(INTEROP) as reader:
        assert len(list(reader.messages())) == 10
        assert list(reader.read_messages()) == []  # no type of it is installed: skipped, and named
        assert set(reader.unavailable_types()) == {t.type for t in info.topics}


# -- errors -------------------------------------------------------------------------------------------------
def test_bad_files_give_one_clear_error(tmp_path: Path) -> None:
    write_sample_bag(tmp_path / "good", n=20, chunk_size=2048)
    good = (tmp_path / "good" / "good_0.mcap").read_bytes()
    cases = {
        "text.mcap": (b"this is not a bag\n", "not an MCAP file"),
        "empty.mcap": (b"", "not an MCAP file"),
        "truncated.mcap": (good[: len(good) // 2], "incomplete MCAP file"),
    }
    for name, (data, match) in cases.items():
        (tmp_path / name).write_bytes(data)
        for call in (bag_info, open_bag):
            with pytest.raises(BagFormatError, match=match) as exc:
                call(tmp_path / name)
            assert str(tmp_path / name) in str(exc.value)
    # a flipped byte inside a chunk: the chunk CRC fails when the messages are read
    corrupt = bytearray(good)
    corrupt[len(good) // 3] ^= 0xFF
    (tmp_path / "corrupt.mcap").write_bytes(bytes(corrupt))
    with pytest.raises(BagFormatError, match="corrupt") as exc:
        with open_bag(tmp_path / "corrupt.mcap") as reader:
            list(reader.messages())
    assert "corrupt.mcap" in str(exc.value)
    with pytest.raises(BagMetadataError, match=r"no metadata\.yaml"):
        open_bag(tmp_path)
    with pytest.raises(BagError, match="no such bag"):
        open_bag(tmp_path / "missing")
    md_path = tmp_path / "good" / "metadata.yaml"
    md_path.write_text(md_path.read_text().replace("message_count: 20\n", "message_count: 19\n", 1))
    with pytest.raises(BagMetadataError, match=r"metadata\.yaml says 19 messages"):
        open_bag(tmp_path / "good")


def test_writer_refuses_bad_targets_and_input(tmp_path: Path) -> None:
    write_sample_bag(tmp_path / "used", n=1)
    with pytest.raises(BagWriteError, match="already exists and is not empty"):
        BagWriter(tmp_path / "used")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(BagWriteError, match="cannot create the bag folder"):
        BagWriter(tmp_path / "afile" / "bag")
    with pytest.raises(BagWriteError, match="compression"):
        BagWriter(tmp_path / "c", compression="lz5")
    with BagWriter(tmp_path / "w") as w:
        with pytest.raises(BagWriteError, match="not added"):
            w.write("/nope", b"\x00\x01\x00\x00", 1)
        w.add_topic("/clock", "rosgraph_msgs/msg/Clock")
        with pytest.raises(BagWriteError, match="already recorded as rosgraph_msgs/msg/Clock"):
            w.add_topic("/clock", "std_msgs/msg/Header")
        with pytest.raises(BagWriteError, match="log time"):
            w.write("/clock", b"\x00\x01\x00\x00", -5)
    with pytest.raises(BagWriteError, match="closed"):
        w.write("/clock", b"\x00\x01\x00\x00", 1)


def test_full_disk_is_an_error_at_the_failing_write(tmp_path: Path) -> None:
    """A file-size limit makes write() fail with EFBIG, as a full disk fails with ENOSPC."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    w = BagWriter(tmp_path / "full", chunk_size=1024, flush_interval_s=None, fsync=False)
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    rng = np.random.default_rng(0)
    data = serialize(sample_message("/joint_states", 0, rng), "sensor_msgs/msg/JointState")
    written = 0
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, hard))
    try:
        with pytest.raises(BagWriteError, match=r"full_0.mcap: write failed after \d+ bytes") as exc:
            for i in range(10_000):
                w.write("/joint_states", data, i + 1)
                written += 1
        with pytest.raises(BagWriteError, match="failed earlier"):
            w.write("/joint_states", data, 99_999)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    assert "File too large" in str(exc.value)
    with pytest.raises(BagWriteError, match="closed unfinished"):
        w.close()
    report = repair_bag(tmp_path / "full")
    assert 0 < report.message_count <= written


def test_full_disk_is_an_error_at_the_failing_batch(tmp_path: Path) -> None:
    """write_batch on a full disk (EFBIG under a file-size limit): the batch whose chunk cannot be written raises,
    the writer refuses more, and repair_bag recovers the chunks written before."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    w = BagWriter(tmp_path / "fullb", chunk_size=1024, flush_interval_s=None, fsync=False)
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    data = serialize(sample_message("/joint_states", 0, np.random.default_rng(0)), "sensor_msgs/msg/JointState")
    written = 0
    resource.setrlimit(resource.RLIMIT_FSIZE, (64 * 1024, hard))
    try:
        with pytest.raises(BagWriteError, match=r"fullb_0.mcap: write failed after \d+ bytes"):
            for i in range(2_000):
                w.write_batch([("/joint_states", data, None)] * 5, i + 1)
                written += 5
        with pytest.raises(BagWriteError, match="failed earlier"):
            w.write_batch([("/joint_states", data, None)], 99_999)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
    with pytest.raises(BagWriteError, match="closed unfinished"):
        w.close()
    report = repair_bag(tmp_path / "fullb")
    assert 0 < report.message_count <= written


def test_an_interrupted_write_is_never_finished_as_if_complete(tmp_path: Path) -> None:
    """Ctrl-C in the middle of a chunk write: the writer refuses to write a summary that would miss it."""
    w = BagWriter(tmp_path / "intr", chunk_size=1024, flush_interval_s=None, fsync=False)
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    data = serialize(sample_message("/joint_states", 0, np.random.default_rng(0)), "sensor_msgs/msg/JointState")
    for i in range(100):
        w.write("/joint_states", data, i + 1)
    real_write = w._file.write
    calls = {"n": 0}

    def interrupted(chunk: bytes) -> int:
        n = real_write(chunk)  # the chunk reaches the disk, then the interrupt arrives before it is indexed
        if not n:
            return n
        calls["n"] += 1
        raise KeyboardInterrupt

    w._file.write = interrupted  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        for i in range(100, 200):
            w.write("/joint_states", data, i + 1)
    w._file.write = real_write  # type: ignore[method-assign]
    with pytest.raises(BagWriteError, match="interrupted"):
        w.close()
    report = repair_bag(tmp_path / "intr")
    assert report.message_count >= 100 and calls["n"] == 1  # the chunk written when interrupted is recovered too
    with open_bag(tmp_path / "intr") as reader:
        assert [m.log_time_ns for m in reader.messages()] == list(range(1, report.message_count + 1))


# -- crash recovery ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_repair_recovers_every_complete_chunk(tmp_path: Path, compression: str) -> None:
    full = tmp_path / "full"
    written = write_sample_bag(full, n=30, compression=compression, chunk_size=3000)
    data = (full / "full_0.mcap").read_bytes()
    with open(full / "full_0.mcap", "rb") as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes  # type: ignore[union-attr]
    assert len(chunks) > 4
    for cut in (chunks[2].chunk_start_offset + chunks[2].chunk_length, chunks[3].chunk_start_offset + 17):
        bag = tmp_path / f"cut{cut}"
        bag.mkdir()  # as a crashed recorder leaves it: a cut MCAP file, no metadata.yaml
        (bag / f"{bag.name}_0.mcap").write_bytes(data[:cut])
        with pytest.raises(BagMetadataError, match="no metadata"):
            open_bag(bag)
        complete = [c for c in chunks if c.chunk_start_offset + c.chunk_length <= cut]
        end_ns = max(c.message_end_time for c in complete)
        n_expected = sum(1 for w in written if w[2] <= end_ns)  # chunks hold consecutive messages
        report = repair_bag(bag)
        assert report.message_count == n_expected
        assert report.files[0].recovered_chunks == len(complete)
        assert (bag / f"{bag.name}_0.mcap.damaged").exists()
        with AnyReader([bag]) as ar:  # rosbags reads the repaired folder, counts from the new metadata.yaml
            assert sum(c.msgcount for c in ar.connections) == n_expected
            got = [(c.topic, t, ar.deserialize(raw, c.msgtype)) for c, t, raw in ar.messages()]
        assert [(g[0], g[1]) for g in got] == [(w[0], w[2]) for w in written[:n_expected]]
        with open_bag(bag) as reader:  # the custom data survives, from the record written at open
            assert reader.custom_data == {"scenario": "gain: 0.5\nseed: 3\n", "version": "0.1.0"}
            for dec, (topic, msg, _, _) in zip(reader.read_messages(), written, strict=False):
                assert dec.topic == topic and same_message(dec.message, msg)


def test_repair_of_a_complete_bag_only_rebuilds_metadata(tmp_path: Path) -> None:
    write_sample_bag(tmp_path / "ok", n=5)
    before = (tmp_path / "ok" / "ok_0.mcap").read_bytes()
    (tmp_path / "ok" / "metadata.yaml").unlink()
    report = repair_bag(tmp_path / "ok")
    assert report.files[0].was_complete and report.message_count == 5 * len(SAMPLE_TOPIC_TYPES)
    assert (tmp_path / "ok" / "ok_0.mcap").read_bytes() == before
    assert open_bag(tmp_path / "ok").custom_data is not None  # kept from the rosbag2 record


# -- memory of a long recording ------------------------------------------------------------------------------
def test_many_chunks_keep_the_writer_flat_and_the_summary_complete(tmp_path: Path) -> None:
    """The chunk indexes of a long recording (one chunk per flush) are not kept as Python objects: after a
    warm-up, 1500 more chunks add < 100 kB of traced memory (0.76 MB with mcap's in-memory list), and the
    summary written at close still indexes every chunk (an independent scan of the file finds as many)."""
    import tracemalloc

    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    data = serialize(sample_message("/joint_states", 0, np.random.default_rng(1)), SAMPLE_TOPIC_TYPES["/joint_states"])
    bag = tmp_path / "long"
    with BagWriter(bag, fsync=False, flush_interval_s=None) as w:
        w.add_topic("/joint_states", SAMPLE_TOPIC_TYPES["/joint_states"])
        for i in range(200):  # warm-up: caches, the channel's first chunk
            w.write("/joint_states", data, i + 1)
            w.flush()
        tracemalloc.start()
        try:
            before = tracemalloc.take_snapshot()
            for i in range(200, 1700):
                w.write("/joint_states", data, i + 1)
                w.flush()
            grown = sum(s.size_diff for s in tracemalloc.take_snapshot().compare_to(before, "filename"))
        finally:
            tracemalloc.stop()
    assert grown < 100_000, f"{grown} B for 1500 chunks"
    with open(bag / "long_0.mcap", "rb") as stream:
        indexes = make_reader(stream).get_summary().chunk_indexes  # type: ignore[union-attr]
    with open(bag / "long_0.mcap", "rb") as stream:
        scanned = [r for r in StreamReader(stream, emit_chunks=True).records if isinstance(r, Chunk)]
    assert len(indexes) == len(scanned) == 1700
    assert [(c.message_start_time, c.message_end_time) for c in indexes] == [
        (c.message_start_time, c.message_end_time) for c in scanned
    ]
    with AnyReader([bag]) as reader:
        assert [t for _, t, _ in reader.messages()] == list(range(1, 1701))
