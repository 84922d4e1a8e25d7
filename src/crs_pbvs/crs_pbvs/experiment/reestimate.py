"""Re-run pose estimators over the recorded images of a bag, so estimators are compared on the same images.

The estimates are made by the pose_estimator node itself, not by a copy of its logic: for every requested
estimator one ``PoseEstimatorNode`` (``estimator`` parameter set, ``use_sim_time``) runs in a private
Context, with its topics remapped under a private prefix, so that no live graph in the same domain can
reach it. The bag's ``/camera/camera_info`` and ``/camera/features`` messages are published to them raw,
one by one in log-time order, each node's clock set to the message's log time (as the in-process graph
sets it); after each message the run waits until every node has handled it and every message the nodes
published has been captured (the nodes count both: ``GraphNode``). So a re-run with the estimator of the
recording reproduces the recorded ``/object_pose`` and ``/object_pose_with_covariance`` exactly. The nodes
publish ``/diagnostics`` on every frame (``diagnostics_period`` 1 ms, shorter than any frame interval; a live
node publishes an unchanged status once a second), so the summary's mean reprojection error is over every frame.

The output bag holds the input's messages (``copy_input``) and, per estimator ``name``, the node's output
topics as ``<namespace>/<name>/object_pose``, ``.../object_pose_with_covariance`` and ``.../diagnostics``,
logged at the log time of their image. With ``namespace=""`` and one estimator, the estimates replace
``/object_pose`` and ``/object_pose_with_covariance`` of the input instead. The summary compares every
estimator with ``/ground_truth/object_pose`` of the same images (translation and rotation RMS).
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import crs_common.ros.conversions as rc
from crs_common.metrics import pose_error
from crs_common.ros import interfaces as itf
from crs_common.validation import FloatArray
from crs_pbvs.bag.errors import BagError
from crs_pbvs.bag.reader import BagMessage, message_class, open_bag
from crs_pbvs.bag.writer import BagWriter

FEATURES = itf.FEATURES.name
CAMERA_INFO = itf.CAMERA_INFO.name
TRUTH = itf.TRUE_OBJECT_POSE.name
#: The estimator node's outputs: key -> (topic name, type name).
OUTPUTS = {
    key: (topic.name, topic.type_name)
    for key, topic in (("pose", itf.OBJECT_POSE), ("cov", itf.OBJECT_POSE_COVARIANCE), ("diag", itf.DIAGNOSTICS))
}
#: Default namespace of the estimates (``/reestimate/<estimator>/...``).
DEFAULT_NAMESPACE = "/reestimate"
_RUNS = itertools.count()


#: s: the estimator nodes' diagnostics period here, below any frame interval: a status per frame
PER_FRAME_DIAGNOSTICS_S = 1e-3


class ReestimateError(BagError):
    """Re-estimation cannot run: unknown estimator, bad namespace, a bag without features, a stalled node."""


@dataclass(frozen=True)
class EstimatorAccuracy:
    """Per estimator: estimates, failures (ERROR diagnostics), flagged estimates (WARN), and errors against
    the recorded truth: ``rms_translation_m`` / ``rms_rotation_rad`` are the RMS over frames of
    :func:`crs_common.metrics.pose_error` (NaN without ``/ground_truth/object_pose``)."""

    name: str
    topics: dict[str, str]
    estimates: int = 0
    failures: int = 0
    flagged: int = 0
    rms_translation_m: float = math.nan
    rms_rotation_rad: float = math.nan
    mean_reprojection_px: float = math.nan


@dataclass
class _EstimatorTally:
    """What one estimator node published during a re-run, collected message by message."""

    name: str
    topics: dict[str, str]
    estimates: list[tuple[int, FloatArray]] = field(default_factory=list)  # (image stamp ns, T_camera_object)
    reprojection_px: list[float] = field(default_factory=list)
    failures: int = 0
    flagged: int = 0

    def add(self, key: str, msg: Any) -> None:
        """Count one output message of the node (``key`` of :data:`OUTPUTS`)."""
        if key == "pose":
            self.estimates.append((rc.stamp_to_ns(msg.header.stamp), rc.pose_stamped_to_T(msg)))
        elif key == "diag":
            for status in msg.status:
                if status.level == rc.ERROR:
                    self.failures += 1
                elif status.level == rc.WARN:
                    self.flagged += 1
                value = rc.diagnostic_values(status).get("reprojection_rms_px")
                if value not in (None, "None", "nan"):
                    self.reprojection_px.append(float(value))

    def accuracy(self, truth: dict[int, FloatArray]) -> EstimatorAccuracy:
        """The summary against ``truth`` (image stamp ns -> true ``T_camera_object``)."""
        errors = np.asarray([pose_error(T, truth[stamp]) for stamp, T in self.estimates if stamp in truth])
        return EstimatorAccuracy(
            self.name,
            self.topics,
            estimates=len(self.estimates),
            failures=self.failures,
            flagged=self.flagged,
            rms_translation_m=float(np.sqrt(np.mean(errors[:, 0] ** 2))) if len(errors) else math.nan,
            rms_rotation_rad=float(np.sqrt(np.mean(errors[:, 1] ** 2))) if len(errors) else math.nan,
            mean_reprojection_px=float(np.mean(self.reprojection_px)) if self.reprojection_px else math.nan,
        )


@dataclass(frozen=True)
class EstimatorErrors:
    """Per-frame errors of one estimator against the truth: time (s from the first true pose), translation
    (m) and rotation (rad) of :func:`crs_common.metrics.pose_error`."""

    t: FloatArray
    translation: FloatArray
    rotation: FloatArray


@dataclass(frozen=True)
class ReestimateSummary:
    """What ``reestimate_bag`` did: output bag, frames seen, one :class:`EstimatorAccuracy` per estimator."""

    bag_in: Path
    bag_out: Path
    frames: int
    estimators: dict[str, EstimatorAccuracy]

    def table(self) -> str:
        """A plain-text comparison table, one row per estimator."""
        head = (
            f"{'estimator':<14}{'estimates':>10}{'failures':>10}{'flagged':>9}{'rms t (mm)':>12}{'rms rot (mrad)':>16}"
        )
        rows = [head]
        for s in self.estimators.values():
            rows.append(
                f"{s.name:<14}{s.estimates:>10}{s.failures:>10}{s.flagged:>9}"
                f"{s.rms_translation_m * 1e3:>12.3f}{s.rms_rotation_rad * 1e3:>16.3f}"
            )
        return "\n".join(rows)


def output_topics(namespace: str, name: str, single: bool) -> dict[str, str]:
    """Output topic of each of the node's outputs (``pose``, ``cov``, ``diag``) for estimator ``name``."""
    if namespace == "" and single:
        return {
            "pose": OUTPUTS["pose"][0],
            "cov": OUTPUTS["cov"][0],
            "diag": f"{DEFAULT_NAMESPACE}/{name}{OUTPUTS['diag'][0]}",
        }
    base = f"{namespace.rstrip('/')}/{name}"
    return {key: base + original for key, (original, _) in OUTPUTS.items()}


