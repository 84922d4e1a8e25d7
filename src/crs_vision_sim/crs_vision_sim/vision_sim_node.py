"""vision_sim node: the simulated eye-in-hand camera (a thin adapter over ``camera`` and ``sensor``).

Subscribes ``/camera/pose`` (``T_base_camera``, from robot_sim). The camera is triggered by the arm's
pose stream at ``camera_rate``: the first pose whose stamp reaches the next frame instant ``k / camera_rate``
is imaged, and the image stamp is that pose's stamp, so every image is exactly consistent with the arm
configuration it was taken from (and the run is deterministic whatever the callback order; the frame
instants fall on the pose grid, ``camera_rate`` is the mean rate). Per frame it publishes, all with the
image stamp:

- ``/camera/features`` (geometry_msgs/PolygonStamped): point j = (u_j, v_j, 0) px of cube vertex j,
  NaN where not visible (eq. (2) perspective or eq. (3) scaled orthographic, pixel noise of standard
  deviation ``pixel_noise`` px from a generator seeded by ``seed``);
- ``/camera/camera_info`` (sensor_msgs/CameraInfo, transient-local so a late estimator gets it);
- ``/ground_truth/object_pose`` (PoseStamped): the true ``T_camera_object = inv(T_base_camera) @ T_base_object``,
  frame ``camera_optical_frame``, for evaluation only;
- ``/diagnostics`` every ``diagnostics_period`` s and when the number of visible points changes;
- opt-in (``image_rate`` > 0), at most ``image_rate`` Hz: ``/camera/image/compressed``
  (sensor_msgs/CompressedImage, ``image_format`` jpeg or png), the view rendered by ``render.render_view``
  from the same projection: true cube edges, the published features, the desired features (of
  ``image_desired_pose`` = ``T_cameradesired_object``; all zeros: none drawn) and the features' traces.

Faults of a real camera (:mod:`crs_vision_sim.faults`; parameters of the same names, all off by default,
changeable while running, drawn from a generator seeded by ``seed`` apart from the pixel noise): outliers
(``outlier_probability``, ``outlier_px``), dropped frames (``drop_probability``: no features and no
camera_info for the frame; the ground truth is still published, so a bag shows which frames were lost),
occlusion (``occlusion_probability``: NaN rows), latency (``latency`` s: the features and camera_info of a
frame are published with the first ``/camera/pose`` at or after image time + latency, still stamped with
the image time; with poses at the control rate the delay is rounded up to that grid), and calibration
errors (``focal_error``, ``principal_point_error``: the published camera_info is the estimator's,
erroneous camera; the images are those of the true one). The hand-eye error of a scenario is applied to the
controller's ``hand_eye`` (the transform it is told about), not here.

The common frame (no noise, no latency, no per-frame fault, an unchanged camera, every point in view) has a
shortest path: its features are computed from the pose's floats and published first, before the frame's other
work (:meth:`VisionSimNode._deliver_at_once`, the estimator waits for them); any other frame takes the general
path. Both publish the same messages in the same order (tested).
"""

from __future__ import annotations

from array import array
from dataclasses import dataclass
from typing import Any

import numpy as np
from sensor_msgs.msg import CompressedImage

import crs_common.ros.conversions as rc
from crs_common.ros import interfaces as itf
from crs_common.ros.cdr_write import with_stamp
from crs_common.ros.diagnostics import DiagnosticsSchedule
from crs_common.ros.node import GraphNode, ParamSpec, run_node
from crs_common.se3 import Rows34, compose_rows, euler_to_T
from crs_common.validation import FloatArray, as_float_array

from .camera import PROJECTION_MODELS, CameraError, PinholeCamera
from .faults import FAULT_DESCRIPTIONS, FAULT_RANGES, DelayLine, FaultError, FaultInjector, Faults, estimator_camera
from .object_model import CUBE_POINTS, DEFAULT_OBJECT_POSE
from .render import IMAGE_FORMATS, FeatureTraces, encode_image, render_view
from .sensor import FeatureProjector, image_features


