"""foxglove_bridge node: serves the ROS graph's topics live to Foxglove (a thin adapter over ``bridge``).

Every topic whose name matches ``topics`` (a regular expression) and whose type is installed is
subscribed raw (the CDR bytes as published) and served as-is on a ``cdr``/``ros2msg`` channel; topics
are discovered by polling the graph every ``discovery_period`` s of wall-clock time. Each
``/joint_states`` message also yields ``/tf`` as ``foxglove.FrameTransforms`` (``base_link -> tool0 ->
camera_optical_frame``, ``base_link -> object`` from ``hand_eye`` and ``object_pose``) when a client
watches it. The server binds ``host`` (default 127.0.0.1: this machine only) on ``port`` (0: any free
port); the URL to open is logged and printed as ``foxglove bridge: ws://HOST:PORT``.

``foxglove_bridge_node --ros-args -p port:=8765 -p topics:='^/(joint_states|scene/.*)$'``
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from crs_common.ros import interfaces as itf
from crs_common.ros.node import GraphNode, NodeConfig, ParameterValues, ParamSpec, run_node
from crs_common.validation import CrsValueError, FloatArray
from crs_pbvs.bag.errors import MessageTypeError
from crs_pbvs.bag.reader import message_class
from crs_pbvs.scene.tf import JointStateTf, scene_transforms
from crs_vision_sim.object_model import DEFAULT_OBJECT_POSE

from .bridge import DEFAULT_HOST, DEFAULT_PORT, FoxgloveBridge

PARAMETERS = (
    ParamSpec("host", DEFAULT_HOST, "address to listen on (127.0.0.1: this machine only; 0.0.0.0: every interface)",
              read_only=True),
    ParamSpec("port", DEFAULT_PORT, "WebSocket port (0: any free port), integer", 0, 65535, read_only=True),
    ParamSpec("topics", ".*", "serve the topics whose name matches this regular expression", read_only=True),
    ParamSpec("hand_eye", [0.0] * 6, "/tf: T_tool0_camera as [x y z (m), phi alpha psi (rad, ZYX Euler)]"),
    ParamSpec("object_pose", [float(v) for v in DEFAULT_OBJECT_POSE],
              "/tf: T_base_object as [x y z (m), phi alpha psi (rad, ZYX Euler)]"),
    ParamSpec("discovery_period", 0.5, "period of the graph poll for new topics, wall-clock s", 0.01, 60.0,
              read_only=True),
)


@dataclass(frozen=True)
class BridgeConfig(NodeConfig):
    host: str
    port: int
    topics: re.Pattern[str]
    T_tool0_camera: FloatArray
    T_base_object: FloatArray
    discovery_period: float

    @classmethod
    def read(cls, p: ParameterValues) -> BridgeConfig:
        try:
            pattern = re.compile(p["topics"])
        except re.error as exc:
            raise p.error(f"topics: expected a regular expression, got {p['topics']!r} ({exc})") from None
        if not isinstance(p["host"], str) or not p["host"]:
            raise p.error(f"host: expected an address such as 127.0.0.1, got {p['host']!r}")
        return cls(p["host"], int(p["port"]), pattern, p.pose("hand_eye"), p.pose("object_pose"),
                   float(p["discovery_period"]))


class FoxgloveBridgeNode(GraphNode):
    """The bridge node; see the module docstring. :attr:`bridge` is the server."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("foxglove_bridge", PARAMETERS, **kwargs)
        self.config: BridgeConfig = self.watch_parameters(BridgeConfig.from_parameters, self._apply)
        self.bridge = FoxgloveBridge(self.config.host, self.config.port)
        self._tf = JointStateTf(self.config.T_tool0_camera, self.config.T_base_object)
        self._served: dict[str, Any] = {}
        self.skipped: dict[str, str] = {}  # matching topics that cannot be served, with the reason
        self._discover()
        self.create_timer(self.config.discovery_period, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"foxglove bridge: {self.bridge.url}")
        print(f"foxglove bridge: {self.bridge.url}", flush=True)

    def _apply(self, config: BridgeConfig) -> None:
        self.config = config
        self._tf = JointStateTf(config.T_tool0_camera, config.T_base_object)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._served or topic in self.skipped or not self.config.topics.search(topic):
                continue
            if len(types) != 1:
                self._skip(topic, f"expected one type, got {types}")
                continue
            cls = message_class(types[0])
            if cls is None:
                self._skip(topic, f"type {types[0]} is not installed")
                continue
            try:
                self.bridge.add_topic(topic, types[0])
            except MessageTypeError as exc:
                self._skip(topic, str(exc))
                continue
            offered = self.get_publishers_info_by_topic(topic)
            latched = bool(offered) and all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                                            for i in offered)
            best_effort = any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in offered)
            qos = QoSProfile(
                depth=10,
                durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
                reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
            )
            self._served[topic] = self.create_subscription(cls, topic, self._callback(topic), qos, raw=True)

    def _skip(self, topic: str, reason: str) -> None:
        self.skipped[topic] = reason
        self.get_logger().warning(f"not served: {topic}: {reason}")

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        bridge = self.bridge
        clock = self.get_clock()

        def on_message(data: bytes) -> None:
            log_ns = clock.now().nanoseconds
            bridge.publish(topic, data, log_ns)
            if topic == itf.JOINT_STATES.name and bridge.watching_transforms:
                self.publish_transforms(data, log_ns)

        return on_message

    def publish_transforms(self, joint_state_cdr: bytes, log_ns: int) -> None:
        try:
            stamp_ns, q = self._tf.joint_positions(joint_state_cdr)
        except CrsValueError as exc:
            self.get_logger().error(f"no /tf for a /joint_states message: {exc}", throttle_duration_sec=1.0)
            return
        cfg = self.config
        self.bridge.publish_transforms(scene_transforms(stamp_ns, q, cfg.T_tool0_camera, cfg.T_base_object), log_ns)

    def destroy_node(self) -> None:
        try:
            self.bridge.close()
        finally:
            super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Console script ``foxglove_bridge_node`` (``--ros-args -p name:=value``)."""
    return run_node(FoxgloveBridgeNode, sys.argv if args is None else args)