class _EstimatorRig:
    """The estimator nodes, the feeder and the capture on a private Context (the only rclpy part here)."""

    def __init__(self, names: Sequence[str], topic_map: dict[str, dict[str, str]], timeout_s: float) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.experimental import EventsExecutor
        from rclpy.node import Node
        from rclpy.parameter import Parameter

        from crs_common.ros import interfaces as itf
        from crs_common.ros.node import qos_profile
        from crs_pose_estimation.pose_estimator_node import PoseEstimatorNode

        self.timeout_s = timeout_s
        self.context = Context()
        rclpy.init(args=[], context=self.context)
        prefix = f"/_reestimate_{os.getpid()}_{next(_RUNS)}"
        self.inputs = {FEATURES: prefix + FEATURES, CAMERA_INFO: prefix + CAMERA_INFO}
        self.nodes: dict[str, Any] = {}
        self.captured: list[tuple[str, str, bytes]] = []  # (estimator, output key, CDR bytes)
        self.capture_counts: Counter[str] = Counter()
        self._private: dict[tuple[str, str], str] = {}  # (estimator, key) -> remapped name in the rig
        try:
            for name in names:
                remaps = [f"__node:=pose_estimator_{name}"]
                remaps += [f"{original}:={self.inputs[original]}" for original in (FEATURES, CAMERA_INFO)]
                for key, (original, _) in OUTPUTS.items():
                    self._private[(name, key)] = f"{prefix}/{name}{original}"
                    remaps.append(f"{original}:={self._private[(name, key)]}")
                args = ["--ros-args", *itertools.chain.from_iterable(("-r", r) for r in remaps)]
                self.nodes[name] = PoseEstimatorNode(
                    context=self.context,
                    cli_args=args,
                    parameter_overrides=[
                        Parameter("estimator", value=name),
                        Parameter("use_sim_time", value=True),
                        Parameter("diagnostics_period", value=PER_FRAME_DIAGNOSTICS_S),
                    ],
                )
            self.feeder = Node("reestimate_feeder", context=self.context)
            self.publishers = {
                FEATURES: self.feeder.create_publisher(
                    message_class("geometry_msgs/msg/PolygonStamped"), self.inputs[FEATURES], 10
                ),
                CAMERA_INFO: self.feeder.create_publisher(
                    message_class("sensor_msgs/msg/CameraInfo"), self.inputs[CAMERA_INFO], qos_profile(itf.CAMERA_INFO)
                ),
            }  # fmt: skip
            self.capture = Node("reestimate_capture", context=self.context)
            self.capture_subs = []
            for (name, key), private in self._private.items():
                cls = message_class(OUTPUTS[key][1])
                self.capture_subs.append(
                    self.capture.create_subscription(cls, private, self._capture(name, key, private), 1000, raw=True)
                )
            self.executor = EventsExecutor(context=self.context)
            for node in (*self.nodes.values(), self.feeder, self.capture):
                self.executor.add_node(node)
            self._wait(self._matched, "the estimator nodes did not connect")
        except BaseException:
            self.close()
            raise

    def _capture(self, name: str, key: str, private: str) -> Callable[[bytes], None]:
        def on_message(data: bytes) -> None:
            self.captured.append((name, key, bytes(data)))
            self.capture_counts[private] += 1

        return on_message

    def _matched(self) -> bool:
        n = len(self.nodes)
        return all(p.get_subscription_count() >= n for p in self.publishers.values()) and all(
            s.get_publisher_count() >= 1 for s in self.capture_subs
        )

    def _wait(self, condition: Callable[[], bool], what: str) -> None:
        deadline = time.monotonic() + self.timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise ReestimateError(f"{what} within {self.timeout_s} s")
            self.executor.spin_once(timeout_sec=0.01)

    def feed(self, topic: str, data: bytes, log_time_ns: int, sent: int) -> list[tuple[str, str, bytes]]:
        """Publish one recorded input at simulated time ``log_time_ns``; returns what the nodes published."""
        from rclpy.time import Time

        for node in self.nodes.values():
            clock = node.get_clock()
            clock.set_ros_time_override(Time(nanoseconds=log_time_ns, clock_type=clock.clock_type))
        self.publishers[topic].publish(data)
        private_in = self.inputs[topic]

        def done() -> bool:
            if any(node.received[private_in] < sent for node in self.nodes.values()):
                return False
            return all(
                self.capture_counts[private] == self.nodes[name].published[private]
                for (name, _), private in self._private.items()
            )

        self._wait(done, f"the estimator nodes did not handle {topic} at {log_time_ns} ns")
        out, self.captured = self.captured, []
        return out

    def close(self) -> None:
        from crs_common.ros.node import tear_down

        nodes = [*self.nodes.values(), getattr(self, "feeder", None), getattr(self, "capture", None)]
        tear_down(self.context, getattr(self, "executor", None), nodes)