class VisionSimConfigError(CameraError):
    """An invalid vision_sim parameter value."""


@dataclass(frozen=True)
class VisionSimConfig:
    """The vision_sim parameters, validated (camera intrinsics, projection, noise, object placement)."""

    camera: PinholeCamera
    camera_rate: float
    projection_model: str
    pixel_noise: float
    seed: int
    T_base_object: FloatArray
    diagnostics_period: float
    faults: Faults
    image_rate: float = 0.0
    image_format: str = "jpeg"
    image_scale: float = 0.5
    desired_features: FloatArray | None = None

    @classmethod
    def from_parameters(cls, p: dict[str, Any]) -> VisionSimConfig:
        err = VisionSimConfigError
        pixel_size = as_float_array(p["pixel_size"], (2,), "pixel_size (m)", err)
        principal_point = as_float_array(p["principal_point"], (2,), "principal_point (px)", err)
        resolution = list(p["resolution"])
        if len(resolution) != 2 or min(resolution) < 1:
            raise err(f"resolution: expected [width, height] >= 1 px, got {resolution}")
        object_pose = as_float_array(p["object_pose"], (6,), "object_pose [x y z phi alpha psi] (m, rad)", err)
        if p["projection_model"] not in PROJECTION_MODELS:
            raise err(
                f"projection_model: expected one of {', '.join(PROJECTION_MODELS)}, got {p['projection_model']!r}"
            )
        if p["image_format"] not in IMAGE_FORMATS:
            raise err(f"image_format: expected one of {', '.join(IMAGE_FORMATS)}, got {p['image_format']!r}")
        desired_pose = as_float_array(p["image_desired_pose"], (6,), "image_desired_pose [x y z phi alpha psi]", err)
        for name in ("camera_rate", "diagnostics_period"):
            if not float(p[name]) > 0:
                raise err(f"{name}: expected a value > 0, got {p[name]}")
        if not (np.isfinite(p["pixel_noise"]) and p["pixel_noise"] >= 0):
            raise err(f"pixel_noise: expected a standard deviation >= 0 px, got {p['pixel_noise']}")
        try:
            camera = PinholeCamera(
                focal_length=float(p["focal_length"]),
                pixel_size=(float(pixel_size[0]), float(pixel_size[1])),
                resolution=(int(resolution[0]), int(resolution[1])),
                principal_point=(float(principal_point[0]), float(principal_point[1])),
            )
        except CameraError as exc:
            raise err(str(exc)) from exc
        try:
            faults = Faults.from_dict({name: float(p[name]) for name in FAULT_RANGES})
            estimator_camera(camera, faults)
        except (FaultError, CameraError) as exc:
            raise err(str(exc)) from exc
        return cls(
            faults=faults,
            camera=camera,
            camera_rate=float(p["camera_rate"]),
            projection_model=str(p["projection_model"]),
            pixel_noise=float(p["pixel_noise"]),
            seed=int(p["seed"]),
            T_base_object=euler_to_T(object_pose),
            diagnostics_period=float(p["diagnostics_period"]),
            image_rate=float(p["image_rate"]),
            image_format=str(p["image_format"]),
            image_scale=float(p["image_scale"]),
            desired_features=None if not desired_pose.any() else image_features(camera, euler_to_T(desired_pose)),
        )


