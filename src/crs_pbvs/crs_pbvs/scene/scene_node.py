"""scene node: publishes the 3D scene of the run as ``/scene/markers`` (a thin adapter over ``geometry``).

Subscribes ``/joint_states`` (the arm and the current camera frustum), ``/camera/pose`` (the camera path,
and the camera pose of each image) and ``/object_pose`` (the estimate ``T_camera_object``, placed in
base_link with the camera pose of the same image stamp). The true cube is the parameter ``object_pose``
(``T_base_object``), the ghosted desired frustum ``T_base_cameradesired = T_base_object @
inv(T_cameradesired_object)`` from ``desired_pose`` (the controller's parameter), the current frustum
``T_base_tool0 @ T_tool0_camera`` from ``hand_eye``. On a joint state at least ``1 / publish_rate`` s
(by stamp) after the last one drawn it publishes a ``visualization_msgs/MarkerArray`` in ``base_link``
with that joint state's stamp (no timer of its own: without joint states there is nothing new to draw,
and the in-process graph's time is driven by the arm alone).

``scene_node --ros-args --params-file params.yaml`` (the scenario's parameters, ``crs-pbvs params``).
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

from visualization_msgs.msg import MarkerArray

import crs_common.ros.conversions as rc
from crs_common.ros import interfaces as itf
from crs_common.ros.node import GraphNode, NodeConfig, ParameterValues, ParamSpec, run_node
from crs_common.se3 import inverse
from crs_common.validation import FloatArray
from crs_robot_sim.kinematics import JOINT_NAMES
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import DEFAULT_OBJECT_POSE

from ..controller_node import DEFAULT_DESIRED_POSE
from .geometry import CameraPath, SceneError, SceneState, scene_primitives
from .markers import marker_array_cdr

SCENE_TOPIC = itf.SCENE_MARKERS.name
_CAMERA_POSES_KEPT = 256  # camera poses kept to place an estimate of a recent image

PARAMETERS = (
    ParamSpec("publish_rate", 10.0, "highest rate of /scene/markers (by joint-state stamp), Hz", 0.01, 1000.0),
    ParamSpec("object_pose", [float(v) for v in DEFAULT_OBJECT_POSE],
              "T_base_object (the true cube) as [x y z (m), phi alpha psi (rad, ZYX Euler)]"),
    ParamSpec("desired_pose", list(DEFAULT_DESIRED_POSE),
              "T_cameradesired_object (the ghosted desired frustum) as [x y z (m), phi alpha psi (rad)]"),
    ParamSpec("hand_eye", [0.0] * 6, "T_tool0_camera as [x y z (m), phi alpha psi (rad, ZYX Euler)]"),
    ParamSpec("path_min_step", 0.001, "camera path: a point every this much camera motion, m", 0.0, 1.0),
    ParamSpec("path_max_points", 5000, "camera path: the most points kept, count", 2, 1_000_000, read_only=True),
)


@dataclass(frozen=True)
class SceneConfig(NodeConfig, error_base=SceneError):
    publish_rate: float
    T_base_object: FloatArray
    T_base_cameradesired: FloatArray
    T_tool0_camera: FloatArray
    path_min_step: float
    path_max_points: int

    @classmethod
    def read(cls, p: ParameterValues) -> SceneConfig:
        T_base_object = p.pose("object_pose")
        return cls(
            publish_rate=float(p["publish_rate"]),
            T_base_object=T_base_object,
            T_base_cameradesired=T_base_object @ inverse(p.pose("desired_pose")),
            T_tool0_camera=p.pose("hand_eye"),
            path_min_step=float(p["path_min_step"]),
            path_max_points=int(p["path_max_points"]),
        )


class SceneNode(GraphNode):
    """The scene publisher; see the module docstring."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("scene", PARAMETERS, **kwargs)
        self.config: SceneConfig = self.watch_parameters(SceneConfig.from_parameters, self._apply)
        self.path = CameraPath(self.config.path_min_step, self.config.path_max_points)
        self._q: FloatArray | None = None
        self._stamp_ns = 0
        self._camera_poses: OrderedDict[int, FloatArray] = OrderedDict()
        self._T_base_object_estimate: FloatArray | None = None
        self._estimates: dict[int, FloatArray] = {}  # stamp -> T_base_object of estimates not yet drawn
        self._path_ns = -1  # stamp of the newest camera pose on the path
        self._pub = self.counted_publisher(MarkerArray, SCENE_TOPIC)
        self._last_drawn_ns: int | None = None
        self._camera = PinholeCamera()  # the frustum's camera (the paper's)
        self.topic_subscription(itf.JOINT_STATES, self._on_joint_state, raw=True)
        self.topic_subscription(itf.CAMERA_POSE, self._on_camera_pose, raw=True)
        self.topic_subscription(itf.OBJECT_POSE, self._on_estimate, raw=True)

    def _apply(self, config: SceneConfig) -> None:
        self.config = config
        self.path.min_step = config.path_min_step

    def _on_joint_state(self, data: bytes) -> None:
        try:
            msg = rc.joint_state_fields(data)
            self._q = rc.joint_positions(msg, JOINT_NAMES)
        except rc.ConversionError as exc:
            self.get_logger().error(f"ignored /joint_states: {exc}", throttle_duration_sec=1.0)
            return
        self._stamp_ns = msg.stamp_ns
        period_ns = round(1e9 / self.config.publish_rate)
        if self._last_drawn_ns is None or self._stamp_ns - self._last_drawn_ns >= period_ns:
            self._last_drawn_ns = self._stamp_ns
            self._catch_up(self._stamp_ns)
            self._publish()

    def _on_camera_pose(self, data: bytes) -> None:
        try:
            stamp, T_base_camera = rc.pose_stamped_cdr_to_T(data)
        except rc.ConversionError as exc:
            self.get_logger().error(f"ignored /camera/pose: {exc}", throttle_duration_sec=1.0)
            return
        self._camera_poses[stamp] = T_base_camera
        if len(self._camera_poses) > _CAMERA_POSES_KEPT:
            self._camera_poses.popitem(last=False)

    def _on_estimate(self, data: bytes) -> None:
        try:
            stamp, position, quaternion = rc.pose_stamped_cdr_fields(data)
            T_base_camera = self._camera_poses.get(stamp)
            if T_base_camera is None:
                return  # an image older than the poses kept: nothing to place it with
            self._estimates[stamp] = T_base_camera @ rc.pose_fields_to_T(position, quaternion)
        except rc.ConversionError as exc:
            self.get_logger().error(f"ignored /object_pose: {exc}", throttle_duration_sec=1.0)

    def _catch_up(self, stamp_ns: int) -> None:
        """Take in the camera poses and estimates older than ``stamp_ns`` (those of the same tick may arrive
        before or after the joint state: leaving them for the next drawing keeps the scene deterministic)."""
        for t in sorted(s for s in self._camera_poses if self._path_ns < s < stamp_ns):
            self.path.add(self._camera_poses[t][:3, 3])
            self._path_ns = t
        older = [s for s in self._estimates if s < stamp_ns]
        if older:
            newest = max(older)
            self._T_base_object_estimate = self._estimates[newest]
            for s in older:
                del self._estimates[s]

    def state(self) -> SceneState:
        """What the next /scene/markers will show."""
        cfg = self.config
        return SceneState(
            q=self._q,
            T_tool0_camera=cfg.T_tool0_camera,
            T_base_object=cfg.T_base_object,
            T_base_cameradesired=cfg.T_base_cameradesired,
            T_base_object_estimate=self._T_base_object_estimate,
            camera_path=self.path.points,
        )

    def _publish(self) -> None:
        if self._q is None:
            return
        self._pub.publish(marker_array_cdr(scene_primitives(self.state(), self._camera), self._stamp_ns))


def main(args: list[str] | None = None) -> int:
    """Console script ``scene_node`` (``--ros-args -p name:=value`` / ``--params-file``)."""
    return run_node(SceneNode, args)

