"""The scene node's serialised MarkerArray (``marker_array_cdr``) against the message ``marker_array`` builds.

Read back by rclpy (what a viewer's subscription does) and by rosbags (which rejects a byte too many or too
few), over a moving scene: random joints, a growing camera path, the estimate appearing and disappearing, and
a scene with no parts at all."""

from __future__ import annotations

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from visualization_msgs.msg import MarkerArray

from crs_common.ros.testing import message_fields
from crs_common.se3 import euler_to_T
from crs_pbvs.scene.geometry import CameraPath, Primitive, SceneState, scene_primitives
from crs_pbvs.scene.markers import marker_array, marker_array_cdr
from crs_robot_sim.kinematics import JOINT_LIMITS

STORE = get_typestore(Stores.ROS2_JAZZY)
T_BASE_OBJECT = euler_to_T([-0.27, -0.01, 0.28, 0.0, 0.0, 0.0])
T_TOOL0_CAMERA = euler_to_T([0.01, -0.02, 0.03, 0.1, -0.05, 0.2])


def _check(primitives: list[Primitive], stamp_ns: int) -> None:
    data = marker_array_cdr(primitives, stamp_ns)
    expected = deserialize_message(serialize_message(marker_array(primitives, stamp_ns)), MarkerArray)  # float32
    got = deserialize_message(data, MarkerArray)
    assert message_fields(got) == message_fields(expected)
    plain = STORE.deserialize_cdr(data, "visualization_msgs/msg/MarkerArray")  # raises on a size mismatch
    assert bytes(STORE.serialize_cdr(plain, "visualization_msgs/msg/MarkerArray")) == data
    assert [m.ns for m in plain.markers[1:]] == [p.name for p in primitives]


def test_serialised_marker_array_equals_the_message_over_a_moving_scene() -> None:
    rng = np.random.default_rng(8)
    path = CameraPath(0.0, 40)
    for k in range(12):
        q = rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        path.add(rng.normal(size=3))
        estimate = T_BASE_OBJECT @ euler_to_T(rng.normal(scale=0.01, size=6)) if k % 4 < 2 else None
        state = SceneState(q=q, T_tool0_camera=T_TOOL0_CAMERA, T_base_object=T_BASE_OBJECT,
                           T_base_object_estimate=estimate, camera_path=path.points)  # fmt: skip
        _check(scene_primitives(state), int(rng.integers(0, 2**40)))


def test_serialised_marker_array_of_odd_parts() -> None:
    """No parts; a part without points; names of every length mod 8; a sphere list (three scales)."""
    _check([], 0)
    parts = [Primitive("n" * i, kind, np.arange(3.0 * i).reshape(-1, 3), (0.1, 0.2, 0.3, 0.4), 0.01 * i)
             for i, kind in enumerate(("line_strip", "line_list", "sphere_list") * 3)]
    _check(parts, 123_456_789_012)


def test_joint_state_tf_writes_the_bytes_rosbags_writes() -> None:
    """The recorder's /tf from a joint state (read in place, written with CdrBuffer) is byte for byte the TFMessage
    that rosbags serialises from the same transforms (``tf_message_cdr`` of ``scene_transforms``)."""
    import crs_common.ros.conversions as rc
    from crs_pbvs.scene.tf import JointStateTf, scene_transforms, tf_message_cdr
    from crs_robot_sim.kinematics import JOINT_NAMES

    rng = np.random.default_rng(9)
    conv = JointStateTf(T_TOOL0_CAMERA, T_BASE_OBJECT)
    stamp = 0
    for _ in range(50):
        q = rng.uniform(JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1])
        stamp += int(rng.integers(1, 2**34))  # (stamps must not go back)
        item = conv(rc.joint_state_cdr(JOINT_NAMES, q, np.zeros(5), stamp))
        assert item is not None and item[0] == stamp
        assert item[1] == tf_message_cdr(scene_transforms(stamp, q, T_TOOL0_CAMERA, T_BASE_OBJECT))
