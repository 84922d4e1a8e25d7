"""The graph's monitor node: takes every data topic raw, feeds a :class:`RunAccumulator`, taps a recorder."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import Any

from rclpy.serialization import deserialize_message

import crs_common.ros.conversions as rc
from crs_common.ros import interfaces as itf
from crs_common.ros.cdr_peek import diagnostic_levels, pose_stamped
from crs_common.ros.node import GraphNode, qos_profile
from crs_common.se3 import T_from_position_quaternion, TransformError
from crs_common.validation import CrsValueError

from .outcome import RunAccumulator

#: Message class of every data topic of the graph (the monitor's default subscriptions).
GRAPH_MESSAGE_TYPES: dict[str, Any] = {name: t.msg_type() for name, t in itf.GRAPH_TOPICS.items()}
#: Opt-in topics: the rendered camera image (vision_sim's ``image_rate`` > 0).
IMAGE_MESSAGE_TYPES: dict[str, Any] = {itf.CAMERA_IMAGE.name: itf.CAMERA_IMAGE.msg_type()}


class LatestMessages(Mapping[str, Any]):
    """The newest message per topic, kept as raw bytes and deserialised on first access (most never are)."""

    def __init__(self, types: dict[str, Any]) -> None:
        self._types = types
        #: topic -> the newest bytes (the monitor writes this dict itself, once per message)
        self._raw: dict[str, bytes] = {}
        self._msgs: dict[str, tuple[bytes, Any]] = {}  # topic -> (the bytes, their message), valid while newest

    def put(self, topic: str, data: bytes, msg: Any = None) -> None:
        self._raw[topic] = data
        if msg is not None:
            self._msgs[topic] = (data, msg)

    def __getitem__(self, topic: str) -> Any:
        data = self._raw[topic]
        cached = self._msgs.get(topic)
        if cached is not None and cached[0] is data:
            return cached[1]
        msg = deserialize_message(data, self._types[topic])
        self._msgs[topic] = (data, msg)
        return msg

    def __iter__(self) -> Iterator[str]:
        return iter(self._raw)

    def __len__(self) -> int:
        return len(self._raw)


_ERROR = rc.ERROR[0]


def _stamped_T(data: bytes) -> tuple[int, Any]:
    """(stamp ns, ``T_a_b``) of a raw ``PoseStamped`` (as ``rc.pose_stamped_to_T`` of the deserialised one)."""
    stamp_ns, position, quaternion = pose_stamped(data)
    try:
        return stamp_ns, T_from_position_quaternion(position, quaternion)
    except (TransformError, CrsValueError) as exc:
        raise rc.ConversionError(f"pose message: {exc}") from exc


class GraphMonitor(GraphNode):
    """Subscribes (raw) to every data topic: feeds a :class:`RunAccumulator` and optionally keeps the bytes."""

    def __init__(
        self,
        accumulator: RunAccumulator,
        *,
        keep_messages: bool = False,
        topics: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__("graph_monitor", (), **kwargs)
        self.accumulator = accumulator
        self.keep_messages = keep_messages
        self.topics: dict[str, Any] = dict(GRAPH_MESSAGE_TYPES if topics is None else topics)
        self.messages: dict[str, list[bytes]] = {topic: [] for topic in self.topics}
        self.latest = LatestMessages(self.topics)
        #: ``tap(topic, data)`` gets every raw message the monitor receives (after the recorder of
        #: :meth:`set_recorder`, if any).
        self.tap: Callable[[str, bytes], object] | None = None
        self._recorder_cells: dict[str, list[Callable[[bytes], object] | None]] = {}
        for topic, msg_type in self.topics.items():
            entry = itf.TOPICS.get(topic)
            qos = qos_profile(entry) if entry is not None else 10
            self.counted_subscription(msg_type, topic, self._callback(topic, msg_type), qos, raw=True)

    def set_recorder(self, recorder: Any) -> None:
        """Hand every message of a topic that ``recorder`` (a ``BagRecorderNode`` built with ``subscribe=False``)
        records to its write callback for that topic, before :attr:`tap`: what ``tap = recorder.record`` does,
        with the topic's callback looked up once instead of per message."""
        for topic, cell in self._recorder_cells.items():
            cell[0] = recorder.tap_callback(topic)

    def _callback(self, topic: str, msg_type: Any) -> Callable[[bytes], None]:
        """The topic's callback: recorder and tap, the kept and the newest bytes, the outcome (per topic: only the
        work this topic needs is in it)."""
        cell: list[Callable[[bytes], object] | None] = [None]
        self._recorder_cells[topic] = cell
        latest, messages = self.latest._raw, self.messages[topic]
        acc = self.accumulator
        feed: Callable[[bytes], object] | None = None
        if topic == itf.TRUE_OBJECT_POSE.name:
            def feed(data: bytes) -> None:
                acc.add_truth(*_stamped_T(data))
        elif topic == itf.OBJECT_POSE.name:
            def feed(data: bytes) -> None:
                acc.add_estimate(*_stamped_T(data))
        elif topic == itf.DIAGNOSTICS.name:
            def feed(data: bytes) -> None:
                self._feed_diagnostics(topic, data, msg_type)

        def on_message(data: bytes) -> None:
            record = cell[0]
            if record is not None:
                record(data)
            tap = self.tap
            if tap is not None:
                tap(topic, data)
            if self.keep_messages:
                messages.append(bytes(data))
            latest[topic] = data
            if feed is not None:
                feed(data)

        return on_message

    def _feed_diagnostics(self, topic: str, data: bytes, msg_type: Any) -> None:
        """Feed the accumulator from a raw diagnostic array (the poses are read in place, ``cdr_peek``, by the topics'
        callbacks): deserialised only when it has a status the outcome uses (the controller's, an estimator error)."""
        acc = self.accumulator
        _, levels = diagnostic_levels(data)
        if not any(name == "pbvs_controller" or (name == "pose_estimator" and level == _ERROR)
                   for name, level in levels):
            return
        msg = deserialize_message(data, msg_type)
        self.latest.put(topic, data, msg)
        for status in msg.status:
            if status.name == "pbvs_controller":
                values = rc.diagnostic_values(status)
                acc.add_status(rc.stamp_to_ns(msg.header.stamp), values.get("status", status.message), values)
            elif status.name == "pose_estimator" and status.level == rc.ERROR:
                acc.estimate_failures += 1
