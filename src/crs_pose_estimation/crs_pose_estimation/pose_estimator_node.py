"""pose_estimator node: POSIT, refined POSIT, EPnP, POSIT in RANSAC or the EKF on the features (a thin adapter).

Subscribes ``/camera/features`` (PolygonStamped, point j = (u_j, v_j, 0) px of cube vertex j, NaN where
not visible) and ``/camera/camera_info`` (the intrinsics; transient-local). Per frame it runs the
estimator named by the parameter ``estimator`` (one of :data:`crs_pose_estimation.ESTIMATOR_NAMES`,
made by :func:`crs_pose_estimation.make_estimator`) and publishes, with the image stamp:

- ``/object_pose`` (PoseStamped, frame ``camera_optical_frame``): the estimated ``T_camera_object``;
- ``/object_pose_with_covariance`` (PoseWithCovarianceStamped) where the estimator has a covariance (EKF),
  rotations about the fixed camera axes (the estimate's ``covariance_fixed_axes``, equal to
  ``covariance_euler_zyx_to_fixed_axes`` of its ZYX covariance, and defined also at gimbal lock);
- ``/diagnostics``, as ``diagnostic_updater`` does: every ``diagnostics_period`` s (default 1 s) and at once when
  the status (level, message) changes, and on every frame that is flagged (WARN) or fails (ERROR); estimator,
  points used, iterations, reprojection RMS (px), NIS, latency (s),
  ``inliers`` (the number of points the estimate trusts: posit_ransac's consensus, the points the EKF's
  per-point gate let through; all usable points for the others) and ``inlier_mask`` (one character per
  object point: ``1`` used, ``0`` left out as an outlier, ``-`` not visible), and
  ``reinitialisations``: how often the EKF re-initialised itself after a gate lock-out (the estimate's
  message says so on that frame; 0 for the single-frame estimators, counted since the estimator was made),
  ``frames`` and ``failures`` (counted over every frame, published or not); a frame that cannot be solved (too
  few points, degenerate, no convergence, no intrinsics yet) publishes no pose and, at once, an ERROR status
  with the reason.

``estimator`` can be changed at any time; an unknown name is rejected with the list of valid names, and
the change takes effect on the next frame. Switching to the EKF resets it from the last single-frame
solution (``reset(T_camera_object, stamp)``), so that the estimate does not jump.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo

import crs_common.ros.conversions as rc
from crs_common.ros import interfaces as itf
from crs_common.ros.cdr_peek import CdrPeekError, serialized_without_stamp
from crs_common.ros.diagnostics import DiagnosticsSchedule
from crs_common.ros.node import GraphNode, ParamSpec, run_node
from crs_common.validation import FloatArray
from crs_vision_sim.camera import CameraError, PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS

from . import ESTIMATOR_NAMES, make_estimator
from .errors import EstimationError, UnknownEstimatorError


class PoseEstimatorConfigError(EstimationError):
    """An invalid pose_estimator parameter value."""


@dataclass(frozen=True)
class PoseEstimatorConfig:
    """The pose_estimator parameters, validated."""

    estimator: str
    diagnostics_period: float = 1.0  # s

    @classmethod
    def from_parameters(cls, p: dict[str, Any]) -> PoseEstimatorConfig:
        name = p["estimator"]
        if name not in ESTIMATOR_NAMES:
            raise UnknownEstimatorError(f"estimator: expected one of {', '.join(ESTIMATOR_NAMES)}, got {name!r}")
        period = float(p["diagnostics_period"])
        if not period > 0:
            raise PoseEstimatorConfigError(f"diagnostics_period: expected a value > 0 s, got {p['diagnostics_period']}")
        return cls(estimator=str(name), diagnostics_period=period)


PARAMETERS = (
    ParamSpec("estimator", "posit", f"pose estimator, one of {', '.join(ESTIMATOR_NAMES)} (takes effect next frame)"),
    ParamSpec("diagnostics_period", 1.0,
              "period of the /diagnostics status while it is unchanged (a change or a failure goes out at once), s",
              1e-3, 3600.0),
)


def _mask_text(image_points: FloatArray, inliers: Any) -> str:
    """One character per object point: ``1`` used, ``0`` left out (outlier), ``-`` not visible."""
    visible = ~np.isnan(np.asarray(image_points)[:, 0])
    used = visible if inliers is None else np.asarray(inliers, dtype=bool)
    return "".join("1" if u else ("0" if v else "-") for u, v in zip(used, visible, strict=True))


class PoseEstimatorNode(GraphNode):
    """The pose estimator; see the module docstring for topics and behaviour."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("pose_estimator", PARAMETERS, **kwargs)
        self.config: PoseEstimatorConfig = self.watch_parameters(PoseEstimatorConfig.from_parameters, self._apply)
        self.camera: PinholeCamera | None = None
        self._info_bytes: bytes | None = None  # the last accepted camera_info, serialised, without its stamp
        self.estimator: Any = None  # made on the first frame, once the intrinsics are known
        self._last_estimate: tuple[FloatArray, float] | None = None  # (T_camera_object, stamp s)
        self.frames = 0
        self.failures = 0
        self.switches: list[tuple[int, str, str]] = []  # (image stamp ns, from, to)
        self._schedule = DiagnosticsSchedule[tuple[bytes, str]]()  # key: (level, message)
        self._pub_pose = self.topic_publisher(itf.OBJECT_POSE)
        self._pub_cov = self.topic_publisher(itf.OBJECT_POSE_COVARIANCE)
        self._pub_diag = self.topic_publisher(itf.DIAGNOSTICS)
        self.topic_subscription(itf.CAMERA_INFO, self._on_camera_info_data, raw=True)
        self.topic_subscription(itf.FEATURES, self._on_features, raw=True)

    def _apply(self, config: PoseEstimatorConfig) -> None:
        if config.estimator != self.config.estimator:
            self.get_logger().info(f"estimator {self.config.estimator} -> {config.estimator} from the next frame")
        self.config = config

    def _on_camera_info_data(self, data: bytes) -> None:
        """The serialised camera_info. It comes with every frame and changes only with the calibration: a message
        whose bytes equal the last accepted one's but for the stamp is skipped, any other is deserialised and read
        (a message with the same content in another encoding or other padding bytes is read again: time only)."""
        try:
            key = serialized_without_stamp(data)
        except CdrPeekError as exc:
            self.get_logger().error(f"ignored /camera/camera_info: {exc}", throttle_duration_sec=1.0)
            return
        if key == self._info_bytes:
            return
        if self._on_camera_info(deserialize_message(data, CameraInfo)):
            self._info_bytes = key

    def _on_camera_info(self, msg: CameraInfo) -> bool:
        """Take the intrinsics of ``msg``; False (and a throttled error) if they are invalid."""
        try:
            camera = PinholeCamera.from_camera_info(np.asarray(msg.k), int(msg.width), int(msg.height))
        except CameraError as exc:
            self.get_logger().error(f"ignored /camera/camera_info: {exc}", throttle_duration_sec=1.0)
            return False
        if camera != self.camera:
            self.camera = camera
            self.estimator = None  # rebuilt with the new intrinsics on the next frame
        return True

    def _current_estimator(self, stamp_ns: int) -> Any:
        """The estimator for this frame; made anew after a switch or a change of intrinsics."""
        if self.estimator is not None and self.estimator.name == self.config.estimator:
            return self.estimator
        assert self.camera is not None
        previous = None if self.estimator is None else self.estimator.name
        estimator = make_estimator(self.config.estimator, self.camera, CUBE_POINTS)
        if previous is not None:
            self.switches.append((stamp_ns, previous, estimator.name))
        if estimator.name == "ekf" and self._last_estimate is not None:
            estimator.reset(self._last_estimate[0], self._last_estimate[1])
        self.estimator = estimator
        return estimator

    def _on_features(self, data: bytes) -> None:
        try:
            stamp, coords = rc.polygon_cdr_fields(data)
        except rc.ConversionError as exc:  # not a PolygonStamped (no stamp to report a frame with)
            self.get_logger().error(f"ignored /camera/features: {exc}", throttle_duration_sec=1.0)
            return
        self.frames += 1
        if self.camera is None:
            self._fail(stamp, self.config.estimator, "no /camera/camera_info received yet: intrinsics unknown")
            return
        try:
            image_points = rc.coords_to_features(coords)
            estimator = self._current_estimator(stamp)
            T_camera_object, finish = estimator.estimate_pose(image_points, stamp * 1e-9)
        except (EstimationError, rc.ConversionError) as exc:
            self._fail(stamp, self.config.estimator, str(exc))
            return
        T_camera_object = np.asarray(T_camera_object, dtype=np.float64)
        self._pub_pose.publish(rc.T_to_pose_stamped_cdr(T_camera_object, stamp, itf.OBJECT_POSE.frame_id))
        # the controller waits for the pose alone: the rest of the estimate (the reprojection RMS, the flag) after it
        self._last_estimate = (T_camera_object, stamp * 1e-9)
        est = finish()
        if est.covariance is not None:  # over [x y z phi alpha psi]; the message wants fixed-axis rotations
            covariance = est.covariance_fixed_axes  # the EKF's own (also defined at gimbal lock), else converted
            if covariance is None:
                covariance = rc.covariance_euler_zyx_to_fixed_axes(est.covariance, T_camera_object)
            frame = itf.OBJECT_POSE_COVARIANCE.frame_id
            self._pub_cov.publish(rc.T_to_pose_with_covariance(T_camera_object, covariance, stamp, frame))
        level = rc.WARN if est.flagged else rc.OK
        message = est.message or f"{est.estimator}: pose from {est.n_points} points"
        if not self._schedule.due(stamp, (level, message), self.config.diagnostics_period, urgent=level != rc.OK):
            return
        values = {
            "estimator": est.estimator,
            "n_points": est.n_points,
            "iterations": est.iterations,
            "reprojection_rms_px": est.reprojection_rms,
            "inliers": est.n_inliers,
            "inlier_mask": _mask_text(image_points, est.inliers),
            "nis": est.nis,
            "flagged": est.flagged,
            "latency_s": (self.now_ns() - stamp) * 1e-9,
            "frames": self.frames,
            "failures": self.failures,
            "reinitialisations": getattr(self.estimator, "reinitialisations", 0),
        }
        self._diagnostics(stamp, level, message, values)

    def _fail(self, stamp: int, estimator: str, reason: str) -> None:
        self.failures += 1
        self.get_logger().warn(f"no pose for the frame of {stamp * 1e-9:.3f} s: {reason}", throttle_duration_sec=1.0)
        values = {"estimator": estimator, "frames": self.frames, "failures": self.failures}
        message = f"no pose for this frame: {reason}"
        self._schedule.due(stamp, (rc.ERROR, message), self.config.diagnostics_period, urgent=True)  # always due
        self._diagnostics(stamp, rc.ERROR, message, values)

    def _diagnostics(self, stamp: int, level: bytes, message: str, values: dict[str, object]) -> None:
        self._pub_diag.publish(
            rc.diagnostic_array_cdr(stamp, "pose_estimator", level, message, values, hardware_id="pose_estimator")
        )


def main(args: list[str] | None = None) -> int:
    """Console script ``pose_estimator_node`` (``--ros-args -p name:=value`` / ``--params-file``)."""
    return run_node(PoseEstimatorNode, args)
