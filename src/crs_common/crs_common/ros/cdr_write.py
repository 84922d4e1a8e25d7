"""The graph's hot messages written straight to CDR bytes, for ``Publisher.publish(bytes)``.

A node that publishes a message object pays for building it (a Python object per sub-message and field
setters with range checks), then rclpy walks it again to convert it to C and serialises that; a node that
publishes the bytes skips both (``publish`` of ``bytes`` is rclpy's ``publish_raw``: the bytes go to DDS as
they are, and a subscriber deserialises them as any other message). The layout is the one
:mod:`crs_common.ros.cdr_peek` reads: XCDR1 little endian (encapsulation ``00 01 00 00``), every primitive
aligned to its size counted from the end of that header, padding bytes zero. Each writer fixes what does
not change between the messages of one publisher (frame id, joint names, sequence lengths) in a
precompiled ``struct`` once, so a message costs one ``pack``. ``test_cdr_write`` checks every writer
against rclpy's deserialisation and rosbags' (which rejects a byte too many or too few).

Values are packed as given: the builders of :mod:`crs_common.ros.conversions` validate them first.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache

from .cdr_peek import _ORIGIN, CdrPeekError, _align

_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR little endian, no options
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")
_I32 = struct.Struct("<i")
_ZEROS = tuple(b"\x00" * n for n in range(8))
_NS = 1_000_000_000


def _string(offset: int, text: str) -> tuple[bytes, int]:
    """(bytes, offset after them) of the CDR string ``text`` written at ``offset`` (padding to 4 first)."""
    raw = text.encode()
    pad = _align(offset, 4) - offset
    return b"\x00" * pad + struct.pack("<I", len(raw) + 1) + raw + b"\x00", offset + pad + 4 + len(raw) + 1


def _pad(offset: int, size: int) -> tuple[str, int]:
    """(struct padding code, aligned offset) to bring ``offset`` to a multiple of ``size``."""
    aligned = _align(offset, size)
    return ("x" * (aligned - offset)), aligned


def _stamp(stamp_ns: int) -> tuple[int, int]:
    if stamp_ns < 0:
        raise CdrPeekError(f"stamp: expected a time >= 0 ns, got {stamp_ns}")
    sec, nanosec = divmod(stamp_ns, _NS)
    return sec, nanosec


@lru_cache(maxsize=64)
def _frame(frame_id: str) -> tuple[bytes, int]:
    """The ``frame_id`` string after the stamp of a Header, and the offset after it."""
    return _string(_ORIGIN + 8, frame_id)


class _HeaderThenDoubles:
    """A message that is a Header followed by ``n`` float64 (PoseStamped: 7, TwistStamped: 6)."""

    def __init__(self, frame_id: str, n: int) -> None:
        frame, offset = _frame(frame_id)
        pad, _ = _pad(offset, 8)
        self._frame = frame
        self._body = struct.Struct(f"<{pad}{n}d")

    def pack(self, stamp_ns: int, values: Sequence[float]) -> bytes:
        return _ENCAPSULATION + _STAMP.pack(*_stamp(stamp_ns)) + self._frame + self._body.pack(*values)


@lru_cache(maxsize=64)
def _pose_stamped(frame_id: str) -> _HeaderThenDoubles:
    return _HeaderThenDoubles(frame_id, 7)


@lru_cache(maxsize=64)
def _twist_stamped(frame_id: str) -> _HeaderThenDoubles:
    return _HeaderThenDoubles(frame_id, 6)


def write_pose_stamped(
    stamp_ns: int, frame_id: str, position: Sequence[float], quaternion_xyzw: Sequence[float]
) -> bytes:
    """``geometry_msgs/PoseStamped``: position (x, y, z), orientation (x, y, z, w)."""
    return _pose_stamped(frame_id).pack(stamp_ns, (*position, *quaternion_xyzw))


def write_twist_stamped(stamp_ns: int, frame_id: str, linear: Sequence[float], angular: Sequence[float]) -> bytes:
    """``geometry_msgs/TwistStamped``: linear (x, y, z), angular (x, y, z)."""
    return _twist_stamped(frame_id).pack(stamp_ns, (*linear, *angular))


def _double_sequence(offset: int, n: int) -> tuple[str, int]:
    """struct code of a ``float64[]`` of n values at ``offset`` (its uint32 count is an argument) and the offset
    after it."""
    pad4, offset = _pad(offset, 4)
    offset += 4
    if n == 0:
        return f"{pad4}I", offset
    pad8, offset = _pad(offset, 8)
    return f"{pad4}I{pad8}{n}d", offset + 8 * n


@lru_cache(maxsize=16)
def _joint_state(names: tuple[str, ...], frame_id: str) -> tuple[bytes, struct.Struct]:
    frame, offset = _frame(frame_id)
    pad, offset = _pad(offset, 4)
    parts = [frame, b"\x00" * len(pad), struct.pack("<I", len(names))]
    offset += 4
    for name in names:
        raw, offset = _string(offset, name)
        parts.append(raw)
    n = len(names)
    position, offset = _double_sequence(offset, n)
    velocity, offset = _double_sequence(offset, n)
    effort, offset = _double_sequence(offset, 0)
    return b"".join(parts), struct.Struct(f"<{position}{velocity}{effort}")


def write_joint_state(
    stamp_ns: int, names: Sequence[str], position: Sequence[float], velocity: Sequence[float], frame_id: str = ""
) -> bytes:
    """``sensor_msgs/JointState`` with ``len(names)`` positions and velocities and no effort."""
    n = len(names)
    if len(position) != n or len(velocity) != n:
        raise CdrPeekError(
            f"joint state: expected {n} positions and velocities, got {len(position)} and {len(velocity)}"
        )
    head, body = _joint_state(tuple(names), frame_id)
    return _ENCAPSULATION + _STAMP.pack(*_stamp(stamp_ns)) + head + body.pack(n, *position, n, *velocity, 0)


@lru_cache(maxsize=16)
def _float64_multi_array(n: int) -> struct.Struct:
    # layout: dim[] (count 0), data_offset (uint32 0); then data[]
    code, _ = _double_sequence(_ORIGIN + 8, n)
    return struct.Struct(f"<II{code}")


def write_float64_multi_array(data: Sequence[float]) -> bytes:
    """``std_msgs/Float64MultiArray`` with an empty layout (no dimensions, offset 0) and ``data``."""
    n = len(data)
    return _ENCAPSULATION + _float64_multi_array(n).pack(0, 0, n, *data)


@lru_cache(maxsize=16)
def _polygon_stamped(frame_id: str, n: int) -> tuple[bytes, struct.Struct]:
    frame, offset = _frame(frame_id)
    pad, _ = _pad(offset, 4)
    return frame, struct.Struct(f"<{pad}I{3 * n}f")


def write_polygon_stamped(stamp_ns: int, frame_id: str, points: Sequence[tuple[float, float, float]]) -> bytes:
    """``geometry_msgs/PolygonStamped`` of ``points`` (x, y, z), stored as float32 (rounded to nearest)."""
    frame, body = _polygon_stamped(frame_id, len(points))
    flat = [c for p in points for c in p]
    try:
        packed = body.pack(len(points), *flat)
    except (struct.error, OverflowError) as exc:
        raise CdrPeekError(f"polygon: expected float32 coordinates, got {flat!r:.120}") from exc
    return _ENCAPSULATION + _STAMP.pack(*_stamp(stamp_ns)) + frame + packed


@lru_cache(maxsize=16)
def _polygon_stamped_xy(frame_id: str, n: int) -> tuple[bytes, struct.Struct]:
    frame, offset = _frame(frame_id)
    pad, _ = _pad(offset, 4)
    return frame, struct.Struct(f"<{pad}I" + "ff4x" * n)  # z = 0.0: four zero bytes


def write_polygon_stamped_xy(stamp_ns: int, frame_id: str, xy: Sequence[float]) -> bytes:
    """:func:`write_polygon_stamped` of the points (x, y, 0) given as ``x0, y0, x1, y1, ...``: the same bytes
    (a float32 zero is four zero bytes), without the list of points."""
    n = len(xy) // 2
    if 2 * n != len(xy):
        raise CdrPeekError(f"polygon: expected x, y pairs, got {len(xy)} coordinates")
    frame, body = _polygon_stamped_xy(frame_id, n)
    try:
        packed = body.pack(n, *xy)
    except (struct.error, OverflowError) as exc:
        raise CdrPeekError(f"polygon: expected float32 coordinates, got {list(xy)!r:.120}") from exc
    return _ENCAPSULATION + _STAMP.pack(*_stamp(stamp_ns)) + frame + packed


def with_stamp(data: bytes, stamp_ns: int) -> bytes:
    """The serialised message ``data`` (XCDR1, beginning with a Header) with its ``header.stamp`` set to
    ``stamp_ns``: a message whose content is fixed (camera_info) is written once and restamped."""
    sec, nanosec = _stamp(stamp_ns)
    little = data[:2] == b"\x00\x01"
    if not little and data[:2] != b"\x00\x00":
        raise CdrPeekError(f"CDR: expected an encapsulation header 00 00 or 00 01, got {bytes(data[:2]).hex()}")
    return data[:_ORIGIN] + struct.pack("<iI" if little else ">iI", sec, nanosec) + data[_ORIGIN + 8 :]


class CdrBuffer:
    """A message written field by field (XCDR1 little endian), for messages whose shape varies (a marker array) or
    that are written once (camera_info): each call aligns, then appends; :meth:`bytes` is the message."""

    def __init__(self) -> None:
        self._data = bytearray(_ENCAPSULATION)

    def _align(self, size: int) -> None:
        self._data += _ZEROS[-(len(self._data) - _ORIGIN) % size]

    def header(self, stamp_ns: int, frame_id: str) -> None:
        """A ``std_msgs/Header``: int32 sec, uint32 nanosec, string frame_id."""
        self._align(4)
        self._data += _STAMP.pack(*_stamp(stamp_ns))
        self.string(frame_id)

    def int32(self, value: int) -> None:
        data = self._data
        data += _ZEROS[-(len(data) - _ORIGIN) % 4]
        data += _I32.pack(value)

    def uint32(self, value: int) -> None:
        data = self._data
        data += _ZEROS[-(len(data) - _ORIGIN) % 4]
        data += _U32.pack(value)

    def boolean(self, value: bool) -> None:
        self._data.append(1 if value else 0)

    def octet(self, value: int) -> None:
        """A ``byte``, ``uint8`` or ``char`` (0..255)."""
        self._data.append(value)

    def string(self, text: str) -> None:
        raw = text.encode()
        data = self._data
        data += _ZEROS[-(len(data) - _ORIGIN) % 4]
        data += _U32.pack(len(raw) + 1)
        data += raw
        data.append(0)

    def aligned_bytes(self, block: bytes, alignment: int) -> None:
        """Bytes already in CDR (a constant run of fields), written at a multiple of ``alignment``, the largest
        alignment inside them (so that they are valid wherever they land)."""
        self._align(alignment)
        self._data += block

    def float64s(self, values: Sequence[float]) -> None:
        """A fixed-size ``float64[n]`` array, or the members of a struct of float64 (a Pose, a Vector3)."""
        self._align(8)
        self._data += struct.pack(f"<{len(values)}d", *values)

    def float32s(self, values: Sequence[float]) -> None:
        self._align(4)
        self._data += struct.pack(f"<{len(values)}f", *values)

    def float64_sequence(self, values: Sequence[float]) -> None:
        """A ``float64[]`` (count, then the values)."""
        self.uint32(len(values))
        if len(values):
            self.float64s(values)

    def float64_block(self, count: int, block: bytes) -> None:
        """A sequence of ``count`` structs of float64 only (``geometry_msgs/Point[]``) given as its little-endian
        float64 bytes (``array.astype('<f8').tobytes()``)."""
        self.uint32(count)
        if count:
            self._align(8)
            self._data += block

    def bytes(self) -> bytes:
        return bytes(self._data)


def write_camera_info(
    stamp_ns: int,
    frame_id: str,
    width: int,
    height: int,
    distortion_model: str,
    d: Sequence[float],
    k: Sequence[float],
    r: Sequence[float],
    p: Sequence[float],
) -> bytes:
    """``sensor_msgs/CameraInfo`` (binning 0 and an all-zero region of interest, as the message's defaults)."""
    if len(k) != 9 or len(r) != 9 or len(p) != 12:
        raise CdrPeekError(f"camera_info: expected k, r, p of 9, 9, 12 values, got {len(k)}, {len(r)}, {len(p)}")
    out = CdrBuffer()
    out.header(stamp_ns, frame_id)
    out.uint32(height)
    out.uint32(width)
    out.string(distortion_model)
    out.float64_sequence(d)
    out.float64s(k)
    out.float64s(r)
    out.float64s(p)
    for _ in range(6):  # binning_x, binning_y, roi x_offset, y_offset, height, width
        out.uint32(0)
    out.boolean(False)  # roi.do_rectify
    return out.bytes()