def reestimate_bag(
    bag_in: str | os.PathLike[str],
    bag_out: str | os.PathLike[str],
    estimators: Sequence[str] = ("posit", "ekf"),
    namespace: str = DEFAULT_NAMESPACE,
    *,
    copy_input: bool = True,
    compression: str = "none",
    timeout_s: float = 10.0,
) -> ReestimateSummary:
    """Run ``estimators`` over the recorded features of ``bag_in`` and write ``bag_out``; see the module doc."""
    from rclpy.serialization import deserialize_message

    from crs_pose_estimation import ESTIMATOR_NAMES

    names = list(dict.fromkeys(estimators))
    unknown = [n for n in names if n not in ESTIMATOR_NAMES]
    if not names or unknown:
        raise ReestimateError(
            f"estimators: expected names from {', '.join(ESTIMATOR_NAMES)}, got {list(estimators)}"
            + (f" (unknown: {unknown})" if names else "")
        )
    if namespace == "" and len(names) != 1:
        raise ReestimateError(f"namespace '': expected exactly one estimator (it replaces /object_pose), got {names}")
    if namespace and not namespace.startswith("/"):
        raise ReestimateError(f"namespace: expected an absolute name '/...' or '', got {namespace!r}")
    single = namespace == "" and len(names) == 1
    topic_map = {n: output_topics(namespace, n, single) for n in names}
    tallies = {n: _EstimatorTally(n, topic_map[n]) for n in names}
    truth: dict[int, FloatArray] = {}
    frames = 0
    sent: Counter[str] = Counter()
    with open_bag(bag_in) as reader:
        if FEATURES not in reader.topics:
            raise ReestimateError(
                f"{reader.path}: no {FEATURES} topic to re-estimate from; it has {sorted(reader.topics)}"
            )
        replaced = {OUTPUTS["pose"][0], OUTPUTS["cov"][0]} if single else set()
        copied = [t for t in reader.topics if copy_input and t not in replaced and message_class(reader.topics[t])]
        custom = dict(reader.custom_data or {})
        custom.update({"reestimated_from": str(reader.path), "estimators": ",".join(names)})
        rig = _EstimatorRig(names, topic_map, timeout_s)
        try:
            with BagWriter(bag_out, compression=compression, custom_data=custom) as writer:
                for t in copied:
                    writer.add_topic(t, reader.topics[t], reader.topic_metadata[t].offered_qos_profiles)
                for n in names:
                    for key in ("pose", "diag"):
                        writer.add_topic(topic_map[n][key], OUTPUTS[key][1])
                inputs = {FEATURES, CAMERA_INFO, TRUTH} & set(reader.topics)
                raw: BagMessage
                for raw in reader.messages(sorted(set(copied) | inputs)):
                    if raw.topic in copied:
                        writer.write(raw.topic, raw.data, raw.log_time_ns, raw.publish_time_ns)
                    if raw.topic == TRUTH:
                        msg = deserialize_message(raw.data, message_class(reader.topics[TRUTH]))
                        truth[rc.stamp_to_ns(msg.header.stamp)] = rc.pose_stamped_to_T(msg)
                        continue
                    if raw.topic not in (FEATURES, CAMERA_INFO):
                        continue
                    sent[raw.topic] += 1
                    frames += raw.topic == FEATURES
                    for name, key, data in rig.feed(raw.topic, raw.data, raw.log_time_ns, sent[raw.topic]):
                        topic = topic_map[name][key]
                        if key == "cov":
                            writer.add_topic(topic, OUTPUTS[key][1])
                        writer.write(topic, data, raw.log_time_ns, raw.log_time_ns)
                        tallies[name].add(key, deserialize_message(data, message_class(OUTPUTS[key][1])))
        finally:
            rig.close()
    accuracy = {n: tally.accuracy(truth) for n, tally in tallies.items()}
    return ReestimateSummary(Path(bag_in), Path(bag_out), frames, accuracy)


