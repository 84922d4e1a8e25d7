"""The interface table against DESIGN.md section 4 and against the message packages themselves."""

import pytest
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from crs_common.ros import interfaces as itf
from crs_common.ros.node import qos_profile

# DESIGN.md section 4, written out independently of the table.
DESIGN = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/camera/pose": "geometry_msgs/msg/PoseStamped",
    "/joint_velocity_controller/commands": "std_msgs/msg/Float64MultiArray",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/features": "geometry_msgs/msg/PolygonStamped",
    "/ground_truth/object_pose": "geometry_msgs/msg/PoseStamped",
    "/object_pose": "geometry_msgs/msg/PoseStamped",
    "/object_pose_with_covariance": "geometry_msgs/msg/PoseWithCovarianceStamped",
    "/pbvs/error": "geometry_msgs/msg/TwistStamped",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/scene/markers": "visualization_msgs/msg/MarkerArray",
}


def test_graph_topics_are_the_design_table_in_its_order():
    assert [(name, t.name, t.type_name) for name, t in itf.GRAPH_TOPICS.items()] == [
        (name, name, type_name) for name, type_name in DESIGN.items()
    ]
    assert itf.CLOCK.name not in itf.GRAPH_TOPICS and itf.TOPICS[itf.CLOCK.name] is itf.CLOCK


@pytest.mark.parametrize("topic", [t for t in itf.TOPICS.values() if t is not itf.TF], ids=lambda t: t.name)
def test_type_names_resolve_to_message_classes_with_a_header_where_a_frame_is_named(topic):
    cls = topic.msg_type()
    pkg, _, name = topic.type_name.split("/")
    assert cls.__module__.split(".")[0] == pkg and cls.__name__ == name
    if topic.frame_id:
        assert "header" in cls.get_fields_and_field_types()


def test_frames_follow_design_section_3():
    assert itf.CAMERA_POSE.frame_id == itf.BASE_FRAME == "base_link"
    for t in (itf.FEATURES, itf.CAMERA_INFO, itf.TRUE_OBJECT_POSE, itf.OBJECT_POSE, itf.OBJECT_POSE_COVARIANCE):
        assert t.frame_id == itf.CAMERA_FRAME == "camera_optical_frame"
    assert itf.PBVS_ERROR.frame_id == itf.TOOL_FRAME == "tool0"


def test_only_the_camera_info_is_latched_and_its_rclpy_profile_is_transient_local():
    assert [t.name for t in itf.GRAPH_TOPICS.values() if t.qos.latched] == ["/camera/camera_info"]
    latched = qos_profile(itf.CAMERA_INFO)
    assert latched.durability == DurabilityPolicy.TRANSIENT_LOCAL and latched.depth == 1
    plain = qos_profile(itf.JOINT_STATES)
    assert plain.durability == DurabilityPolicy.VOLATILE and plain.depth == 10
    for p in (latched, plain):
        assert p.reliability == ReliabilityPolicy.RELIABLE and p.history == HistoryPolicy.KEEP_LAST


def test_an_unknown_topic_is_rejected_naming_the_known_ones():
    assert itf.topic("/object_pose") is itf.OBJECT_POSE
    with pytest.raises(itf.UnknownTopicError, match=r"expected one of .*/joint_states.*got '/nope'"):
        itf.topic("/nope")
