"""The live view and the recorded scene.

``foxglove_bridge_node`` runs as its own process on 127.0.0.1 while the in-process graph publishes; a
WebSocket client (the ``websockets`` package) connects once with each Foxglove subprotocol, gets the
advertisement of the graph's topics, the scene and /tf, subscribes and checks that the CDR bytes it
gets are bytes the graph published. A client that sends garbage and drops its socket mid-stream does
not take the bridge down. Bags of a run with the scene are read whole by rosbags (folder and bare
.mcap) and mcap_ros2; their /tf and markers match the kinematics of the recorded joint states.
"""

from __future__ import annotations

import json
import queue
import re
import signal
import struct
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.serialization import deserialize_message
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from websockets.sync.client import ClientConnection, connect

from crs_pbvs.bag.msgdefs import message_definition
from crs_pbvs.experiment.graph import InProcessGraph
from crs_pbvs.experiment.monitor import GRAPH_MESSAGE_TYPES, IMAGE_MESSAGE_TYPES
from crs_pbvs.experiment.multiprocess import child_environment, executable
from crs_pbvs.experiment.scenario import load_scenario
from crs_pbvs.scene.markers import primitives_from_markers
from crs_pbvs.scene.tf import decode_tf
from crs_robot_sim.kinematics import JOINT_NAMES, forward_kinematics, link_frames

pytestmark = pytest.mark.ros
DEADLINE_S = 60.0
URL_LINE = re.compile(r"foxglove bridge: (ws://127\.0\.0\.1:(\d+))")


