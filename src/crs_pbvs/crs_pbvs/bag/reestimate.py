"""Re-run pose estimators over the recorded images of a bag, so estimators are compared on the same images.

For every ``/camera/features`` message of the input bag (in log-time order, with the latest
``/camera/camera_info`` before it) each requested estimator does exactly what the pose_estimator node
does on that message: a camera from the intrinsics (``PinholeCamera.from_camera_info``), an estimator
made by ``crs_pose_estimation.make_estimator`` (made anew when the intrinsics change; an EKF made then
is reset from the last estimate), ``estimate(image_points, stamp_s)``, and the same output messages:
``PoseStamped`` (``T_camera_object``, frame ``camera_optical_frame``), ``PoseWithCovarianceStamped``
where the estimator has a covariance, and a ``DiagnosticArray`` (an ERROR status with the reason where
the frame cannot be solved). Run with the estimator of the recording, the estimates equal the recorded
``/object_pose`` exactly.

The output bag holds the input's messages (``copy_input``) and, per estimator ``name``, the topics
``<namespace>/<name>/object_pose``, ``.../object_pose_with_covariance`` and ``.../diagnostics``, logged at
the log time of their image. With ``namespace=""`` and one estimator, the estimates replace
``/object_pose`` and ``/object_pose_with_covariance`` of the input instead. Messages are deserialised
with ``rclpy.serialization`` (no node, no context) and written with ``cdr.serialize``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from crs_pbvs.bag.cdr import serialize
from crs_pbvs.bag.errors import BagError
from crs_pbvs.bag.reader import open_bag
from crs_pbvs.bag.writer import BagWriter
from crs_robot_sim import ros_conversions as rc
from crs_robot_sim.transforms import thetau
from crs_robot_sim.validation import FloatArray

FEATURES = "/camera/features"
CAMERA_INFO = "/camera/camera_info"
TRUTH = "/ground_truth/object_pose"
CAMERA_FRAME = "camera_optical_frame"
POSE_TYPE = "geometry_msgs/msg/PoseStamped"
COV_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
DIAG_TYPE = "diagnostic_msgs/msg/DiagnosticArray"


class ReestimateError(BagError):
    """Re-estimation cannot run: unknown estimator, bad namespace, or a bag without features."""


@dataclass
class EstimatorSummary:
    """Per estimator: estimates, failures, flagged estimates, and errors against the recorded truth.

    ``rms_translation_m`` / ``rms_rotation_rad``: RMS over frames of ``||t_est - t_true||`` and of the
    angle of ``R_true^T R_est`` (NaN when the bag has no ``/ground_truth/object_pose``).
    """

    name: str
    topics: dict[str, str]
    estimates: int = 0
    failures: int = 0
    flagged: int = 0
    rms_translation_m: float = math.nan
    rms_rotation_rad: float = math.nan
    mean_reprojection_px: float = math.nan
    _estimates: list[tuple[int, FloatArray]] = field(default_factory=list, repr=False)
    _reprojection: list[float] = field(default_factory=list, repr=False)


@dataclass(frozen=True)
class ReestimateSummary:
    """What ``reestimate_bag`` did: output bag, frames seen, one ``EstimatorSummary`` per estimator."""

    bag_in: Path
    bag_out: Path
    frames: int
    estimators: dict[str, EstimatorSummary]

    def table(self) -> str:
        """A plain-text comparison table, one row per estimator."""
        rows = [
            f"{'estimator':<14}{'estimates':>10}{'failures':>10}{'flagged':>9}{'rms t (mm)':>12}{'rms rot (mrad)':>16}"
        ]
        for s in self.estimators.values():
            rows.append(
                f"{s.name:<14}{s.estimates:>10}{s.failures:>10}{s.flagged:>9}"
                f"{s.rms_translation_m * 1e3:>12.3f}{s.rms_rotation_rad * 1e3:>16.3f}"
            )
        return "\n".join(rows)


class EstimatorReplay:
    """One estimator fed as the pose_estimator node feeds it (see the module docstring)."""

    def __init__(self, name: str) -> None:
        from crs_pose_estimation import ESTIMATOR_NAMES

        if name not in ESTIMATOR_NAMES:
            raise ReestimateError(f"estimator: expected one of {', '.join(ESTIMATOR_NAMES)}, got {name!r}")
        self.name = name
        self.camera: Any = None
        self.estimator: Any = None
        self.last: tuple[FloatArray, float] | None = None  # (T_camera_object, stamp s)
        self.frames = 0
        self.failures = 0

    def on_camera_info(self, msg: Any) -> str | None:
        """Take new intrinsics; returns the reason when they are invalid (then ignored, as the node does)."""
        from crs_vision_sim.camera import CameraError, PinholeCamera

        try:
            camera = PinholeCamera.from_camera_info(np.asarray(msg.k), int(msg.width), int(msg.height))
        except CameraError as exc:
            return str(exc)
        if camera != self.camera:
            self.camera = camera
            self.estimator = None
        return None

    def on_features(self, msg: Any) -> tuple[Any, str | None]:
        """``(PoseEstimate, None)`` or ``(None, reason)`` for one features message."""
        from crs_pose_estimation import EstimationError, make_estimator
        from crs_vision_sim.object_model import CUBE_POINTS

        stamp = rc.stamp_to_ns(msg.header.stamp)
        self.frames += 1
        if self.camera is None:
            self.failures += 1
            return None, "no /camera/camera_info received yet: intrinsics unknown"
        try:
            image_points = rc.polygon_to_features(msg)
            if self.estimator is None:
                self.estimator = make_estimator(self.name, self.camera, CUBE_POINTS)
                if self.name == "ekf" and self.last is not None:
                    self.estimator.reset(self.last[0], self.last[1])
            est = self.estimator.estimate(image_points, stamp * 1e-9)
        except (EstimationError, rc.ConversionError) as exc:
            self.failures += 1
            return None, str(exc)
        self.last = (np.asarray(est.T_camera_object, dtype=np.float64), stamp * 1e-9)
        return est, None

    def messages(self, est: Any, reason: str | None, stamp_ns: int, log_ns: int) -> dict[str, Any]:
        """The node's output messages for this frame: keys ``pose``, ``cov`` (optional), ``diag``."""
        out: dict[str, Any] = {}
        if est is None:
            values: dict[str, object] = {"estimator": self.name, "frames": self.frames, "failures": self.failures}
            status = rc.diagnostic_status(
                "pose_estimator", rc.ERROR, f"no pose for this frame: {reason}", values, hardware_id="pose_estimator"
            )
            out["diag"] = rc.diagnostic_array(stamp_ns, [status])
            return out
        T_camera_object = np.asarray(est.T_camera_object, dtype=np.float64)
        out["pose"] = rc.T_to_pose_stamped(T_camera_object, stamp_ns, CAMERA_FRAME)
        if est.covariance is not None:
            covariance = rc.covariance_euler_zyx_to_fixed_axes(est.covariance, T_camera_object)
            out["cov"] = rc.T_to_pose_with_covariance(T_camera_object, covariance, stamp_ns, CAMERA_FRAME)
        values = {
            "estimator": est.estimator,
            "n_points": est.n_points,
            "iterations": est.iterations,
            "reprojection_rms_px": est.reprojection_rms,
            "nis": est.nis,
            "flagged": est.flagged,
            "latency_s": (log_ns - stamp_ns) * 1e-9,
            "frames": self.frames,
            "failures": self.failures,
        }
        level = rc.WARN if est.flagged else rc.OK
        message = est.message or f"{est.estimator}: pose from {est.n_points} points"
        status = rc.diagnostic_status("pose_estimator", level, message, values, hardware_id="pose_estimator")
        out["diag"] = rc.diagnostic_array(stamp_ns, [status])
        return out


