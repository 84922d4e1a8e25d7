"""Recorder and player on a live ROS graph in one process (own Context, the conftest's private domain).

What is published is compared with what the three independent readers find in the bag; a bag replayed
by the player and recorded again gives the same bytes; /clock, rate, offset, filter, remap and loop.
Waits are on conditions with deadlines, never sleeps.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.serialization import deserialize_message
from rclpy.time import Time
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock

from crs_pbvs.bag.errors import BagError, BagWriteError, PlaybackError
from crs_pbvs.bag.metadata import load_metadata
from crs_pbvs.bag.playback import PlaybackOptions
from crs_pbvs.bag.player import BagPlayer, play_bag
from crs_pbvs.bag.reader import message_class, open_bag
from crs_pbvs.bag.recorder_node import BagRecorderNode
from crs_pbvs.bag.recording import software_version
from crs_pbvs.bag.testing import SAMPLE_TOPIC_TYPES, same_message, sample_message

pytestmark = pytest.mark.ros
DATA_TOPICS = {t: ty for t, ty in SAMPLE_TOPIC_TYPES.items() if t != "/clock"}
LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Ros:
    """One Context and its executor: the graph's EventsExecutor spun from the test's thread, or, for tests
    where the player publishes from the main thread, a SingleThreadedExecutor in a background thread
    (an EventsExecutor spinning in another thread blocks ``publish`` and ``create_publisher`` on these
    wheels)."""

    def __init__(self, threaded: bool = False) -> None:
        self.context = Context()
        rclpy.init(args=[], context=self.context)
        self.threaded = threaded
        self.executor: Any = (SingleThreadedExecutor if threaded else EventsExecutor)(context=self.context)
        self.nodes: list[Node] = []
        self._thread: threading.Thread | None = None

    def add(self, node: Node) -> Node:
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node: Node) -> None:
        self.nodes.remove(node)
        self.executor.remove_node(node)
        node.destroy_node()

    def node(self, name: str) -> Node:
        return self.add(Node(name, context=self.context))

    def start(self) -> None:
        assert self.threaded
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def spin_until(self, condition: Callable[[], bool], timeout_s: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                return False
            if self._thread is None:
                self.executor.spin_once(timeout_sec=0.01)
            else:
                time.sleep(0.005)  # the background thread spins; this only polls the condition
        return True

    def close(self) -> None:
        self.executor.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for node in self.nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture
def ros() -> Iterator[Ros]:
    r = Ros()
    yield r
    r.close()


@pytest.fixture
def ros_threaded() -> Iterator[Ros]:
    r = Ros(threaded=True)
    yield r
    r.close()


def recorder(ros: Ros, out: Path, topics: list[str], **params: Any) -> BagRecorderNode:
    overrides = [Parameter("output", value=str(out)), Parameter("topics", value=topics)]
    overrides += [Parameter(k, value=v) for k, v in params.items()]
    rec = BagRecorderNode(
        context=ros.context, parameter_overrides=overrides, custom_data={"test": "yes"}, node_name=f"rec_{out.name}"
    )
    ros.add(rec)
    return rec


def publish_samples(ros: Ros, rec: BagRecorderNode, n: int, on_publish: Callable[[int], None] | None = None):  # type: ignore[no-untyped-def]
    node = ros.node("sample_publisher")
    pubs = {
        t: node.create_publisher(message_class(ty), t, LATCHED if t == "/camera/camera_info" else 10)
        for t, ty in DATA_TOPICS.items()
    }
    assert ros.spin_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()))
    rng = np.random.default_rng(11)
    sent: dict[str, list[Any]] = {t: [] for t in DATA_TOPICS}
    for i in range(n):
        if on_publish is not None:
            on_publish(i)
        for t, pub in pubs.items():
            msg = sample_message(t, i, rng)
            pub.publish(msg)
            sent[t].append(msg)
        # one round at a time, so that a KEEP_LAST queue never overflows
        assert ros.spin_until(lambda i=i: all(rec.received[t] >= i + 1 for t in DATA_TOPICS))
    ros.remove(node)  # its latched camera_info would reach later recorders too
    return sent


def record_samples(ros: Ros, out: Path, n: int) -> Path:
    """A bag at ``out`` of ``n`` rounds of sample messages on every data topic; returns ``out``."""
    rec = recorder(ros, out, list(DATA_TOPICS))
    publish_samples(ros, rec, n)
    rec.close()
    return out


def test_recorded_messages_equal_published_in_three_readers(ros: Ros, tmp_path: Path) -> None:
    out = tmp_path / "rec"
    rec = recorder(ros, out, [*DATA_TOPICS, "/not_published"], use_sim_time=True, compression="zstd")
    clock = rec.get_clock()
    times: list[int] = []

    def set_time(i: int) -> None:  # simulated time, as the in-process graph drives it
        ns = 7_000_000_000 + 10_000_000 * i
        clock.set_ros_time_override(Time(nanoseconds=ns, clock_type=clock.clock_type))  # type: ignore[attr-defined]
        times.append(ns)

    sent = publish_samples(ros, rec, 15, set_time)
    assert "/not_published" not in rec.topics  # type unknown until announced: not subscribed, not invented
    rec.close()
    md = load_metadata(out)
    assert {t.name: t.message_count for t in md.topics} == {t: 15 for t in DATA_TOPICS}
    assert md.custom_data == {"software_version": software_version(), "test": "yes"}
    (camera_info,) = [t for t in md.topics if t.name == "/camera/camera_info"]
    assert camera_info.offered_qos_profiles[0].durability == "transient_local"  # the publisher's QoS

    with open_bag(out) as reader:
        got: dict[str, list[Any]] = {t: [] for t in DATA_TOPICS}
        for m in reader.read_messages():
            got[m.topic].append(m)
    for t in DATA_TOPICS:
        assert [m.log_time_ns for m in got[t]] == times  # log time = simulated receive time
        assert all(same_message(a.message, b) for a, b in zip(got[t], sent[t], strict=True)), t

    with AnyReader([out]) as ar:  # folder: only works when channel QoS/type-hash metadata match metadata.yaml
        assert {c.topic: c.msgcount for c in ar.connections} == {t: 15 for t in DATA_TOPICS}
        feats = [ar.deserialize(raw, c.msgtype) for c, _, raw in ar.messages() if c.topic == "/camera/features"]
    ref = [np.array([[p.x, p.y] for p in m.polygon.points], dtype=np.float32) for m in sent["/camera/features"]]
    assert all(
        np.array_equal([[p.x, p.y] for p in f.polygon.points], r, equal_nan=True)
        for f, r in zip(feats, ref, strict=True)
    )
    with AnyReader([out / "rec_0.mcap"]) as ar:
        assert sum(1 for _ in ar.messages()) == 15 * len(DATA_TOPICS)
    with open(out / "rec_0.mcap", "rb") as stream:
        decoded = [
            (ch.topic, obj)
            for _, ch, _, obj in make_reader(stream, decoder_factories=[DecoderFactory()]).iter_decoded_messages()
        ]
    js = [obj.position for topic, obj in decoded if topic == "/joint_states"]
    assert [list(p) for p in js] == [list(m.position) for m in sent["/joint_states"]]


def test_replayed_bag_recorded_again_gives_the_same_messages(ros_threaded: Ros, tmp_path: Path) -> None:
    ros = ros_threaded
    first = record_samples(ros, tmp_path / "first", 10)
    rec2 = recorder(ros, tmp_path / "second", list(DATA_TOPICS))
    player_node = ros.node("player")
    ros.start()
    with BagPlayer(first, PlaybackOptions(rate=20.0, wait_for_subscribers=1), node=player_node) as player:
        # the first recorder's subscriptions are gone: exactly one reader (rec2) per topic
        report = player.play()
    assert report.message_count == 10 * len(DATA_TOPICS)
    # the second recorder drains its queues after play() returns: up to 60 s on a machine under load (it returns
    # as soon as all are in, and a lost message still fails here)
    assert ros.spin_until(lambda: sum(rec2.received.values()) == report.message_count, timeout_s=60.0)
    rec2.close()
    with open_bag(first) as a, open_bag(tmp_path / "second") as b:
        msgs_a = {t: [m.data for m in a.messages([t])] for t in DATA_TOPICS}
        msgs_b = {t: [m.data for m in b.messages([t])] for t in DATA_TOPICS}
        assert a.topics == b.topics
    assert msgs_a == msgs_b  # byte for byte, per topic and in order


def test_player_clock_offset_filter_remap_and_loop(ros_threaded: Ros, tmp_path: Path) -> None:
    ros = ros_threaded
    bag = record_samples(ros, tmp_path / "src", 6)
    with open_bag(bag) as reader:
        log_times = [m.log_time_ns for m in reader.messages(["/joint_states"])]
        start, end = reader.start_ns, reader.end_ns
    listener = ros.node("listener")
    follower = ros.add(
        Node("follower", context=ros.context, parameter_overrides=[Parameter("use_sim_time", value=True)])
    )
    clocks: list[int] = []
    received: list[Any] = []
    listener.create_subscription(Clock, "/clock", lambda m: clocks.append(Time.from_msg(m.clock).nanoseconds), 100)
    listener.create_subscription(
        message_class("sensor_msgs/msg/JointState"), "/replay/joint_states", received.append, 100
    )
    ros.start()
    offset_s = (log_times[2] - start) * 1e-9  # start at the third joint state
    report = play_bag(
        bag, rate=5.0, start_offset_s=offset_s, topics=["/joint_states"],
        remap={"/joint_states": "/replay/joint_states"}, publish_clock=True, clock_rate_hz=200.0,
        wait_for_subscribers=1, context=ros.context,
    )  # fmt: skip
    assert report.published == {"/replay/joint_states": 4}
    assert ros.spin_until(lambda: len(received) == 4 and len(clocks) == report.clock_messages)
    assert [m.position[0] for m in received] == [m.position[0] for m in _joint_states(bag)[2:]]
    assert clocks == sorted(clocks) and clocks[0] == log_times[2] and clocks[-1] == log_times[-1]
    assert ros.spin_until(lambda: follower.get_clock().now().nanoseconds == log_times[-1])  # use_sim_time follows
    assert report.wall_time_s >= (log_times[-1] - log_times[2]) * 1e-9 / 5.0  # never early
    assert end >= log_times[-1]

    looped = BagPlayer(bag, PlaybackOptions(rate=math.inf, loop=True, topics=("/pbvs/error",)), context=ros.context)
    stopper = threading.Thread(target=lambda: (ros.spin_until(lambda: looped.report.loops >= 3), looped.stop()))
    stopper.start()
    loop_report = looped.play()
    stopper.join()
    looped.close()
    assert loop_report.stopped and loop_report.loops >= 3
    assert loop_report.published["/pbvs/error"] >= 3 * 6


def _joint_states(bag: Path) -> list[Any]:
    with open_bag(bag) as reader:
        return [m.message for m in reader.read_messages(["/joint_states"])]


def test_player_skips_uninstalled_types_of_a_rosbag2_bag(ros: Ros) -> None:
    interop = Path("/work/shared/interop/rosbag2_jazzy_topics_and_service_events.mcap")
    if not interop.exists():
        pytest.skip("interop bag not present")
    report = play_bag(interop, rate=math.inf, context=ros.context)
    assert report.message_count == 0
    assert set(report.skipped_types) == {
        "test_msgs/msg/Strings", "test_msgs/srv/BasicTypes_Event", "rosbag2_interfaces/msg/WriteSplitEvent",
    }  # fmt: skip


def test_player_and_recorder_reject_bad_input(ros: Ros, tmp_path: Path) -> None:
    (tmp_path / "junk.mcap").write_bytes(b"\x00" * 100)
    with pytest.raises(BagError, match=r"junk\.mcap: not an MCAP file"):
        play_bag(tmp_path / "junk.mcap", context=ros.context)
    for bad in ({"rate": 0.0}, {"start_offset_s": -1.0}, {"remap": {"a": "/b"}}):
        with pytest.raises(PlaybackError):
            PlaybackOptions(**bad)  # type: ignore[arg-type]
    rec = recorder(ros, tmp_path / "ok", ["/joint_states"])
    rec.close()
    with pytest.raises(PlaybackError, match="topics not in the bag"):
        play_bag(tmp_path / "ok", topics=["/nope"], context=ros.context)
    with pytest.raises(BagWriteError, match="already exists and is not empty"):
        recorder(ros, tmp_path / "ok", ["/joint_states"])
    with pytest.raises(BagError, match="compression"):
        recorder(ros, tmp_path / "c", ["/joint_states"], compression="lz77")
    with pytest.raises(BagError, match="custom_data"):
        recorder(ros, tmp_path / "d", ["/joint_states"], custom_data=["no equals sign"])


def test_recorder_discovers_topics_by_regex(ros: Ros, tmp_path: Path) -> None:
    node = ros.node("talker")
    pub = node.create_publisher(message_class("std_msgs/msg/Float64MultiArray"), "/extra/values", 10)
    rec = recorder(ros, tmp_path / "rx", ["/joint_states"], topic_regex="^/extra/", discovery_period=0.05)
    assert ros.spin_until(lambda: "/extra/values" in rec.topics and pub.get_subscription_count() >= 1)
    data = message_class("std_msgs/msg/Float64MultiArray")(data=[1.5, 2.5])
    pub.publish(data)
    assert ros.spin_until(lambda: rec.received["/extra/values"] == 1)
    rec.close()
    with open_bag(tmp_path / "rx") as reader:
        (m,) = list(reader.read_messages(["/extra/values"]))
        assert list(m.message.data) == [1.5, 2.5]
        assert reader.message_counts == {"/joint_states": 0, "/extra/values": 1}
    assert deserialize_message is not None


def test_tap_mode_records_handed_over_bytes(ros: Ros, tmp_path: Path) -> None:
    out = tmp_path / "tap"
    rec = BagRecorderNode(
        context=ros.context,
        subscribe=False,
        parameter_overrides=[Parameter("output", value=str(out)), Parameter("topics", value=["/joint_states", "/x"])],
    )
    ros.add(rec)
    assert list(rec.subscriptions) == []  # no DDS reader of its own
    rng = np.random.default_rng(3)
    msgs = [sample_message("/joint_states", i, rng) for i in range(5)]
    from crs_pbvs.bag.cdr import serialize

    for m in msgs:
        assert rec.record("/joint_states", serialize(m, "sensor_msgs/msg/JointState"))
    assert not rec.record("/camera/pose", b"\x00\x01\x00\x00")  # not selected: ignored
    with pytest.raises(BagWriteError, match="type of /x unknown"):
        rec.record("/x", b"\x00\x01\x00\x00")
    rec.close()
    with open_bag(out) as reader:
        got = [d.message for d in reader.read_messages()]
        assert reader.message_counts == {"/joint_states": 5}
    assert all(same_message(a, b) for a, b in zip(got, msgs, strict=True))
    with AnyReader([out]) as ar:
        assert [c.msgcount for c in ar.connections] == [5]


def test_held_taps_are_written_at_the_time_they_came(ros: Ros, tmp_path: Path) -> None:
    """hold_taps: record() holds, write_held() writes the batch logged at the node clock's time when the first came
    (refused, the messages kept, if the clock moved since), close() writes what is still held."""
    with pytest.raises(BagError, match=r"hold_taps: only for a tap \(subscribe=False\)"):
        BagRecorderNode(context=ros.context, hold_taps=True,
                        parameter_overrides=[Parameter("output", value=str(tmp_path / "no"))])
    out = tmp_path / "held"
    rec = BagRecorderNode(
        context=ros.context, subscribe=False, hold_taps=True,
        parameter_overrides=[Parameter("use_sim_time", value=True), Parameter("output", value=str(out)),
                             Parameter("topics", value=["/joint_states"])],
    )
    ros.add(rec)
    clock = rec.get_clock()
    rng = np.random.default_rng(4)
    msgs = [sample_message("/joint_states", i, rng) for i in range(6)]
    from crs_pbvs.bag.cdr import serialize

    data = [serialize(m, "sensor_msgs/msg/JointState") for m in msgs]
    clock.set_ros_time_override(Time(nanoseconds=5_000, clock_type=clock.clock_type))
    for d in data[:3]:
        assert rec.record("/joint_states", d)
    assert rec.writer.message_count == 0  # held
    rec.write_held()
    assert rec.writer.message_count == 3
    clock.set_ros_time_override(Time(nanoseconds=7_000, clock_type=clock.clock_type))
    rec.record("/joint_states", data[3], publish_time_ns=6_500)
    clock.set_ros_time_override(Time(nanoseconds=8_000, clock_type=clock.clock_type))
    with pytest.raises(BagWriteError, match=r"1 held messages came at 7000 ns but the node clock is at 8000 ns"):
        rec.write_held()
    rec.record("/joint_states", data[4])  # held with the one before (its log time would be 8000: it is not)
    assert rec.writer.message_count == 3
    rec.close()
    with open_bag(out) as reader:
        got = [(m.log_time_ns, m.data) for m in reader.messages()]
    assert got == [(5_000, d) for d in data[:3]] + [(7_000, data[3]), (7_000, data[4])]
    with (out / "held_0.mcap").open("rb") as f:
        publish = [m.publish_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert publish == [5_000, 5_000, 5_000, 6_500, 7_000]
    assert not rec.record("/joint_states", data[5])  # closed: not recorded


def test_a_failed_held_write_stops_the_recording_visibly(
    ros: Ros, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    rec = BagRecorderNode(
        context=ros.context, subscribe=False, hold_taps=True,
        parameter_overrides=[Parameter("use_sim_time", value=True), Parameter("output", value=str(tmp_path / "b")),
                             Parameter("topics", value=["/joint_states"])],
    )
    ros.add(rec)
    clock = rec.get_clock()
    clock.set_ros_time_override(Time(nanoseconds=1_000, clock_type=clock.clock_type))
    from crs_pbvs.bag.cdr import serialize

    def full(*_: object) -> None:
        raise BagWriteError("b_0.mcap: write failed after 4096 bytes (No space left on device)")

    monkeypatch.setattr(rec.writer, "write_batch", full)
    rec.record("/joint_states", serialize(sample_message("/joint_states", 0, np.random.default_rng(1)),
                                          "sensor_msgs/msg/JointState"))
    with pytest.raises(BagWriteError, match="No space left"):
        rec.write_held()
    assert rec.error is not None and "No space left" in str(rec.error)
    rec.write_held()  # the failed batch is not repeated
    monkeypatch.undo()
    rec.close()