@pytest.fixture(scope="module")
def bridge() -> Iterator[tuple[str, subprocess.Popen[bytes]]]:
    """foxglove_bridge_node on 127.0.0.1, any free port, one process for the module's tests (each in-process graph
    comes and goes under it, as a live view outlives runs; its start-up costs ~3 CPU-s); stopped with SIGINT
    (exit code 0) at the end."""
    proc = subprocess.Popen(
        [executable("foxglove_bridge_node"), "--ros-args", "-p", "port:=0"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=child_environment(),
    )
    lines: queue.Queue[str] = queue.Queue()
    assert proc.stdout is not None
    stdout = proc.stdout
    threading.Thread(target=lambda: [lines.put(raw.decode(errors="replace")) for raw in stdout], daemon=True).start()
    url = None
    seen = []
    deadline = time.monotonic() + DEADLINE_S
    try:
        while url is None and time.monotonic() < deadline and proc.poll() is None:
            try:
                line = lines.get(timeout=0.2)
            except queue.Empty:
                continue
            seen.append(line)
            match = URL_LINE.search(line)
            if match:
                url = match.group(1)
        assert url is not None, f"the bridge printed no URL:\n{''.join(seen)}"
        yield url, proc
        assert proc.poll() is None, "the bridge died during the test"
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            raise
    assert code == 0


class Client:
    """A Foxglove WebSocket client on top of ``websockets.sync``: advertisements, subscriptions, data."""

    def __init__(self, url: str, subprotocol: str) -> None:
        # max_queue=None: frames the test has not read yet are buffered without limit; with the default (16) the
        # client stops reading once the data that keeps coming fills it, and close() then waits its whole
        # close_timeout (10 s) for the server's close frame queued behind that data.
        self.ws: ClientConnection = connect(url, subprotocols=[subprotocol], open_timeout=10, # type: ignore[list-item]
                                            max_queue=None)
        self.ws.__enter__()
        self.channels: dict[str, dict[str, Any]] = {}
        self.by_id: dict[int, str] = {}
        self.subscriptions: dict[int, str] = {}
        self.received: dict[str, list[bytes]] = {}
        self.server_info: dict[str, Any] | None = None

    def poll(self, timeout: float = 0.02) -> None:
        """Read every frame that has come (waiting up to ``timeout`` for the first), as a viewer reads. A client
        that read one frame per graph tick fell behind the frames a tick sends it; the server then keeps a full
        queue for it and drops the oldest messages (the SDK's ``message_backlog_size``), and in one CI run under
        load no marker array got through in 60 s while 4,532 joint states did."""
        wait = timeout
        while True:
            try:
                frame = self.ws.recv(timeout=wait)
            except TimeoutError:
                return
            wait = 0.0
            self._handle(frame)

    def _handle(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "serverInfo":
                self.server_info = msg
            elif msg["op"] == "advertise":
                for ch in msg["channels"]:
                    self.channels[ch["topic"]] = ch
                    self.by_id[ch["id"]] = ch["topic"]
            return
        opcode = frame[0]
        if opcode == 0x01:  # message data: opcode, uint32 subscription id, uint64 log time, payload
            sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
            self.received.setdefault(self.subscriptions[sub_id], []).append(bytes(frame[13:]))

    def subscribe(self, topics: list[str]) -> None:
        subs = []
        for topic in topics:
            sub_id = len(self.subscriptions) + 1
            self.subscriptions[sub_id] = topic
            subs.append({"id": sub_id, "channelId": self.channels[topic]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def close(self) -> None:
        self.ws.close()


def _as_published(data: bytes, published: set[bytes]) -> bool:
    """``data`` is one of the ``published`` CDR buffers, byte for byte. Between processes Fast DDS sends the
    payload padded with zero bytes to a multiple of 4 (the in-process monitor gets it unpadded), so up to 3
    trailing zero bytes that make the length a multiple of 4 are the transport's, not the message's."""
    if data in published:
        return True
    for pad in (1, 2, 3):
        if len(data) % 4 == 0 and data[-pad:] == bytes(pad) and data[:-pad] in published:
            return True
    return False


def _spin_until(graph: InProcessGraph, clients: list[Client], condition: Any, what: str) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not condition():
        if time.monotonic() > deadline:
            received = {topic: len(data) for client in clients for topic, data in client.received.items()}
            raise AssertionError(f"not within {DEADLINE_S} s: {what} (messages received per topic: {received})")
        graph.step()
        for client in clients:
            client.poll()


@pytest.mark.parametrize("subprotocol", ["foxglove.sdk.v1", "foxglove.websocket.v1"])
def test_a_client_of_either_subprotocol_gets_the_graph_topics_as_published(bridge, subprotocol: str) -> None:  # type: ignore[no-untyped-def]
    url, _ = bridge
    with InProcessGraph(load_scenario(None), keep_messages=True) as graph:
        client = Client(url, subprotocol)
        try:
            assert client.ws.subprotocol == subprotocol
            wanted = set(GRAPH_MESSAGE_TYPES) - {"/object_pose_with_covariance"}  # posit has no covariance
            _spin_until(graph, [client], lambda: wanted | {"/tf"} <= set(client.channels),
                        f"advertisement of {sorted(wanted)} and /tf")
            assert client.server_info is not None
            for topic in ("/joint_states", "/scene/markers"):
                ch = client.channels[topic]
                definition = message_definition(ch["schemaName"])
                assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")
                assert ch["schema"] == definition.text
            assert client.channels["/tf"]["schemaName"] == "foxglove.FrameTransforms"
            client.subscribe(["/joint_states", "/scene/markers", "/tf"])
            _spin_until(graph, [client], lambda: all(len(client.received.get(t, [])) >= 3
                                                     for t in ("/joint_states", "/scene/markers", "/tf")),
                        "3 messages on each subscribed topic")
        finally:
            client.close()
        published = {t: set(graph.monitor.messages[t]) for t in ("/joint_states", "/scene/markers")}
    for topic, msg_type in (("/joint_states", GRAPH_MESSAGE_TYPES["/joint_states"]),
                            ("/scene/markers", GRAPH_MESSAGE_TYPES["/scene/markers"])):
        for data in client.received[topic]:
            assert _as_published(data, published[topic]), f"{topic}: {len(data)} bytes the graph did not publish"
            deserialize_message(data, msg_type)
    js = deserialize_message(client.received["/joint_states"][-1], GRAPH_MESSAGE_TYPES["/joint_states"])
    assert list(js.name) == list(JOINT_NAMES)
    markers = deserialize_message(client.received["/scene/markers"][-1], GRAPH_MESSAGE_TYPES["/scene/markers"])
    assert "arm" in primitives_from_markers(markers)


def test_the_bridge_survives_garbage_and_a_client_that_vanishes_mid_stream(bridge) -> None:  # type: ignore[no-untyped-def]
    url, proc = bridge
    with InProcessGraph(load_scenario(None), keep_messages=True) as graph:
        rude = Client(url, "foxglove.websocket.v1")
        _spin_until(graph, [rude], lambda: "/joint_states" in rude.channels, "advertisement of /joint_states")
        rude.subscribe(["/joint_states"])
        _spin_until(graph, [rude], lambda: len(rude.received.get("/joint_states", [])) >= 2, "data on /joint_states")
        rude.ws.send("{not json")
        rude.ws.send(b"\xff\x00\x01garbage")
        rude.ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 99, "channelId": 123456}]}))
        rude.ws.socket.close()  # gone without a closing handshake, while data flows
        for _ in range(50):
            graph.step()
        assert proc.poll() is None
        polite = Client(url, "foxglove.sdk.v1")
        try:
            _spin_until(graph, [polite], lambda: "/joint_states" in polite.channels, "advertisement after the garbage")
            polite.subscribe(["/joint_states"])
            _spin_until(graph, [polite], lambda: len(polite.received.get("/joint_states", [])) >= 3,
                        "data after the garbage")
        finally:
            polite.close()
        published = set(graph.monitor.messages["/joint_states"])
    assert set(polite.received["/joint_states"]) <= published


