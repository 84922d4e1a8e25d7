"""A few fields of raw CDR messages read in place, without deserialising the whole message.

For the paths that take every message of the graph raw (the monitor, the recorder's ``/tf``) and need only a
stamp, a pose or the names and levels of diagnostic statuses, and for the nodes' inputs on the image ->
estimate -> command chain (a pose, the features, the joint positions: deserialising one of these into rclpy's
Python message objects costs 65-115 us, reading it here 5-10 us): ``struct`` at the offsets of the CDR layout
(XCDR1, the 4-byte encapsulation header first, then every primitive aligned to its size relative to the
end of that header; little or big endian as the header says). ``test_cdr_peek`` checks each reader against
``rclpy`` deserialisation. Malformed bytes raise :class:`CdrPeekError`.
"""

from __future__ import annotations

import struct

import numpy as np

from crs_common.se3 import T_from_position_quaternion
from crs_common.validation import CrsValueError, FloatArray

_ORIGIN = 4  # alignment is counted from the end of the encapsulation header
_ENDIAN = {b"\x00\x00": ">", b"\x00\x01": "<"}
_HEADER = {e: struct.Struct(e + "iI") for e in _ENDIAN.values()}
_U32 = {e: struct.Struct(e + "I") for e in _ENDIAN.values()}
_POSE = {e: struct.Struct(e + "7d") for e in _ENDIAN.values()}
_FLOAT32 = {e: np.dtype(e + "f4") for e in _ENDIAN.values()}
_FLOAT64 = {e: np.dtype(e + "f8") for e in _ENDIAN.values()}


class CdrPeekError(CrsValueError):
    """Bytes that are not the CDR of the expected message type."""


def _endian(data: bytes | memoryview) -> str:
    e = _ENDIAN.get(bytes(data[:2]))
    if e is None:
        raise CdrPeekError(f"CDR: expected an encapsulation header 00 00 or 00 01, got {bytes(data[:2]).hex()}")
    return e


def _align(offset: int, size: int) -> int:
    return offset + (-(offset - _ORIGIN) % size)


def _string(data: bytes | memoryview, offset: int, e: str) -> tuple[str, int]:
    """(string, offset after it) of the CDR string at ``offset`` (uint32 length with the NUL, bytes)."""
    offset = _align(offset, 4)
    (n,) = _U32[e].unpack_from(data, offset)
    start = offset + 4
    if n == 0 or start + n > len(data):
        raise CdrPeekError(f"CDR: string of {n} bytes at offset {offset} does not fit {len(data)} bytes")
    return bytes(data[start : start + n - 1]).decode(), start + n


#: In a serialised (CDR) message that begins with a ``std_msgs/Header``: the bytes of ``header.stamp``, after the
#: 4-byte encapsulation header (int32 sec, uint32 nanosec), followed by ``frame_id`` and the rest of the message.
CDR_STAMP = slice(_ORIGIN, _ORIGIN + 8)


def serialized_without_stamp(data: bytes) -> bytes:
    """The serialised message ``data`` (CDR, beginning with a Header) without its stamp bytes. Two messages with
    equal results have the same encapsulation, frame id and content (they differ at most in their stamp); the
    converse holds only where the serialiser writes the same padding bytes, so use it to skip work, never to
    tell messages apart."""
    if len(data) < CDR_STAMP.stop:
        raise CdrPeekError(f"serialised message: expected at least {CDR_STAMP.stop} bytes, got {len(data)}")
    return data[: CDR_STAMP.start] + data[CDR_STAMP.stop :]


def header_stamp_ns(data: bytes | memoryview) -> int:
    """``header.stamp`` in ns of a message whose first field is a ``std_msgs/Header``."""
    e = _endian(data)
    try:
        sec, nanosec = _HEADER[e].unpack_from(data, _ORIGIN)
    except struct.error as exc:
        raise CdrPeekError(f"CDR: expected a header stamp, got {len(data)} bytes") from exc
    return sec * 1_000_000_000 + nanosec


def pose_stamped(data: bytes | memoryview) -> tuple[int, tuple[float, float, float], tuple[float, float, float, float]]:
    """(stamp ns, position (x, y, z), orientation (x, y, z, w)) of a ``geometry_msgs/PoseStamped``."""
    e = _endian(data)
    try:
        sec, nanosec = _HEADER[e].unpack_from(data, _ORIGIN)
        _, offset = _string(data, _ORIGIN + 8, e)
        px, py, pz, qx, qy, qz, qw = _POSE[e].unpack_from(data, _align(offset, 8))
    except struct.error as exc:
        raise CdrPeekError(f"CDR: expected a geometry_msgs/PoseStamped, got {len(data)} bytes") from exc
    return sec * 1_000_000_000 + nanosec, (px, py, pz), (qx, qy, qz, qw)


