"""The in-place CDR readers against full deserialisation: rclpy's serialiser (little endian) and rosbags'
(both byte orders), over random stamps, frame ids of every length mod 8 and diagnostic arrays of several
statuses with values; truncated or foreign bytes raise."""

from __future__ import annotations

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import JointState

from crs_common.ros.cdr_peek import CdrPeekError, diagnostic_levels, header_stamp_ns, pose_stamped
from crs_pbvs.bag.cdr import serialize
from crs_pbvs.bag.reader import message_class

STORE = get_typestore(Stores.ROS2_JAZZY)
RNG = np.random.default_rng(3)


def _stamp(msg: object, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)  # type: ignore[attr-defined]


def _big_endian(data: bytes, type_name: str) -> bytes:
    """The same message as rosbags serialises it big endian (rclpy's bytes carry stray trailing bytes, which
    rosbags' deserialiser rejects: the message is re-encoded by ``crs_pbvs.bag.cdr`` first)."""
    exact = serialize(deserialize_message(data, message_class(type_name)), type_name)
    return bytes(STORE.serialize_cdr(STORE.deserialize_cdr(exact, type_name), type_name, little_endian=False))


@pytest.mark.parametrize("frame_len", range(9))
def test_pose_stamped_matches_deserialisation(frame_len: int) -> None:
    for _ in range(5):
        msg = PoseStamped()
        ns = int(RNG.integers(0, 2**31 - 1)) * 1_000_000_000 + int(RNG.integers(0, 10**9))
        _stamp(msg, ns)
        msg.header.frame_id = "f" * frame_len
        p, o = msg.pose.position, msg.pose.orientation
        p.x, p.y, p.z, o.x, o.y, o.z, o.w = (float(v) for v in RNG.normal(size=7))
        data = bytes(serialize_message(msg))
        ref = deserialize_message(data, PoseStamped)
        expected = (ns, (ref.pose.position.x, ref.pose.position.y, ref.pose.position.z),
                    (ref.pose.orientation.x, ref.pose.orientation.y, ref.pose.orientation.z, ref.pose.orientation.w))
        assert pose_stamped(data) == expected
        assert pose_stamped(_big_endian(data, "geometry_msgs/msg/PoseStamped")) == expected
        assert header_stamp_ns(data) == ns


def test_header_stamp_of_a_joint_state() -> None:
    msg = JointState()
    _stamp(msg, 12_345_678_901)
    msg.name, msg.position = ["a", "bb"], [1.0, 2.0]
    data = bytes(serialize_message(msg))
    assert header_stamp_ns(data) == 12_345_678_901
    assert header_stamp_ns(_big_endian(data, "sensor_msgs/msg/JointState")) == 12_345_678_901


def test_diagnostic_levels_match_deserialisation() -> None:
    levels = [DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE]
    for n_status in range(4):
        msg = DiagnosticArray()
        _stamp(msg, 7_000_000_003)
        msg.header.frame_id = "x" * n_status
        for i in range(n_status):
            status = DiagnosticStatus(level=levels[i % 4], name="n" * (i + 1) + "_node", message="m" * (2 * i),
                                      hardware_id="h" * i)
            status.values = [KeyValue(key="k" * (j + 1), value="v" * (3 * j)) for j in range(i + 1)]
            msg.status.append(status)
        data = bytes(serialize_message(msg))
        ref = deserialize_message(data, DiagnosticArray)
        expected = (7_000_000_003, [(s.name, s.level[0]) for s in ref.status])
        assert diagnostic_levels(data) == expected
        assert diagnostic_levels(_big_endian(data, "diagnostic_msgs/msg/DiagnosticArray")) == expected


def test_bad_bytes_raise() -> None:
    msg = PoseStamped()
    msg.header.frame_id = "camera_optical_frame"
    data = bytes(serialize_message(msg))
    with pytest.raises(CdrPeekError, match="PoseStamped"):
        pose_stamped(data[:40])
    with pytest.raises(CdrPeekError, match="encapsulation"):
        header_stamp_ns(b"\x07\x07" + data[2:])
    with pytest.raises(CdrPeekError, match="does not fit"):
        diagnostic_levels(data[:4] + data[4:12] + b"\xff\x00\x00\x00")
