"""ros_conversions: message <-> array round trips and errors (no ROS context needed)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crs_common.ros import conversions as rc
from crs_common.se3 import make_T


def _random_T(rng: np.random.Generator):  # type: ignore[no-untyped-def]
    return make_T(Rotation.random(random_state=rng.integers(1 << 31)).as_matrix(), rng.normal(size=3))


def test_pose_round_trip_and_independent_quaternion() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        T_a_b = _random_T(rng)
        msg = rc.T_to_pose_stamped(T_a_b, 1_500_000_001, "base_link")
        assert msg.header.frame_id == "base_link"
        np.testing.assert_allclose(rc.pose_stamped_to_T(msg), T_a_b, atol=1e-12)
        # Independent reference for the quaternion: the rotation of a vector by q v q* equals R v.
        q = msg.pose.orientation
        w, x, y, z = q.w, q.x, q.y, q.z
        v = rng.normal(size=3)
        qv = np.array([0.0, *v])

        def mul(a, b):  # type: ignore[no-untyped-def]
            return np.array([
                a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
            ])

        rotated = mul(mul(np.array([w, x, y, z]), qv), np.array([w, -x, -y, -z]))[1:]
        np.testing.assert_allclose(rotated, T_a_b[:3, :3] @ v, atol=1e-12)


def test_bad_pose_messages_raise() -> None:
    msg = rc.T_to_pose_stamped(np.eye(4), 0, "x")
    msg.pose.orientation.w = 0.0
    with pytest.raises(rc.ConversionError, match="non-zero quaternion"):
        rc.pose_stamped_to_T(msg)
    msg.pose.orientation.w = 1.0
    msg.pose.position.x = float("nan")
    with pytest.raises(rc.ConversionError, match="finite"):
        rc.pose_stamped_to_T(msg)
    with pytest.raises(rc.ConversionError):
        rc.T_to_pose_msg(np.diag([1.0, 1.0, -1.0, 1.0]))  # a reflection is not a pose


def test_pose_fields_to_T_inverse_inverts_the_pose_message() -> None:
    # a serialised pose's fields -> inv(T_a_b): the rigid inverse of pose_fields_to_T to rounding, and the same
    # errors for the same bad fields
    from rclpy.serialization import serialize_message

    from crs_common.se3 import inverse

    rng = np.random.default_rng(7)
    for _ in range(50):
        T_a_b = _random_T(rng)
        _, position, quaternion = rc.pose_stamped_cdr_fields(serialize_message(rc.T_to_pose_stamped(T_a_b, 0, "a")))
        np.testing.assert_allclose(rc.pose_fields_to_T_inverse(position, quaternion),
                                   inverse(rc.pose_fields_to_T(position, quaternion)), rtol=0, atol=1e-14)  # fmt: skip
        np.testing.assert_allclose(rc.pose_fields_to_T_inverse(position, quaternion) @ T_a_b, np.eye(4), atol=1e-12)
    for position, quaternion, match in (((0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), "non-zero quaternion"),
                                        ((float("nan"), 0.0, 0.0), (0.0, 0.0, 0.0, 1.0), "finite")):  # fmt: skip
        for convert in (rc.pose_fields_to_T, rc.pose_fields_to_T_inverse):
            with pytest.raises(rc.ConversionError, match=match):
                convert(position, quaternion)


def test_stamps_are_exact_in_nanoseconds() -> None:
    for ns in (0, 1, 999_999_999, 1_000_000_000, 1_797_140_683_986_556_703):
        assert rc.stamp_to_ns(rc.ns_to_stamp(ns)) == ns
    assert rc.stamp_to_seconds(rc.seconds_to_stamp(12.345678901)) == pytest.approx(12.345678901, abs=1e-9)
    with pytest.raises(rc.ConversionError, match=">= 0"):
        rc.ns_to_stamp(-1)


def test_features_keep_the_point_index_and_nan() -> None:
    uv = np.array([[640.25, 512.5], [np.nan, np.nan], [1.0, 1023.75], [100.125, 3.0]])
    msg = rc.features_to_polygon(uv, 7, "camera_optical_frame")
    assert len(msg.polygon.points) == 4 and all(p.z == 0.0 for p in msg.polygon.points)
    back = rc.polygon_to_features(msg)
    np.testing.assert_array_equal(np.isnan(back), np.isnan(uv))
    np.testing.assert_allclose(back[~np.isnan(uv)], uv[~np.isnan(uv)], atol=1e-4)  # Point32 is float32
    msg.polygon.points[0].y = float("nan")  # half a NaN makes the whole row missing
    assert np.isnan(rc.polygon_to_features(msg)[0]).all()


def test_joint_state_and_commands() -> None:
    names = ("a", "b", "c")
    msg = rc.joint_state(names, [0.1, 0.2, 0.3], [1.0, 2.0, 3.0], 5)
    np.testing.assert_array_equal(rc.joint_positions(msg, ("c", "a")), [0.3, 0.1])
    with pytest.raises(rc.ConversionError, match="expected positions for joints"):
        rc.joint_positions(msg, ("a", "z"))
    cmd = rc.command_array([0.5, -0.5])
    np.testing.assert_array_equal(rc.command_values(cmd, 2), [0.5, -0.5])
    with pytest.raises(rc.ConversionError, match=r"expected shape \(5,\), got \(2,\)"):
        rc.command_values(cmd, 5)


def test_error_twist_and_diagnostics() -> None:
    e = np.array([0.1, -0.2, 0.3, 0.01, 0.02, -0.03])
    np.testing.assert_array_equal(rc.twist_to_error(rc.error_twist(e, 9, "tool0")), e)
    status = rc.diagnostic_status("n", rc.WARN, "m", {"x": 0.1 + 0.2, "k": 3})
    assert rc.diagnostic_values(status) == {"x": repr(0.1 + 0.2), "k": "3"}
    assert rc.diagnostic_array(11, [status]).header.stamp.nanosec == 11


def test_euler_covariance_maps_to_fixed_axis_rotations() -> None:
    # Finite differences: perturbing each Euler angle rotates by the column of E (the rotation vector of
    # R(angles + d) R(angles)^T / d), so a covariance with one unit variance per angle maps to E E^T.
    angles = np.array([0.4, -0.3, 1.1])
    R0 = Rotation.from_euler("ZYX", angles).as_matrix()
    T_a_b = make_T(R0, [0.1, 0.2, 0.3])
    h = 1e-7
    E = np.column_stack([
        Rotation.from_matrix(Rotation.from_euler("ZYX", angles + h * np.eye(3)[i]).as_matrix() @ R0.T).as_rotvec() / h
        for i in range(3)
    ])
    C = np.diag([1.0, 2.0, 3.0, 1.0, 1.0, 1.0])
    out = rc.covariance_euler_zyx_to_fixed_axes(C, T_a_b)
    np.testing.assert_allclose(out[:3, :3], C[:3, :3])
    np.testing.assert_allclose(out[3:, 3:], E @ E.T, atol=1e-6)


def test_serialized_without_stamp_drops_the_stamp_and_nothing_else() -> None:
    import struct

    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import CameraInfo

    from crs_common.ros.cdr_peek import CDR_STAMP, CdrPeekError, serialized_without_stamp

    def info(stamp_ns: int, frame: str, fx: float) -> bytes:
        msg = rc.camera_info_msg(_FIELDS, stamp_ns, frame)
        msg.k[0] = fx
        return bytes(serialize_message(msg))

    rng = np.random.default_rng(3)
    for frame in ("", "c", "camera_optical_frame", "x" * 13):
        stamps = [int(s) for s in rng.integers(0, (2**31 - 1) * 1_000_000_000, size=5)]  # int32 sec
        data = [info(s, frame, 800.0) for s in stamps]
        for s, d in zip(stamps, data, strict=True):  # the slice is the stamp, read independently with struct
            assert struct.unpack("<iI", d[CDR_STAMP]) == divmod(s, 1_000_000_000)
            key = serialized_without_stamp(d)
            assert len(key) == len(d) - 8 and key[:4] == d[:4] and key[4:] == d[12:]
            # the stamp put back (any stamp) gives a message equal to the one serialised
            back = deserialize_message(key[:4] + struct.pack("<iI", *divmod(s, 1_000_000_000)) + key[4:], CameraInfo)
            assert back == deserialize_message(d, CameraInfo)
        other = [info(stamps[0], frame, 800.5), info(stamps[0], frame + "_", 800.0)]  # content or frame changed
        assert not {serialized_without_stamp(d) for d in other} & {serialized_without_stamp(d) for d in data}
    with pytest.raises(CdrPeekError, match="expected at least 12 bytes, got 5"):
        serialized_without_stamp(b"\x00\x01\x00\x00\x07")


class _Fields:
    width, height, distortion_model = 640, 480, "plumb_bob"
    d = (0.0,) * 5
    k = (800.0, 0.0, 320.0, 0.0, 800.0, 240.0, 0.0, 0.0, 1.0)
    r = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    p = (800.0, 0.0, 320.0, 0.0, 0.0, 800.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0)


_FIELDS = _Fields()