def diagnostic_levels(data: bytes | memoryview) -> tuple[int, list[tuple[str, int]]]:
    """(stamp ns, [(status name, level), ...]) of a ``diagnostic_msgs/DiagnosticArray``."""
    e = _endian(data)
    u32 = _U32[e]
    try:
        sec, nanosec = _HEADER[e].unpack_from(data, _ORIGIN)
        _, offset = _string(data, _ORIGIN + 8, e)
        offset = _align(offset, 4)
        (count,) = u32.unpack_from(data, offset)
        offset += 4
        statuses = []
        for _ in range(count):
            if offset >= len(data):
                raise CdrPeekError(f"CDR: {count} diagnostic statuses do not fit {len(data)} bytes")
            level = data[offset]
            name, offset = _string(data, offset + 1, e)
            _, offset = _string(data, offset, e)  # message
            _, offset = _string(data, offset, e)  # hardware_id
            offset = _align(offset, 4)
            (n_values,) = u32.unpack_from(data, offset)
            offset += 4
            for _ in range(n_values):
                _, offset = _string(data, offset, e)  # key
                _, offset = _string(data, offset, e)  # value
            statuses.append((name, int(level)))
    except struct.error as exc:
        raise CdrPeekError(f"CDR: expected a diagnostic_msgs/DiagnosticArray, got {len(data)} bytes") from exc
    return sec * 1_000_000_000 + nanosec, statuses


def pose_stamped_T(data: bytes | memoryview) -> tuple[int, FloatArray]:
    """(stamp ns, ``T_a_b`` (4,4)) of a ``geometry_msgs/PoseStamped`` (a = its frame id): the rotation of the
    normalised quaternion (:func:`crs_common.se3.T_from_position_quaternion`, which raises a ``ValueError``
    subclass for a NaN or a zero quaternion)."""
    stamp, position, quaternion = pose_stamped(data)
    return stamp, T_from_position_quaternion(position, quaternion)


def _sequence(data: bytes | memoryview, offset: int, e: str, itemsize: int, alignment: int) -> tuple[int, int, int]:
    """(count, offset of the first item, offset after the last) of the CDR sequence at ``offset`` of items of
    ``itemsize`` bytes whose first field is aligned to ``alignment``."""
    offset = _align(offset, 4)
    (n,) = _U32[e].unpack_from(data, offset)
    start = _align(offset + 4, alignment) if n else offset + 4
    end = start + n * itemsize
    if end > len(data):
        raise CdrPeekError(f"CDR: sequence of {n} items at offset {offset} does not fit {len(data)} bytes")
    return n, start, end


def polygon_points(data: bytes | memoryview) -> tuple[int, FloatArray]:
    """(stamp ns, the points (N,3) as float64) of a ``geometry_msgs/PolygonStamped`` (Point32: float32 x, y, z)."""
    e = _endian(data)
    try:
        sec, nanosec = _HEADER[e].unpack_from(data, _ORIGIN)
        _, offset = _string(data, _ORIGIN + 8, e)
        n, start, _ = _sequence(data, offset, e, 12, 4)
    except struct.error as exc:
        raise CdrPeekError(f"CDR: expected a geometry_msgs/PolygonStamped, got {len(data)} bytes") from exc
    points = np.frombuffer(data, dtype=_FLOAT32[e], count=3 * n, offset=start).reshape(n, 3)
    return sec * 1_000_000_000 + nanosec, points.astype(np.float64)


def joint_state(data: bytes | memoryview) -> tuple[int, tuple[str, ...], FloatArray]:
    """(stamp ns, joint names, positions (float64)) of a ``sensor_msgs/JointState`` (velocities and efforts are
    not read)."""
    e = _endian(data)
    try:
        sec, nanosec = _HEADER[e].unpack_from(data, _ORIGIN)
        _, offset = _string(data, _ORIGIN + 8, e)
        offset = _align(offset, 4)
        (count,) = _U32[e].unpack_from(data, offset)
        offset += 4
        names = []
        for _ in range(count):
            name, offset = _string(data, offset, e)
            names.append(name)
        n, start, _ = _sequence(data, offset, e, 8, 8)
    except struct.error as exc:
        raise CdrPeekError(f"CDR: expected a sensor_msgs/JointState, got {len(data)} bytes") from exc
    positions = np.frombuffer(data, dtype=_FLOAT64[e], count=n, offset=start).astype(np.float64)
    return sec * 1_000_000_000 + nanosec, tuple(names), positions