_DEFAULT_CAMERA = PinholeCamera()
PARAMETERS = (
    ParamSpec("camera_rate", 30.0, "mean frame rate (frames are taken on the arm's pose stream), Hz", 0.01, 10000.0,
              read_only=True),
    ParamSpec("focal_length", _DEFAULT_CAMERA.focal_length, "focal length f, m", 1e-6, 10.0, read_only=True),
    ParamSpec("pixel_size", list(_DEFAULT_CAMERA.pixel_size), "pixel size [x, y], m", read_only=True),
    ParamSpec("resolution", list(_DEFAULT_CAMERA.resolution), "image size [width, height], px", read_only=True),
    ParamSpec("principal_point", list(_DEFAULT_CAMERA.principal_point), "principal point [u0, v0], px",
              read_only=True),
    ParamSpec("projection_model", "perspective", f"image model, one of {', '.join(PROJECTION_MODELS)} (eq. (2)/(3))"),
    ParamSpec("pixel_noise", 0.0, "standard deviation of the Gaussian feature noise, px", 0.0, 1000.0),
    ParamSpec("seed", 0, "seed of the pixel-noise generator, integer", 0, 2**31 - 1, read_only=True),
    ParamSpec("object_pose", [float(v) for v in DEFAULT_OBJECT_POSE],
              "T_base_object as [x y z (m), phi alpha psi (rad, ZYX Euler)]"),
    ParamSpec("diagnostics_period", 1.0, "period of the /diagnostics status, s", 1e-3, 3600.0),
    ParamSpec("image_rate", 0.0, "rate of the rendered /camera/image/compressed (0: not published), Hz",
              0.0, 10000.0),
    ParamSpec("image_format", "jpeg", f"compression of the rendered image, one of {', '.join(IMAGE_FORMATS)}"),
    ParamSpec("image_scale", 0.5, "size of the rendered image relative to the camera's, ratio", 0.05, 4.0),
    ParamSpec("image_desired_pose", [0.0] * 6,
              "T_cameradesired_object whose features the image shows as rings, [x y z (m), phi alpha psi (rad)]; "
              "all zeros: none"),
    *(ParamSpec(name, float(getattr(Faults(), name)), f"fault: {FAULT_DESCRIPTIONS[name]}", lo, hi)
      for name, (lo, hi) in FAULT_RANGES.items()),
)


