"""The live view's server: ROS topics as-is, plus the scene's frames, to Foxglove clients (no rclpy).

A foxglove-sdk WebSocket server on 127.0.0.1 (any free port) with a context of its own, behind the
:class:`~crs_pbvs.live.relay.SubprotocolRelay` on the public ``host:port`` (so ``foxglove.sdk.v1`` and
``foxglove.websocket.v1`` clients both connect). Each ROS topic is one channel with message encoding
``cdr`` and a ``ros2msg`` schema holding the same definition text the bags store
(``bag.msgdefs.message_definition``), so the client decodes the bytes as published. ``/tf`` is a
``foxglove.FrameTransforms`` channel (the SDK's protobuf schema) fed by :meth:`publish_transforms`.

Cost when nobody watches: :meth:`publish` logs only to channels that have a subscribed client
(``Channel.has_sinks``), so an unwatched bridge is one dictionary look-up and one flag test per message.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from foxglove.channels import FrameTransformsChannel
from foxglove.messages import FrameTransform as FoxgloveTransform
from foxglove.messages import FrameTransforms, Quaternion, Timestamp, Vector3

import foxglove
from crs_common.ros import interfaces as itf
from crs_common.se3 import quaternion_xyzw
from crs_pbvs.bag.msgdefs import message_definition, normalise_type_name
from crs_pbvs.scene.tf import TF_TOPIC, FrameTransform

from .relay import SubprotocolRelay

DEFAULT_PORT = 8765
DEFAULT_HOST = "127.0.0.1"


class FoxgloveBridge:
    """The server; ``url`` is what to open in Foxglove. Close it (or use it as a context manager)."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, name: str = "crs_pbvs") -> None:
        self.context = foxglove.Context()
        self._server = foxglove.start_server(name=name, host="127.0.0.1", port=0, context=self.context)
        try:
            self.relay = SubprotocolRelay(host, port, self._server.port)
        except BaseException:
            self._server.stop()
            raise
        self.host = host
        self.channels: dict[str, Any] = {}
        self.types: dict[str, str] = {}
        self._tf = FrameTransformsChannel(TF_TOPIC, context=self.context)
        self._closed = False

    @property
    def port(self) -> int:
        return self.relay.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def add_topic(self, topic: str, type_name: str) -> None:
        """Advertise ``topic`` (``pkg/msg/Type``, CDR); idempotent for the same type."""
        long_name = normalise_type_name(type_name)
        if topic in self.channels:
            return
        definition = message_definition(long_name)
        schema = foxglove.Schema(name=long_name, encoding="ros2msg", data=definition.text.encode())
        self.channels[topic] = foxglove.Channel(topic, schema=schema, message_encoding="cdr", context=self.context)
        self.types[topic] = long_name

    def publish(self, topic: str, cdr: bytes | memoryview, log_time_ns: int) -> bool:
        """Send one CDR message of an added topic to the clients subscribed to it; False if none is."""
        channel = self.channels.get(topic)
        if channel is None or not channel.has_sinks():
            return False
        channel.log(bytes(cdr), log_time=int(log_time_ns))
        return True

    @property
    def watching_transforms(self) -> bool:
        return bool(self._tf.has_sinks())

    def publish_transforms(self, transforms: Iterable[FrameTransform], log_time_ns: int) -> bool:
        """Send the frames as one ``foxglove.FrameTransforms`` message on /tf; False if nobody subscribed."""
        if not self._tf.has_sinks():
            return False
        items = []
        for tf in transforms:
            t = tf.T_parent_child[:3, 3]
            x, y, z, w = (float(v) for v in quaternion_xyzw(tf.T_parent_child))
            sec, nsec = divmod(int(tf.stamp_ns), 1_000_000_000)
            items.append(FoxgloveTransform(
                timestamp=Timestamp(sec=sec, nsec=nsec), parent_frame_id=tf.parent, child_frame_id=tf.child,
                translation=Vector3(x=float(t[0]), y=float(t[1]), z=float(t[2])),
                rotation=Quaternion(x=x, y=y, z=z, w=w),
            ))
        self._tf.log(FrameTransforms(transforms=items), log_time=int(log_time_ns))
        return True

    def close(self) -> None:
        """Stop the relay and the SDK server (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.relay.close()
        self._server.stop()

    def __enter__(self) -> FoxgloveBridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class BridgeTap:
    """Feeds a :class:`FoxgloveBridge` from a process that already holds every message raw (the in-process
    graph's monitor, ``InProcessGraph.add_tap``): ``tap(topic, data)`` serves the bytes with the log time
    ``clock_ns()`` and turns each ``/joint_states`` into /tf frames when a client watches them."""

    def __init__(
        self,
        bridge: FoxgloveBridge,
        topics: dict[str, str],
        T_tool0_camera: Any,
        T_base_object: Any,
        clock_ns: Any,
    ) -> None:
        from crs_pbvs.scene.tf import JointStateTf

        self.bridge = bridge
        for topic, type_name in topics.items():
            bridge.add_topic(topic, type_name)
        self._tf = JointStateTf(T_tool0_camera, T_base_object)
        self._clock_ns = clock_ns

    def __call__(self, topic: str, data: bytes) -> None:
        log_ns = int(self._clock_ns())
        self.bridge.publish(topic, data, log_ns)
        if topic == itf.JOINT_STATES.name and self.bridge.watching_transforms:
            from crs_pbvs.scene.tf import scene_transforms

            stamp_ns, q = self._tf.joint_positions(data)
            self.bridge.publish_transforms(
                scene_transforms(stamp_ns, q, self._tf.T_tool0_camera, self._tf.T_base_object), log_ns
            )