def test_the_bridge_listens_on_localhost_only_by_default() -> None:
    from crs_pbvs.live.bridge_node import PARAMETERS

    assert {p.name: p.default for p in PARAMETERS}["host"] == "127.0.0.1"


# -- the recorded scene ---------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def scene_bag(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, int]]:
    bag = tmp_path_factory.mktemp("scene") / "scene_run"
    with InProcessGraph(load_scenario(None), bag_dir=bag, image_rate=5.0) as graph:
        result = graph.run(duration=1.0)
    return bag, result.message_counts


def test_a_bag_with_the_scene_is_read_whole_by_rosbags_and_mcap_ros2(scene_bag) -> None:  # type: ignore[no-untyped-def]
    bag, counts = scene_bag
    assert counts["/scene/markers"] >= 5 and counts["/camera/image/compressed"] >= 3
    store = get_typestore(Stores.ROS2_JAZZY)
    mcap_file = bag / f"{bag.name}_0.mcap"
    for source in (bag, mcap_file):
        with AnyReader([source], default_typestore=store) as reader:
            by_topic = {c.topic: c.msgcount for c in reader.connections}
            n = 0
            for conn, _, raw in reader.messages():
                reader.deserialize(raw, conn.msgtype)
                n += 1
        assert n == sum(by_topic.values()) > 0
        for topic in (*GRAPH_MESSAGE_TYPES, *IMAGE_MESSAGE_TYPES):
            assert by_topic.get(topic, 0) == counts[topic], topic
        assert counts["/joint_states"] / 5 <= by_topic["/tf"] <= counts["/camera/features"]  # <= 1 per frame
    with mcap_file.open("rb") as fh:
        decoded = {}
        for _, channel, _, msg in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            decoded[channel.topic] = decoded.get(channel.topic, 0) + 1
            last_image = msg if channel.topic == "/camera/image/compressed" else None
    assert decoded["/tf"] == by_topic["/tf"] and decoded["/scene/markers"] == counts["/scene/markers"]
    del last_image


def test_recorded_tf_and_markers_match_the_recorded_joint_states(scene_bag) -> None:  # type: ignore[no-untyped-def]
    bag, _ = scene_bag
    store = get_typestore(Stores.ROS2_JAZZY)
    joints: dict[int, np.ndarray] = {}
    tfs, markers, images = [], [], []
    with AnyReader([bag], default_typestore=store) as reader:
        for conn, _, raw in reader.messages():
            if conn.topic == "/joint_states":
                msg = reader.deserialize(raw, conn.msgtype)
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                joints[stamp] = np.array([msg.position[list(msg.name).index(n)] for n in JOINT_NAMES])
            elif conn.topic == "/tf":
                tfs.append(decode_tf(bytes(raw)))
            elif conn.topic == "/scene/markers":
                markers.append(reader.deserialize(raw, conn.msgtype))
            elif conn.topic == "/camera/image/compressed":
                images.append(reader.deserialize(raw, conn.msgtype))
    assert 0 < len(tfs) <= len(joints)
    stamps = [frames[0].stamp_ns for frames in tfs]
    assert min(np.diff(stamps)) >= 1e9 / load_scenario(None).camera_rate  # at most one per camera period
    for frames in tfs:
        stamp = frames[0].stamp_ns
        assert [(f.parent, f.child) for f in frames] == [
            ("base_link", "tool0"), ("tool0", "camera_optical_frame"), ("base_link", "object")]
        np.testing.assert_allclose(frames[0].T_parent_child, forward_kinematics(joints[stamp]), atol=1e-12)
    for msg in markers:
        stamp = msg.markers[0].header.stamp.sec * 10**9 + msg.markers[0].header.stamp.nanosec
        arm = primitives_from_markers(msg)["arm"].points
        np.testing.assert_allclose(arm, link_frames(joints[stamp])[:, :3, 3], atol=1e-12)
    import cv2

    for image in images:
        assert image.format == "jpeg" and image.header.frame_id == "camera_optical_frame"
        decoded_image = cv2.imdecode(np.frombuffer(bytes(image.data), np.uint8), cv2.IMREAD_COLOR)
        assert decoded_image.shape == (512, 640, 3)
