"""The graph's monitor node: takes every data topic raw, feeds a :class:`RunAccumulator`, taps a recorder."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from rclpy.serialization import deserialize_message

import crs_common.ros.conversions as rc
from crs_common.ros import interfaces as itf
from crs_common.ros.node import GraphNode

from .outcome import RunAccumulator


class GraphMonitor(GraphNode):
    """Subscribes (raw) to every data topic: feeds a :class:`RunAccumulator` and optionally keeps the bytes."""

    def __init__(self, accumulator: RunAccumulator, *, keep_messages: bool = False, **kwargs: Any) -> None:
        super().__init__("graph_monitor", (), **kwargs)
        self.accumulator = accumulator
        self.keep_messages = keep_messages
        self.messages: dict[str, list[bytes]] = {topic: [] for topic in itf.GRAPH_TOPICS}
        self.latest: dict[str, Any] = {}
        #: ``tap(topic, data)`` gets every raw message the monitor receives (the bag recorder's ``record``).
        self.tap: Callable[[str, bytes], object] | None = None
        for topic in itf.GRAPH_TOPICS.values():
            self.topic_subscription(topic, self._callback(topic.name, topic.msg_type()), raw=True)

    def _callback(self, topic: str, msg_type: Any) -> Callable[[bytes], None]:
        def on_message(data: bytes) -> None:
            if self.tap is not None:
                self.tap(topic, data)
            if self.keep_messages:
                self.messages[topic].append(bytes(data))
            msg = deserialize_message(data, msg_type)
            self.latest[topic] = msg
            self._feed(topic, msg)

        return on_message

    def _feed(self, topic: str, msg: Any) -> None:
        acc = self.accumulator
        if topic == itf.TRUE_OBJECT_POSE.name:
            acc.add_truth(rc.stamp_to_ns(msg.header.stamp), rc.pose_stamped_to_T(msg))
        elif topic == itf.OBJECT_POSE.name:
            acc.add_estimate(rc.stamp_to_ns(msg.header.stamp), rc.pose_stamped_to_T(msg))
        elif topic == itf.DIAGNOSTICS.name:
            for status in msg.status:
                if status.name == "pbvs_controller":
                    values = rc.diagnostic_values(status)
                    acc.add_status(rc.stamp_to_ns(msg.header.stamp), values.get("status", status.message), values)
                elif status.name == "pose_estimator" and status.level == rc.ERROR:
                    acc.estimate_failures += 1
