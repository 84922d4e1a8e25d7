"""The serialised-message conversions (``*_cdr``) against the message-object ones and two independent readers.

Every writer's bytes are read back by rclpy's deserialiser (what a subscriber does) and by rosbags' (which
rejects a byte too many or too few) and must equal, field by field and float by float (IEEE bits, NaN
included), the message the object builder of :mod:`crs_common.ros.conversions` makes from the same input.
The readers are checked the other way round: on rclpy's own serialisation (little endian) and rosbags'
big-endian one of random messages. Over random values, frame ids of every length mod 8 and several sizes.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.typesys import Stores, get_typestore
from sensor_msgs.msg import CameraInfo, JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

import crs_common.ros.conversions as rc
from crs_common.ros import cdr_peek, cdr_write
from crs_common.ros.testing import message_fields
from crs_common.se3 import euler_to_T

STORE = get_typestore(Stores.ROS2_JAZZY)
RNG = np.random.default_rng(12)
NAMES = ("waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll")


def _check(data: bytes, expected: Any, type_name: str) -> None:
    """``data`` read by rclpy and by rosbags equals ``expected`` (a message object, as a subscriber gets it: through
    rclpy's serialisation, which rounds float32 fields)."""
    assert isinstance(data, bytes)
    got = deserialize_message(data, type(expected))
    assert message_fields(got) == message_fields(deserialize_message(serialize_message(expected), type(expected)))
    via_rosbags = STORE.deserialize_cdr(data, type_name)  # raises on a size mismatch
    assert bytes(STORE.serialize_cdr(via_rosbags, type_name)) == data  # zero padding, nothing more or less


def _stamp() -> int:
    return int(RNG.integers(0, 2**31 - 1)) * 1_000_000_000 + int(RNG.integers(0, 10**9))


def _T() -> np.ndarray:
    return euler_to_T(np.concatenate([RNG.normal(size=3), RNG.uniform(-3, 3, size=3)]))


@pytest.mark.parametrize("frame_len", range(9))
def test_pose_stamped_matches_the_message_builder(frame_len: int) -> None:
    frame = "f" * frame_len
    for _ in range(5):
        T, ns = _T(), _stamp()
        _check(rc.T_to_pose_stamped_cdr(T, ns, frame), rc.T_to_pose_stamped(T, ns, frame),
               "geometry_msgs/msg/PoseStamped")


@pytest.mark.parametrize("frame_len", range(9))
def test_twist_and_polygon_match_the_message_builders(frame_len: int) -> None:
    frame = "c" * frame_len
    for n in (0, 1, 4, 8):
        error, ns = RNG.normal(size=6), _stamp()
        _check(rc.error_twist_cdr(error, ns, frame), rc.error_twist(error, ns, frame), "geometry_msgs/msg/TwistStamped")
        uv = RNG.uniform(-2000, 2000, size=(n, 2))
        uv[RNG.random(n) < 0.3] = np.nan
        _check(rc.features_to_polygon_cdr(uv, ns, frame), rc.features_to_polygon(uv, ns, frame),
               "geometry_msgs/msg/PolygonStamped")
        points = [(u, v, 0.0) for u, v in uv.tolist()]  # the pairs' writer: the general one's bytes, z = 0
        assert cdr_write.write_polygon_stamped_xy(ns, frame, uv.ravel().tolist()) == cdr_write.write_polygon_stamped(
            ns, frame, points)  # fmt: skip
    with pytest.raises(cdr_peek.CdrPeekError, match="pairs"):
        cdr_write.write_polygon_stamped_xy(0, frame, [1.0, 2.0, 3.0])
    with pytest.raises(cdr_peek.CdrPeekError, match="float32"):
        cdr_write.write_polygon_stamped_xy(0, frame, [1e300, 0.0])


def test_joint_state_and_command_match_the_message_builders() -> None:
    for names in (NAMES, ("a",), ("", "bc", "def", "ghij"), ()):
        for _ in range(5):
            n, ns = len(names), _stamp()
            q, qdot = RNG.normal(size=n), RNG.normal(size=n)
            _check(rc.joint_state_cdr(names, q, qdot, ns), rc.joint_state(names, q, qdot, ns),
                   "sensor_msgs/msg/JointState")
            _check(rc.command_array_cdr(q), rc.command_array(q), "std_msgs/msg/Float64MultiArray")
    # plain lists and tuples too (not only float64 vectors)
    _check(rc.command_array_cdr([1, 2.5, -3]), rc.command_array([1, 2.5, -3]), "std_msgs/msg/Float64MultiArray")


def test_builders_reject_what_the_message_builders_reject() -> None:
    T = _T()
    with pytest.raises(rc.ConversionError, match="stamp"):
        rc.T_to_pose_stamped_cdr(T, -1, "f")
    bad = T.copy()
    bad[0, 0] = 2.0
    with pytest.raises(rc.ConversionError, match="orthonormal"):
        rc.T_to_pose_stamped_cdr(bad, 0, "f")
    with pytest.raises(rc.ConversionError, match=r"joint positions \(rad\): expected shape \(5,\)"):
        rc.joint_state_cdr(NAMES, np.zeros(4), np.zeros(5), 0)
    with pytest.raises(rc.ConversionError, match=r"joint velocities.*finite"):
        rc.joint_state_cdr(NAMES, np.zeros(5), np.array([0, 0, np.nan, 0, 0.0]), 0)
    with pytest.raises(rc.ConversionError, match="finite"):
        rc.command_array_cdr([0.0, np.inf])
    with pytest.raises(rc.ConversionError, match="finite"):
        rc.error_twist_cdr([0.0, 0, 0, 0, 0, np.nan], 0, "tool0")
    with pytest.raises(rc.ConversionError, match="infinity"):
        rc.features_to_polygon_cdr([[0.0, np.inf]], 0, "c")


def _rosbags(msg: Any) -> Any:
    """The rosbags message of an rclpy one (field by field, from the message's own field table)."""
    if not hasattr(msg, "get_fields_and_field_types"):
        if isinstance(msg, list) and msg and hasattr(msg[0], "get_fields_and_field_types"):
            return [_rosbags(v) for v in msg]
        if hasattr(msg, "typecode"):  # array.array of a primitive sequence
            return np.array(msg, dtype={"d": np.float64, "f": np.float32, "I": np.uint32}[msg.typecode])
        return msg
    module, name = type(msg).__module__.split(".")[0], type(msg).__name__
    cls = STORE.types[f"{module}/msg/{name}"]
    return cls(**{field: _rosbags(getattr(msg, field)) for field in msg.get_fields_and_field_types()})


def _big_endian(msg: Any, type_name: str) -> bytes:
    """``msg`` serialised big endian by rosbags (an independent writer and byte order)."""
    return bytes(STORE.serialize_cdr(_rosbags(msg), type_name, little_endian=False))


def test_readers_match_deserialisation_in_both_byte_orders() -> None:
    for n in (0, 1, 5, 7):
        names = [f"j{i}" * (i + 1) for i in range(n)]
        for _ in range(4):
            msg = JointState(name=names, position=RNG.normal(size=n).tolist(), velocity=RNG.normal(size=n).tolist(),
                             effort=RNG.normal(size=int(RNG.integers(0, 3))).tolist())
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(_stamp(), 1_000_000_000)
            msg.header.frame_id = "x" * int(RNG.integers(0, 9))
            expected = cdr_peek.JointStateFields(rc.stamp_to_ns(msg.header.stamp), tuple(msg.name),
                                                 tuple(msg.position), tuple(msg.velocity))
            for data in (bytes(serialize_message(msg)), _big_endian(msg, "sensor_msgs/msg/JointState")):
                assert rc.joint_state_fields(data) == expected
                if n == 5:
                    assert rc.joint_positions(rc.joint_state_fields(data), names).tolist() == list(msg.position)

            command = Float64MultiArray(data=RNG.normal(size=n).tolist())
            command.layout.data_offset = int(RNG.integers(0, 9))
            command.layout.dim = [MultiArrayDimension(label="l" * i, size=i, stride=2 * i) for i in range(n % 3)]
            for data in (bytes(serialize_message(command)), _big_endian(command, "std_msgs/msg/Float64MultiArray")):
                assert cdr_peek.float64_multi_array(data) == tuple(command.data)
                if n == 5:
                    assert rc.command_cdr_values(data, 5).tolist() == list(command.data)

            polygon = rc.features_to_polygon(RNG.uniform(0, 1000, size=(n, 2)), _stamp(), "p" * n)
            polygon.polygon.points[:1] = [type(polygon.polygon.points[0])(x=1.5, y=float("nan"), z=3.0)] if n else []
            polygon = deserialize_message(serialize_message(polygon), PolygonStamped)  # float32 as a subscriber has it
            for data in (bytes(serialize_message(polygon)), _big_endian(polygon, "geometry_msgs/msg/PolygonStamped")):
                stamp, uv = rc.polygon_cdr_to_features(data)
                assert stamp == rc.stamp_to_ns(polygon.header.stamp)
                assert message_fields(uv) == message_fields(rc.polygon_to_features(polygon))


def test_readers_round_trip_the_writers() -> None:
    T, ns = _T(), _stamp()
    stamp, T_back = rc.pose_stamped_cdr_to_T(rc.T_to_pose_stamped_cdr(T, ns, "base_link"))
    assert stamp == ns
    np.testing.assert_allclose(T_back, T, atol=1e-12)
    fields = rc.joint_state_fields(rc.joint_state_cdr(NAMES, np.arange(5.0), -np.arange(5.0), ns))
    assert fields == (ns, NAMES, tuple(np.arange(5.0)), tuple(-np.arange(5.0)))
    assert rc.command_cdr_values(rc.command_array_cdr(np.arange(5.0)), 5).tolist() == list(np.arange(5.0))


def test_malformed_bytes_raise_conversion_errors() -> None:
    data = rc.joint_state_cdr(NAMES, np.zeros(5), np.zeros(5), 7)
    for cut in (3, 10, 20, len(data) - 9):
        with pytest.raises(rc.ConversionError, match="serialised message"):
            rc.joint_state_fields(data[:cut])
    with pytest.raises(rc.ConversionError, match="serialised message"):
        rc.pose_stamped_cdr_to_T(b"\x07\x07" + rc.T_to_pose_stamped_cdr(np.eye(4), 0, "f")[2:])
    with pytest.raises(rc.ConversionError, match="serialised message"):
        rc.command_cdr_values(rc.command_array_cdr(np.zeros(5))[:-8], 5)
    with pytest.raises(rc.ConversionError, match=r"expected shape \(5,\)"):
        rc.command_cdr_values(rc.command_array_cdr(np.zeros(4)), 5)
    with pytest.raises(rc.ConversionError, match="serialised message"):
        rc.polygon_cdr_fields(rc.features_to_polygon_cdr(np.zeros((8, 2)), 0, "c")[:-1])


def test_with_stamp_sets_only_the_stamp() -> None:
    info = CameraInfo(width=1280, height=1024, distortion_model="plumb_bob", d=[0.0] * 5)
    info.header.frame_id = "camera_optical_frame"
    data = bytes(serialize_message(info))
    for ns in (0, 1, _stamp()):
        restamped = deserialize_message(cdr_write.with_stamp(data, ns), CameraInfo)
        info.header.stamp.sec, info.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        assert message_fields(restamped) == message_fields(info)
    with pytest.raises(cdr_peek.CdrPeekError, match="encapsulation"):
        cdr_write.with_stamp(b"\x09\x09\x00\x00" + data[4:], 0)


def test_message_types_of_the_builders() -> None:
    """The byte builders are the serialised forms of the types the interface table names."""
    ns, T = _stamp(), _T()
    pairs = [
        (rc.T_to_pose_stamped_cdr(T, ns, "a"), PoseStamped),
        (rc.error_twist_cdr(np.zeros(6), ns, "a"), TwistStamped),
        (rc.features_to_polygon_cdr(np.zeros((8, 2)), ns, "a"), PolygonStamped),
        (rc.joint_state_cdr(NAMES, np.zeros(5), np.zeros(5), ns), JointState),
        (rc.command_array_cdr(np.zeros(5)), Float64MultiArray),
    ]
    for data, msg_type in pairs:
        assert isinstance(deserialize_message(data, msg_type), msg_type)


def test_camera_info_matches_the_message_builder() -> None:
    class Fields:
        width, height, distortion_model = 1280, 1024, "plumb_bob"
        d: tuple[float, ...] = (0.0, 0.1, -0.2, 0.0, 0.003)
        k = RNG.normal(size=9)
        r = np.eye(3).reshape(-1)
        p = RNG.normal(size=12)

    for frame_len in range(9):
        ns = _stamp()
        frame = "o" * frame_len
        expected = rc.camera_info_msg(Fields, ns, frame)
        _check(rc.camera_info_cdr(Fields, ns, frame), expected, "sensor_msgs/msg/CameraInfo")
    Fields.d = ()
    _check(rc.camera_info_cdr(Fields, 5, "c"), rc.camera_info_msg(Fields, 5, "c"), "sensor_msgs/msg/CameraInfo")
    Fields.p = np.zeros(11)
    with pytest.raises(rc.ConversionError, match="CameraInfo p"):
        rc.camera_info_cdr(Fields, 5, "c")


def test_features_from_bytes_are_a_contiguous_float64_array() -> None:
    """OpenCV's solvePnP takes (N,2) points only from a contiguous array, as polygon_to_features returns it."""
    _, uv = rc.polygon_cdr_to_features(rc.features_to_polygon_cdr(RNG.uniform(0, 100, size=(8, 2)), 0, "c"))
    assert uv.shape == (8, 2) and uv.dtype == np.float64 and uv.flags.c_contiguous


def test_diagnostic_array_matches_the_message_builders() -> None:
    values = {"estimator": "posit", "n_points": 8, "reprojection_rms_px": 0.1 + 0.2, "flagged": False, "q": [1.0, 2.5],
              "nan": float("nan"), "": ""}
    for level in (rc.OK, rc.WARN, rc.ERROR, rc.STALE):
        for name_len in range(9):
            ns, name = _stamp(), "n" * name_len
            expected = rc.diagnostic_array(ns, [rc.diagnostic_status(name, level, "m" * (name_len % 3), values, "hw")])
            data = rc.diagnostic_array_cdr(ns, name, level, "m" * (name_len % 3), values, "hw")
            _check(data, expected, "diagnostic_msgs/msg/DiagnosticArray")
            assert cdr_peek.diagnostic_levels(data) == (ns, [(name, level[0])])
    _check(rc.diagnostic_array_cdr(0, "x", rc.OK, ""), rc.diagnostic_array(0, [rc.diagnostic_status("x", rc.OK, "")]),
           "diagnostic_msgs/msg/DiagnosticArray")
    with pytest.raises(rc.ConversionError, match="diagnostic level"):
        rc.diagnostic_array_cdr(0, "x", 0, "")  # type: ignore[arg-type]


def test_joint_state_reader_after_other_names_and_byte_orders() -> None:
    """The reader's shortcut for the names of the previous message never returns another message's names."""
    messages = []
    for names in (NAMES, NAMES[:4], ("waist", "shoulder", "elbow", "wrist_pitch", "wrist_rolL"), NAMES, ()):
        msg = JointState(name=list(names), position=[float(i) for i in range(len(names))],
                         velocity=[-float(i) for i in range(len(names))])
        messages += [(bytes(serialize_message(msg)), msg), (_big_endian(msg, "sensor_msgs/msg/JointState"), msg)]
    for _ in range(3):
        for data, msg in messages:
            fields = rc.joint_state_fields(data)
            assert fields.name == tuple(msg.name) and fields.position == tuple(msg.position)
            assert rc.joint_state_fields(memoryview(data)) == fields


def test_polygon_writer_checks_a_float64_array_as_any_other_input() -> None:
    """The float64 (N, 2) array (checked on its Python floats) and a list of the same values give the same bytes;
    an infinity anywhere in the array is rejected as in a list, NaN is not."""
    for n in (1, 8):
        uv = RNG.uniform(-2000, 2000, size=(n, 2))
        uv[RNG.random(n) < 0.3, int(RNG.integers(2))] = np.nan
        assert rc.features_to_polygon_cdr(uv, 7, "c") == rc.features_to_polygon_cdr(uv.tolist(), 7, "c")
        for j in range(2 * n):
            for inf in (np.inf, -np.inf):
                bad = uv.copy()
                bad.reshape(-1)[j] = inf
                with pytest.raises(rc.ConversionError, match="infinity"):
                    rc.features_to_polygon_cdr(bad, 0, "c")
    with pytest.raises(rc.ConversionError, match=r"expected shape \(N, 2\)"):
        rc.features_to_polygon_cdr(np.zeros((8, 3)), 0, "c")


def test_features_from_coordinates_equal_the_message_reader() -> None:
    """coords_to_features (its shortcut for all-finite coordinates and its general path) against
    polygon_to_features on the deserialised message, float by float; infinity rejected; a fresh writable array."""
    for n in (0, 1, 4, 8):
        for hidden in (0.0, 0.3):
            uv = RNG.uniform(-2000, 2000, size=(n, 2))
            uv[RNG.random(n) < hidden, int(RNG.integers(2))] = np.nan
            data = rc.features_to_polygon_cdr(uv, 3, "c")
            _, coords = rc.polygon_cdr_fields(data)
            got = rc.coords_to_features(coords)
            expected = rc.polygon_to_features(deserialize_message(data, PolygonStamped))
            assert got.shape == (n, 2) and got.dtype == np.float64 and got.flags.c_contiguous and got.flags.writeable
            assert got.tobytes() == expected.tobytes()  # IEEE bits, NaN rows included
            assert rc.coords_to_features(list(coords)).tobytes() == expected.tobytes()
    coords = tuple(float(v) for v in RNG.uniform(0, 100, size=24))
    for j in range(24):
        if j % 3 == 2:
            continue  # z is not read
        for inf in (np.inf, -np.inf):
            with pytest.raises(rc.ConversionError, match="infinity"):
                rc.coords_to_features((*coords[:j], inf, *coords[j + 1 :]))


def test_joint_positions_of_a_serialised_state_are_checked() -> None:
    """The graph's own order read as it is, NaN or infinity rejected (any order), other orders re-indexed."""
    q = RNG.normal(size=5)
    fields = rc.joint_state_fields(rc.joint_state_cdr(NAMES, q, np.zeros(5), 1))
    got = rc.joint_positions(fields, NAMES)
    assert got.dtype == np.float64 and got.tobytes() == q.tobytes()
    np.testing.assert_array_equal(rc.joint_positions(fields, NAMES[::-1]), q[::-1])
    for bad in (np.nan, np.inf, -np.inf):
        for j in range(5):
            qb = q.copy()
            qb[j] = bad
            with pytest.raises(rc.ConversionError, match="joint positions"):
                rc.joint_positions(fields._replace(position=tuple(qb.tolist())), NAMES)