class VisionSimNode(GraphNode):
    """The simulated camera; see the module docstring for topics and behaviour."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("vision_sim", PARAMETERS, **kwargs)
        self.config: VisionSimConfig = self.watch_parameters(VisionSimConfig.from_parameters, self._apply)
        self._rng = np.random.default_rng(self.config.seed)
        self._projector = self._make_projector(self.config)
        self._set_fast_path(self.config)
        self.injector = FaultInjector(self.config.faults, self.config.seed)
        self._in_flight: DelayLine[tuple[int, FloatArray]] = DelayLine()  # (image stamp ns, image points)
        self._period_ns = max(1, round(1e9 / self.config.camera_rate))
        self._next_frame_ns = 0
        self.frames = 0
        self._diagnostics = DiagnosticsSchedule[int]()
        self._pub_features = self.topic_publisher(itf.FEATURES)
        self._pub_info = self.topic_publisher(itf.CAMERA_INFO)  # latched (the table's QoS)
        self._pub_truth = self.topic_publisher(itf.TRUE_OBJECT_POSE)
        self._pub_diag = self.topic_publisher(itf.DIAGNOSTICS)
        self.topic_subscription(itf.CAMERA_POSE, self._on_camera_pose, raw=True)
        self._pub_image = self.topic_publisher(itf.CAMERA_IMAGE)
        self._traces = FeatureTraces()
        self._next_image_ns = 0
        self._info: tuple[PinholeCamera, bytes] | None = None  # the told camera and its serialised message
        # Latched at start-up, so that the estimator knows the intrinsics before the first frame.
        self._pub_info.publish(self._camera_info(self.now_ns()))

    def _apply(self, config: VisionSimConfig) -> None:
        self.config = config
        self.injector.faults = config.faults
        self._projector = self._make_projector(config)
        self._set_fast_path(config)

    def _set_fast_path(self, config: VisionSimConfig) -> None:
        """Whether a frame may take :meth:`_deliver_at_once`: no noise, no latency, no per-frame fault."""
        f = config.faults
        self._at_once = (config.pixel_noise == 0.0 and f.latency == 0.0 and f.drop_probability == 0.0
                         and f.occlusion_probability == 0.0 and f.outlier_probability == 0.0)  # fmt: skip
        rows = config.T_base_object.tolist()
        self._rows_base_object: Rows34 = (tuple(rows[0]), tuple(rows[1]), tuple(rows[2]))

    def _make_projector(self, config: VisionSimConfig) -> FeatureProjector:
        """The cube's projector for ``config`` (camera, model and noise checked once), drawing its noise from the
        node's one generator: the same stream as ``image_features`` with that generator, whatever changes."""
        return FeatureProjector(
            config.camera, CUBE_POINTS, config.projection_model,  # type: ignore[arg-type]
            config.pixel_noise, self._rng,
        )

    def _camera_info(self, stamp: int) -> bytes:
        """The serialised camera_info of the told camera, stamped ``stamp``: written once per camera (it changes
        only with the calibration-error parameters), then restamped."""
        return with_stamp(self._camera_info_unstamped()[0], stamp)

    def _camera_info_unstamped(self) -> tuple[bytes, bool]:
        """The told camera's serialised camera_info (to restamp) and whether the told camera changed since the last
        call."""
        camera = self._told_camera()
        changed = self._unchanged_info(camera) is None
        if changed:
            self._info = (camera, rc.camera_info_cdr(camera.camera_info(), 0, itf.CAMERA_INFO.frame_id))
        assert self._info is not None
        return self._info[1], changed

    def _unchanged_info(self, camera: PinholeCamera) -> bytes | None:
        """The serialised camera_info last written if it is ``camera``'s, else None (nothing updated)."""
        if self._info is None or (self._info[0] is not camera and self._info[0] != camera):
            return None
        return self._info[1]

    def _told_camera(self) -> PinholeCamera:
        """The camera the estimator is told about (with the calibration errors)."""
        return estimator_camera(self.config.camera, self.config.faults)

    def _deliver(self, stamp: int, uv: FloatArray) -> None:
        """Publish one frame's camera_info and features, stamped with the image time: a changed camera_info before
        the features (so that the estimator has the new intrinsics for them), an unchanged one after them (the
        estimator skips it; it is then not in the way of the features)."""
        info, changed = self._camera_info_unstamped()
        if changed:
            self._pub_info.publish(with_stamp(info, stamp))
        self._pub_features.publish(rc.features_to_polygon_cdr(uv, stamp, itf.FEATURES.frame_id))
        if not changed:  # restamped after the features: off their path
            self._pub_info.publish(with_stamp(info, stamp))

    def _on_camera_pose(self, data: bytes) -> None:
        try:
            stamp, position, quaternion = rc.pose_stamped_cdr_fields(data)
        except rc.ConversionError as exc:
            self.get_logger().error(f"ignored /camera/pose: {exc}", throttle_duration_sec=1.0)
            return
        for image_stamp, image_points in self._in_flight.pop_due(stamp):  # frames whose latency has passed
            self._deliver(image_stamp, image_points)
        if stamp < self._next_frame_ns:
            return
        self._next_frame_ns = (stamp // self._period_ns + 1) * self._period_ns
        try:
            rows_camera_base = rc.pose_fields_to_T_inverse_rows(position, quaternion)  # inv(T_base_camera)
        except rc.ConversionError as exc:
            self.get_logger().error(f"ignored /camera/pose: {exc}", throttle_duration_sec=1.0)
            return
        pixels = self._deliver_at_once(stamp, rows_camera_base)  # the common frame: its features published now
        cfg = self.config
        T_camera_base = np.array([*rows_camera_base, (0.0, 0.0, 0.0, 1.0)])  # = rc.pose_fields_to_T_inverse(...)
        T_camera_object = T_camera_base @ cfg.T_base_object  # a unit quaternion's: proper
        if pixels is None:
            uv = self._projector.project(T_camera_object)  # = image_features(...) with the node's generator
        else:  # the published pixels, as project's array (project's values to rounding)
            uv = np.frombuffer(array("d", pixels)).reshape(-1, 2)
        self.frames += 1
        frame = self.injector.apply(uv)  # on the fast path no fault can happen: it advances the generator
        uv = frame.image_points
        if pixels is None and not frame.dropped:  # through the delay line even at latency 0: frames leave in order
            self._in_flight.push(stamp + round(cfg.faults.latency * 1e9), (stamp, uv))
            for image_stamp, image_points in self._in_flight.pop_due(stamp):
                self._deliver(image_stamp, image_points)
        self._pub_truth.publish(rc.T_to_pose_stamped_cdr(T_camera_object, stamp, itf.TRUE_OBJECT_POSE.frame_id))
        visible = sum(1 for u in uv[:, 0].tolist() if u == u)  # not NaN (on Python floats: no NumPy reductions)
        self._publish_diagnostics(stamp, visible)
        if cfg.image_rate > 0:
            self._traces.add(uv)
            if stamp >= self._next_image_ns:
                self._next_image_ns = stamp + round(1e9 / cfg.image_rate)
                self._publish_image(stamp, T_camera_object, uv)

    def _deliver_at_once(self, stamp: int, rows_camera_base: Rows34) -> list[float] | None:
        """The common frame on its shortest path, before anything else of the frame is computed: the features
        from the pose's floats (:meth:`FeatureProjector.project_rows`, no NumPy call), published with the unchanged
        camera_info after them, as :meth:`_deliver` would publish them. Returns the pixels published, or None
        (nothing published) when the frame takes the general path: pixel noise or a per-frame fault or latency
        configured, frames still in flight, a changed camera, a point hidden or outside the image."""
        if not self._at_once or len(self._in_flight):
            return None
        info = self._unchanged_info(self._told_camera())
        if info is None:  # a changed camera: its camera_info goes first (_deliver)
            return None
        pixels = self._projector.project_rows(compose_rows(rows_camera_base, self._rows_base_object))
        if pixels is None:
            return None
        self._pub_features.publish(rc.pixels_to_polygon_cdr(pixels, stamp, itf.FEATURES.frame_id))
        self._pub_info.publish(with_stamp(info, stamp))
        return pixels

    def _publish_image(self, stamp: int, T_camera_object: FloatArray, uv: FloatArray) -> None:
        cfg = self.config
        image = render_view(cfg.camera, T_camera_object, uv, cfg.desired_features, self._traces.frames,
                            scale=cfg.image_scale)
        msg = CompressedImage(header=rc.header(stamp, itf.CAMERA_IMAGE.frame_id), format=cfg.image_format)
        msg.data = encode_image(image, cfg.image_format)
        self._pub_image.publish(msg)

    def _publish_diagnostics(self, stamp: int, visible: int) -> None:
        if not self._diagnostics.due(stamp, visible, self.config.diagnostics_period):
            return
        n = len(CUBE_POINTS)
        level = rc.OK if visible == n else rc.WARN if visible >= 4 else rc.ERROR
        values = {
            "frames": self.frames,
            "visible_points": visible,
            "projection_model": self.config.projection_model,
            "pixel_noise": self.config.pixel_noise,
            "dropped_frames": self.injector.dropped,
            "outlier_points": self.injector.outliers,
            "occluded_points": self.injector.occluded,
            "frames_in_flight": len(self._in_flight),
            **{name: getattr(self.config.faults, name) for name in FAULT_RANGES},
        }
        message = f"{visible} of {n} object points visible"
        self._pub_diag.publish(
            rc.diagnostic_array_cdr(stamp, "vision_sim", level, message, values, hardware_id="simulated_camera")
        )


def main(args: list[str] | None = None) -> int:
    """Console script ``vision_sim_node`` (``--ros-args -p name:=value`` / ``--params-file``)."""
    return run_node(VisionSimNode, args)
