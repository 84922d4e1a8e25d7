"""The chain's raw input readers (``crs_common.ros.raw_inputs``) against the message conversions of the same
messages as a subscription receives them, serialised by rclpy (little endian) and by rosbags (big endian), over
random values, frame ids of every length mod 8 and the inputs the fast path leaves to the conversion (NaN,
infinity, a zero quaternion, joints in another order or missing), which must give the conversion's result or
its error."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore

import crs_common.ros.conversions as rc
from crs_common.ros import raw_inputs
from crs_common.se3 import euler_to_T

RNG = np.random.default_rng(12)
NAMES = ("waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll")
STORE = get_typestore(Stores.ROS2_JAZZY)


def _stamp() -> int:
    return int(RNG.integers(0, 2**31 - 1)) * 1_000_000_000 + int(RNG.integers(0, 10**9))


def _big_endian(msg: object, type_name: str) -> bytes:
    """``msg`` serialised big endian by rosbags (from its fields, via rosbags' own little-endian reading of
    rclpy's bytes trimmed to the message)."""
    little = serialize_message(msg)
    for end in range(len(little), 3, -1):  # rclpy's buffer carries stray trailing bytes: the exact message first
        try:
            value = STORE.deserialize_cdr(little[:end], type_name)
            break
        except Exception:  # the wrong lengths raise, the right one does not
            continue
    return bytes(STORE.serialize_cdr(value, type_name, little_endian=False))


@pytest.mark.parametrize("frame_len", range(9))
def test_pose_matches_the_conversion(frame_len: int) -> None:
    for _ in range(5):
        T = euler_to_T(np.concatenate([RNG.normal(size=3), RNG.uniform(-3, 3, size=3)]))
        stamp = _stamp()
        msg = rc.T_to_pose_stamped(T, stamp, "f" * frame_len)
        msg.pose.orientation.w *= 1.0 + RNG.uniform()  # not unit: normalised on both paths
        expected = rc.pose_stamped_to_T(msg)
        for data in (serialize_message(msg), _big_endian(msg, "geometry_msgs/msg/PoseStamped")):
            got_stamp, got = raw_inputs.pose_stamped_T(data)
            assert got_stamp == stamp
            np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("bad", ["nan", "zero"])
def test_a_bad_pose_raises_the_conversion_error(bad: str) -> None:
    msg = rc.T_to_pose_stamped(np.eye(4), 5, "camera_optical_frame")
    if bad == "nan":
        msg.pose.position.y = float("nan")
    else:
        msg.pose.orientation.x = msg.pose.orientation.y = msg.pose.orientation.z = msg.pose.orientation.w = 0.0
    with pytest.raises(rc.ConversionError) as expected:
        rc.pose_stamped_to_T(msg)
    with pytest.raises(rc.ConversionError) as got:
        raw_inputs.pose_stamped_T(serialize_message(msg))
    assert str(got.value) == str(expected.value)


@pytest.mark.parametrize("frame_len", range(9))
def test_features_match_the_conversion(frame_len: int) -> None:
    for n in (0, 1, 4, 8, 13):
        uv = RNG.uniform(-100, 1400, size=(n, 2))
        uv[RNG.uniform(size=n) < 0.3] = np.nan
        if n:
            uv[0, 1] = np.nan  # one NaN coordinate makes the row NaN
        msg = rc.features_to_polygon(uv, _stamp(), "c" * frame_len)
        msg.polygon.points = [type(p)(x=p.x, y=p.y, z=float(RNG.normal())) for p in msg.polygon.points]
        expected = rc.polygon_to_features(deserialize_message(serialize_message(msg), type(msg)))  # float32 on the wire
        for data in (serialize_message(msg), _big_endian(msg, "geometry_msgs/msg/PolygonStamped")):
            stamp, got = raw_inputs.polygon_features(data)
            assert stamp == rc.stamp_to_ns(msg.header.stamp)
            assert got.shape == expected.shape and got.dtype == np.float64
            np.testing.assert_array_equal(got, expected)


def test_infinite_features_raise_the_conversion_error() -> None:
    msg = rc.features_to_polygon(np.array([[1.0, 2.0], [4.0, 3.0]]), 5, "camera_optical_frame")
    msg.polygon.points[1].x = float("inf")  # a foreign publisher's (ours refuses to build it)
    with pytest.raises(rc.ConversionError) as expected:
        rc.polygon_to_features(msg)
    with pytest.raises(rc.ConversionError) as got:
        raw_inputs.polygon_features(serialize_message(msg))
    assert str(got.value) == str(expected.value)


@pytest.mark.parametrize("frame_len", range(9))
def test_joint_positions_match_the_conversion(frame_len: int) -> None:
    for order in (NAMES, NAMES[::-1], NAMES[1:] + NAMES[:1]):
        q = RNG.uniform(-3, 3, size=5)
        msg = rc.joint_state(order, q, RNG.normal(size=5), _stamp())
        msg.header.frame_id = "j" * frame_len
        expected = rc.joint_positions(msg, NAMES)
        for data in (serialize_message(msg), _big_endian(msg, "sensor_msgs/msg/JointState")):
            stamp, got = raw_inputs.joint_positions(data, NAMES)
            assert stamp == rc.stamp_to_ns(msg.header.stamp)
            np.testing.assert_array_equal(got, expected)


@pytest.mark.parametrize("fault", ["missing", "nan"])
def test_bad_joint_states_raise_the_conversion_error(fault: str) -> None:
    names = NAMES[:4] if fault == "missing" else NAMES
    q = np.zeros(len(names))
    msg = rc.joint_state(names, q, q, 5)
    if fault == "nan":
        msg.position = [0.0, float("nan"), 0.0, 0.0, 0.0]
    with pytest.raises(rc.ConversionError) as expected:
        rc.joint_positions(msg, NAMES)
    with pytest.raises(rc.ConversionError) as got:
        raw_inputs.joint_positions(serialize_message(msg), NAMES)
    assert str(got.value) == str(expected.value)