def estimator_errors(summary: ReestimateSummary) -> dict[str, EstimatorErrors]:
    """The per-frame errors of every re-run estimator against the truth of the same image, read back from
    ``summary.bag_out``; empty when the bag has no ``/ground_truth/object_pose``."""
    truth: dict[int, FloatArray] = {}
    estimates: dict[str, list[tuple[int, FloatArray]]] = {n: [] for n in summary.estimators}
    topics = {s.topics["pose"]: n for n, s in summary.estimators.items()}
    with open_bag(summary.bag_out) as reader:
        wanted = [t for t in (TRUTH, *topics) if t in reader.topics]
        for item in reader.read_messages(wanted):
            stamp = rc.stamp_to_ns(item.message.header.stamp)
            T_camera_object = rc.pose_stamped_to_T(item.message)
            if item.topic == TRUTH:
                truth[stamp] = T_camera_object
            else:
                estimates[topics[item.topic]].append((stamp, T_camera_object))
    if not truth:
        return {}
    t0 = min(truth)
    series = {}
    for name, items in estimates.items():
        rows = [((s - t0) * 1e-9, *pose_error(T, truth[s])) for s, T in items if s in truth]
        arr = np.array(rows).reshape(-1, 3)
        series[name] = EstimatorErrors(arr[:, 0], arr[:, 1], arr[:, 2])
    return series
