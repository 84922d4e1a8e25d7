"""A few fields of raw CDR messages read in place, without deserialising the whole message.

For the paths that take messages raw and need only some fields: the monitor and the recorder's ``/tf`` (a stamp,
a pose, the names and levels of diagnostic statuses), and the graph's nodes, whose hot subscriptions are raw
(poses, joint states, commands, features; through the ``*_cdr`` conversions of :mod:`.conversions`, which add the
checks): ``struct`` at the offsets of the CDR layout (XCDR1, the 4-byte encapsulation header first, then every
primitive aligned to its size relative to the end of that header; little or big endian as the header says).
``test_cdr_peek`` and ``test_cdr_write`` check each reader against ``rclpy`` deserialisation and rosbags'
big-endian serialisation. Malformed bytes raise :class:`CdrPeekError`. :mod:`.cdr_write` writes the same layout.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from crs_common.validation import CrsValueError

_ORIGIN = 4  # alignment is counted from the end of the encapsulation header
_ENDIAN = {b"\x00\x00": ">", b"\x00\x01": "<"}
_HEADER = {e: struct.Struct(e + "iI") for e in _ENDIAN.values()}
_U32 = {e: struct.Struct(e + "I") for e in _ENDIAN.values()}
_POSE = {e: struct.Struct(e + "7d") for e in _ENDIAN.values()}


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
    offset += -(offset - _ORIGIN) % 4  # (_align inlined: this runs for every string of every message read)
    (n,) = _U32[e].unpack_from(data, offset)
    start = offset + 4
    end = start + n
    if n == 0 or end > len(data):
        raise CdrPeekError(f"CDR: string of {n} bytes at offset {offset} does not fit {len(data)} bytes")
    return str(data[start : end - 1], "utf-8"), end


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


class JointStateFields(NamedTuple):
    """The fields of a ``sensor_msgs/JointState`` read by :func:`peek_joint_state` (named as the message's)."""

    stamp_ns: int
    name: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]


def _doubles(data: bytes | memoryview, offset: int, e: str) -> tuple[tuple[float, ...], int]:
    """(values, offset after them) of the CDR ``float64[]`` at ``offset``."""
    offset = _align(offset, 4)
    (n,) = _U32[e].unpack_from(data, offset)
    offset += 4
    if n == 0:
        return (), offset
    offset = _align(offset, 8)
    if offset + 8 * n > len(data):
        raise CdrPeekError(f"CDR: {n} float64 at offset {offset} do not fit {len(data)} bytes")
    return struct.unpack_from(f"{e}{n}d", data, offset), offset + 8 * n


#: (encapsulation, the bytes from the frame id to the end of the names, the names) of the last joint state read
_last_joint_names: tuple[bytes, bytes, tuple[str, ...]] = (b"", b"", ())


def peek_joint_state(data: bytes | memoryview) -> JointStateFields:
    """Stamp, names, positions and velocities of a ``sensor_msgs/JointState`` (the effort is not read).

    A publisher sends the same frame id and names every time: when the bytes from the frame id to the end of the
    names are those of the last message read (same byte order), its names are taken without reading them again."""
    global _last_joint_names
    e = _endian(data)
    try:
        sec, nanosec = _HEADER[e].unpack_from(data, _ORIGIN)
        encapsulation, prefix, names = _last_joint_names
        if prefix and type(data) is bytes and data.startswith(prefix, _ORIGIN + 8) and data[:2] == encapsulation:
            offset = _ORIGIN + 8 + len(prefix)
        else:
            _, offset = _string(data, _ORIGIN + 8, e)
            offset = _align(offset, 4)
            (count,) = _U32[e].unpack_from(data, offset)
            offset += 4
            if count > len(data):
                raise CdrPeekError(f"CDR: {count} joint names do not fit {len(data)} bytes")
            read = []
            for _ in range(count):
                name, offset = _string(data, offset, e)
                read.append(name)
            names = tuple(read)
            _last_joint_names = (bytes(data[:2]), bytes(data[_ORIGIN + 8 : offset]), names)
        position, offset = _doubles(data, offset, e)
        velocity, offset = _doubles(data, offset, e)
    except struct.error as exc:
        raise CdrPeekError(f"CDR: expected a sensor_msgs/JointState, got {len(data)} bytes") from exc
    return JointStateFields(sec * 1_000_000_000 + nanosec, names, position, velocity)


def float64_multi_array(data: bytes | memoryview) -> tuple[float, ...]:
    """The ``data`` of a ``std_msgs/Float64MultiArray`` (the layout's dimensions are skipped)."""
    e = _endian(data)
    u32 = _U32[e]
    try:
        (n_dims,) = u32.unpack_from(data, _ORIGIN)
        offset = _ORIGIN + 4
        if n_dims > len(data):
            raise CdrPeekError(f"CDR: {n_dims} array dimensions do not fit {len(data)} bytes")
        for _ in range(n_dims):
            _, offset = _string(data, offset, e)  # label
            offset = _align(offset, 4) + 8  # size, stride
        values, _ = _doubles(data, offset + 4, e)  # after data_offset
    except struct.error as exc:
        raise CdrPeekError(f"CDR: expected a std_msgs/Float64MultiArray, got {len(data)} bytes") from exc
    return values


def polygon_stamped(data: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, the points' coordinates x0, y0, z0, x1, ...) of a ``geometry_msgs/PolygonStamped`` (float32
    values, as Python floats)."""
    e = _endian(data)
    try:
        sec, nanosec = _HEADER[e].unpack_from(data, _ORIGIN)
        _, offset = _string(data, _ORIGIN + 8, e)
        offset = _align(offset, 4)
        (n,) = _U32[e].unpack_from(data, offset)
        offset += 4
        if offset + 12 * n > len(data):
            raise CdrPeekError(f"CDR: {n} polygon points at offset {offset} do not fit {len(data)} bytes")
        coords = struct.unpack_from(f"{e}{3 * n}f", data, offset)
    except struct.error as exc:
        raise CdrPeekError(f"CDR: expected a geometry_msgs/PolygonStamped, got {len(data)} bytes") from exc
    return sec * 1_000_000_000 + nanosec, coords