def _topics(namespace: str, name: str, single: bool) -> dict[str, str]:
    if namespace == "" and single:
        return {
            "pose": "/object_pose",
            "cov": "/object_pose_with_covariance",
            "diag": f"/reestimate/{name}/diagnostics",
        }
    base = f"{namespace.rstrip('/')}/{name}"
    return {"pose": f"{base}/object_pose", "cov": f"{base}/object_pose_with_covariance", "diag": f"{base}/diagnostics"}


def reestimate_bag(
    bag_in: str | os.PathLike[str],
    bag_out: str | os.PathLike[str],
    estimators: Sequence[str] = ("posit", "ekf"),
    namespace: str = "/reestimate",
    *,
    copy_input: bool = True,
    compression: str = "none",
) -> ReestimateSummary:
    """Run ``estimators`` over the recorded features of ``bag_in`` and write ``bag_out``; see the module doc."""
    names = list(dict.fromkeys(estimators))
    if not names:
        raise ReestimateError("estimators: expected at least one estimator name, got none")
    if namespace == "" and len(names) != 1:
        raise ReestimateError(f"namespace '': expected exactly one estimator (it replaces /object_pose), got {names}")
    if namespace and not namespace.startswith("/"):
        raise ReestimateError(f"namespace: expected an absolute name '/...' or '', got {namespace!r}")
    replays = {n: EstimatorReplay(n) for n in names}
    single = namespace == "" and len(names) == 1
    topic_map = {n: _topics(namespace, n, single) for n in names}
    summaries = {n: EstimatorSummary(n, topic_map[n]) for n in names}
    truth: dict[int, FloatArray] = {}
    frames = 0
    with open_bag(bag_in) as reader:
        if FEATURES not in reader.topics:
            raise ReestimateError(
                f"{reader.path}: no {FEATURES} topic to re-estimate from; it has {sorted(reader.topics)}"
            )
        replaced = {"/object_pose", "/object_pose_with_covariance"} if single else set()
        copied = [t for t in reader.topics if copy_input and t not in replaced and reader.topics[t] != ""]
        custom = dict(reader.custom_data or {})
        custom.update({"reestimated_from": str(reader.path), "estimators": ",".join(names)})
        with BagWriter(bag_out, compression=compression, custom_data=custom) as writer:
            for t in copied:
                writer.add_topic(t, reader.topics[t], reader.topic_metadata[t].offered_qos_profiles)
            for n in names:
                writer.add_topic(topic_map[n]["pose"], POSE_TYPE)
                writer.add_topic(topic_map[n]["diag"], DIAG_TYPE)
            wanted = set(copied) | {FEATURES, CAMERA_INFO, TRUTH}
            decoded_topics = {FEATURES, CAMERA_INFO, TRUTH}
            raw_iter = reader.messages([t for t in wanted if t in reader.topics])
            from rclpy.serialization import deserialize_message

            from crs_pbvs.bag.reader import message_class

            classes = {t: message_class(reader.topics[t]) for t in decoded_topics if t in reader.topics}
            for raw in raw_iter:
                if raw.topic in copied:
                    writer.write(raw.topic, raw.data, raw.log_time_ns, raw.publish_time_ns)
                if raw.topic not in decoded_topics:
                    continue
                msg = deserialize_message(raw.data, classes[raw.topic])
                if raw.topic == TRUTH:
                    truth[rc.stamp_to_ns(msg.header.stamp)] = rc.pose_stamped_to_T(msg)
                elif raw.topic == CAMERA_INFO:
                    for replay in replays.values():
                        replay.on_camera_info(msg)
                else:
                    frames += 1
                    stamp = rc.stamp_to_ns(msg.header.stamp)
                    for n, replay in replays.items():
                        est, reason = replay.on_features(msg)
                        _account(summaries[n], est, stamp)
                        for key, out in replay.messages(est, reason, stamp, raw.log_time_ns).items():
                            topic = topic_map[n][key]
                            if key == "cov":
                                writer.add_topic(topic, COV_TYPE)
                            type_name = {"pose": POSE_TYPE, "cov": COV_TYPE, "diag": DIAG_TYPE}[key]
                            writer.write(topic, serialize(out, type_name), raw.log_time_ns, raw.log_time_ns)
    for s in summaries.values():
        errors = [_pose_error(T_est, truth[stamp]) for stamp, T_est in s._estimates if stamp in truth]
        if errors:
            err = np.asarray(errors)
            s.rms_translation_m = float(np.sqrt(np.mean(err[:, 0] ** 2)))
            s.rms_rotation_rad = float(np.sqrt(np.mean(err[:, 1] ** 2)))
        if s._reprojection:
            s.mean_reprojection_px = float(np.mean(s._reprojection))
    return ReestimateSummary(Path(bag_in), Path(bag_out), frames, summaries)


def _account(summary: EstimatorSummary, est: Any, stamp_ns: int) -> None:
    if est is None:
        summary.failures += 1
        return
    summary.estimates += 1
    summary.flagged += int(bool(est.flagged))
    summary._reprojection.append(float(est.reprojection_rms))
    summary._estimates.append((stamp_ns, np.asarray(est.T_camera_object, dtype=np.float64)))


def _pose_error(T_camera_object_est: FloatArray, T_camera_object_true: FloatArray) -> tuple[float, float]:
    """Translation error (m) and rotation angle of ``R_true^T R_est`` (rad) of one estimate."""
    dt = float(np.linalg.norm(T_camera_object_est[:3, 3] - T_camera_object_true[:3, 3]))
    dr = float(np.linalg.norm(thetau(T_camera_object_true[:3, :3].T @ T_camera_object_est[:3, :3])))
    return dt, dr
