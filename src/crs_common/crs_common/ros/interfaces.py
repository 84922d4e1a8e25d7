"""The interface table of DESIGN.md section 4: every topic's name, message type, QoS and frame id, once.

Nodes, the in-process graph, the recorder, the bag tools and the run data all take topics from here;
no other source file spells a graph topic name. The table is plain data and imports neither rclpy nor
message packages: :meth:`Topic.msg_type` resolves the message class when a node needs it, and
:func:`crs_common.ros.node.qos_profile` turns :attr:`Topic.qos` into an ``rclpy`` profile.

Frames (DESIGN.md section 3) are the ``*_FRAME`` constants; a pose topic's ``frame_id`` is the frame
``a`` of the ``T_a_b`` it carries.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from crs_common.validation import CrsValueError

#: World frame, DH frame 0.
BASE_FRAME = "base_link"
#: The flange, DH frame 5.
TOOL_FRAME = "tool0"
#: The camera, z forward, x right, y down (REP 103 optical frame).
CAMERA_FRAME = "camera_optical_frame"
#: The cube's frame (its centre).
OBJECT_FRAME = "object"


@dataclass(frozen=True)
class TopicQos:
    """The QoS a topic is offered with: keep-last ``depth``, reliable; ``latched`` = transient-local.

    Latched topics (the camera intrinsics) are published once at start-up and kept for late joiners.
    """

    depth: int = 10
    latched: bool = False


DEFAULT_QOS = TopicQos()
LATCHED_QOS = TopicQos(depth=1, latched=True)


@dataclass(frozen=True)
class Topic:
    """One graph topic: absolute name, ROS type name ``pkg/msg/Type``, QoS and ``header.frame_id``.

    ``frame_id`` is ``""`` for messages without a fixed frame (joint states, diagnostics) or without a
    header (commands, clock).
    """

    name: str
    type_name: str
    qos: TopicQos = DEFAULT_QOS
    frame_id: str = ""

    def msg_type(self) -> Any:
        """The message class (imported on first use, e.g. ``sensor_msgs.msg.JointState``)."""
        pkg, _, cls = self.type_name.split("/")
        return getattr(importlib.import_module(f"{pkg}.msg"), cls)


JOINT_STATES = Topic("/joint_states", "sensor_msgs/msg/JointState")
#: ``T_base_camera`` (robot_sim -> vision_sim).
CAMERA_POSE = Topic("/camera/pose", "geometry_msgs/msg/PoseStamped", frame_id=BASE_FRAME)
#: Joint velocities (rad/s), the ros2_control forward-command convention (pbvs -> robot_sim).
JOINT_COMMANDS = Topic("/joint_velocity_controller/commands", "std_msgs/msg/Float64MultiArray")
CAMERA_INFO = Topic("/camera/camera_info", "sensor_msgs/msg/CameraInfo", LATCHED_QOS, CAMERA_FRAME)
#: Point j = (u_j, v_j, 0) px of object point j, NaN where not visible.
FEATURES = Topic("/camera/features", "geometry_msgs/msg/PolygonStamped", frame_id=CAMERA_FRAME)
#: True ``T_camera_object``, for evaluation only.
TRUE_OBJECT_POSE = Topic("/ground_truth/object_pose", "geometry_msgs/msg/PoseStamped", frame_id=CAMERA_FRAME)
#: Estimated ``T_camera_object``.
OBJECT_POSE = Topic("/object_pose", "geometry_msgs/msg/PoseStamped", frame_id=CAMERA_FRAME)
OBJECT_POSE_COVARIANCE = Topic(
    "/object_pose_with_covariance", "geometry_msgs/msg/PoseWithCovarianceStamped", frame_id=CAMERA_FRAME
)
#: The PBVS error [t; theta*u] of ``T_Ed_E`` (linear = t, angular = theta*u).
PBVS_ERROR = Topic("/pbvs/error", "geometry_msgs/msg/TwistStamped", frame_id=TOOL_FRAME)
DIAGNOSTICS = Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
CLOCK = Topic("/clock", "rosgraph_msgs/msg/Clock")
#: The 3D scene for viewers (scene node): markers in ``base_link`` (a MarkerArray has no header of its own).
SCENE_MARKERS = Topic("/scene/markers", "visualization_msgs/msg/MarkerArray")
#: The rendered camera view, opt-in (vision_sim's ``image_rate``), JPEG or PNG.
CAMERA_IMAGE = Topic("/camera/image/compressed", "sensor_msgs/msg/CompressedImage", frame_id=CAMERA_FRAME)
#: The frame tree in bags only (``base_link -> tool0 -> camera_optical_frame``, ``base_link -> object``):
#: no tf2 wheels exist here, so it is serialised with rosbags and never published on DDS.
TF = Topic("/tf", "tf2_msgs/msg/TFMessage", TopicQos(depth=100))

#: The data topics of the graph by name, in the order of DESIGN.md section 4: what the recorder records by
#: default and what the in-process graph monitors. /clock is not among them (the log time of every
#: message already is the simulated time, and the player regenerates /clock from it).
GRAPH_TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (
        JOINT_STATES,
        CAMERA_POSE,
        JOINT_COMMANDS,
        CAMERA_INFO,
        FEATURES,
        TRUE_OBJECT_POSE,
        OBJECT_POSE,
        OBJECT_POSE_COVARIANCE,
        PBVS_ERROR,
        DIAGNOSTICS,
        SCENE_MARKERS,
    )
}

#: Every topic of the table by name.
TOPICS: dict[str, Topic] = {**GRAPH_TOPICS, **{t.name: t for t in (CLOCK, CAMERA_IMAGE, TF)}}


class UnknownTopicError(CrsValueError):
    """A topic name that is not in the interface table."""


def topic(name: str) -> Topic:
    """The table entry of ``name``; raises :class:`UnknownTopicError` naming the known topics."""
    try:
        return TOPICS[name]
    except KeyError:
        raise UnknownTopicError(f"topic: expected one of {', '.join(sorted(TOPICS))}, got {name!r}") from None
