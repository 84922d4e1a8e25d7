"""Scene primitives <-> ``visualization_msgs/MarkerArray`` (message classes only, no rclpy).

One marker per :class:`~crs_pbvs.scene.geometry.Primitive`, namespace = the primitive's name, id 0, frame
``base_link``, identity pose (the points are already in base_link), preceded by one ``DELETEALL`` marker so
that a part that is no longer drawn (an estimate that failed) disappears from the viewer.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

import crs_common.ros.conversions as rc
from crs_common.ros.cdr_write import CdrBuffer
from crs_common.ros.interfaces import BASE_FRAME
from crs_common.validation import FloatArray

from .geometry import Kind, Primitive

_KIND_TO_TYPE: dict[str, int] = {
    "line_strip": Marker.LINE_STRIP,
    "line_list": Marker.LINE_LIST,
    "sphere_list": Marker.SPHERE_LIST,
}
_TYPE_TO_KIND: dict[int, Kind] = {
    Marker.LINE_STRIP: "line_strip", Marker.LINE_LIST: "line_list", Marker.SPHERE_LIST: "sphere_list",
}  # fmt: skip


def _style(m: Marker, primitive: Primitive) -> None:
    """Write ``primitive``'s line width (or sphere size) and colour into ``m`` in place."""
    w = float(primitive.width)
    m.scale.x = w
    if primitive.kind == "sphere_list":
        m.scale.y = w
        m.scale.z = w
    r, g, b, a = primitive.colour
    c = m.color
    c.r, c.g, c.b, c.a = float(r), float(g), float(b), float(a)


def primitive_marker(primitive: Primitive, stamp_ns: int) -> Marker:
    """One ADD marker of ``primitive`` in base_link."""
    m = Marker()
    m.header = rc.header(stamp_ns, BASE_FRAME)
    m.ns = primitive.name
    m.id = 0
    m.type = _KIND_TO_TYPE[primitive.kind]
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    m.color = ColorRGBA()
    _style(m, primitive)
    m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in primitive.points]
    return m


def marker_array(primitives: list[Primitive], stamp_ns: int) -> MarkerArray:
    """The scene as a MarkerArray: ``DELETEALL`` then one marker per primitive."""
    clear = Marker()
    clear.header = rc.header(stamp_ns, BASE_FRAME)
    clear.action = Marker.DELETEALL
    return MarkerArray(markers=[clear, *(primitive_marker(p, stamp_ns) for p in primitives)])


def _marker_cdr(out: CdrBuffer, stamp_ns: int, ns: str, kind: int, action: int, scale: tuple[float, float, float],
                colour: tuple[float, float, float, float], points: FloatArray | None) -> None:
    """One ``visualization_msgs/Marker`` in base_link with an identity pose; every other field at its default."""
    out.header(stamp_ns, BASE_FRAME)
    out.string(ns)
    out.int32(0)  # id
    out.int32(kind)
    out.int32(action)
    out.float64s((0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))  # pose: identity
    out.float64s(scale)
    out.float32s(colour)
    out.int32(0)  # lifetime: sec, nanosec
    out.uint32(0)
    out.boolean(False)  # frame_locked
    if points is None:
        out.float64_block(0, b"")
    else:
        out.float64_block(len(points), points.astype("<f8").tobytes())
    out.aligned_bytes(_MARKER_TAIL, 4)


def _marker_tail() -> bytes:
    """The fields of a Marker after its points, all at their defaults: the same bytes at any offset that is a multiple
    of 4 (their largest alignment)."""
    out = CdrBuffer()
    out.uint32(0)  # colors
    out.string("")  # texture_resource
    out.header(0, "")  # texture: sensor_msgs/CompressedImage (header, format, data)
    out.string("")
    out.uint32(0)
    out.uint32(0)  # uv_coordinates
    out.string("")  # text
    out.string("")  # mesh_resource
    out.string("")  # mesh_file: filename, data
    out.uint32(0)
    out.boolean(False)  # mesh_use_embedded_materials
    return out.bytes()[4:]  # without the encapsulation header (4 bytes: the offsets stay multiples of 4)


_MARKER_TAIL = _marker_tail()


def marker_array_cdr(primitives: list[Primitive], stamp_ns: int) -> bytes:
    """:func:`marker_array` serialised (CDR bytes for ``Publisher.publish``; ``test_markers_cdr`` checks it against
    the message): the points go in as one block of float64, not as a ``Point`` object each."""
    out = CdrBuffer()
    out.uint32(1 + len(primitives))
    _marker_cdr(out, stamp_ns, "", Marker.ARROW, Marker.DELETEALL, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), None)
    for p in primitives:
        w = float(p.width)
        scale = (w, w, w) if p.kind == "sphere_list" else (w, 0.0, 0.0)
        r, g, b, a = p.colour
        points = np.asarray(p.points, dtype=np.float64).reshape(-1, 3)
        _marker_cdr(out, stamp_ns, p.name, _KIND_TO_TYPE[p.kind], Marker.ADD, scale,
                    (float(r), float(g), float(b), float(a)), points)
    return out.bytes()


def primitives_from_markers(msg: Any) -> dict[str, Primitive]:
    """The primitives of a MarkerArray (an rclpy or a rosbags message: same field names), by namespace.

    ``DELETEALL`` and ``DELETE`` markers are skipped; marker types other than the three we draw too.
    """
    out: dict[str, Primitive] = {}
    for m in msg.markers:
        if m.action != Marker.ADD or m.type not in _TYPE_TO_KIND:
            continue
        points = np.array([[p.x, p.y, p.z] for p in m.points], dtype=np.float64).reshape(-1, 3)
        colour = (float(m.color.r), float(m.color.g), float(m.color.b), float(m.color.a))
        out[m.ns] = Primitive(m.ns, _TYPE_TO_KIND[m.type], points, colour, float(m.scale.x))
    return out
