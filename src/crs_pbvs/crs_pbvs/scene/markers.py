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
from crs_common.ros.interfaces import BASE_FRAME

from .geometry import Kind, Primitive

_KIND_TO_TYPE: dict[str, int] = {
    "line_strip": Marker.LINE_STRIP,
    "line_list": Marker.LINE_LIST,
    "sphere_list": Marker.SPHERE_LIST,
}
_TYPE_TO_KIND: dict[int, Kind] = {
    Marker.LINE_STRIP: "line_strip", Marker.LINE_LIST: "line_list", Marker.SPHERE_LIST: "sphere_list",
}  # fmt: skip


def primitive_marker(primitive: Primitive, stamp_ns: int) -> Marker:
    """One ADD marker of ``primitive`` in base_link."""
    m = Marker()
    m.header = rc.header(stamp_ns, BASE_FRAME)
    m.ns = primitive.name
    m.id = 0
    m.type = _KIND_TO_TYPE[primitive.kind]
    m.action = Marker.ADD
    m.pose.orientation.w = 1.0
    w = float(primitive.width)
    m.scale.x = w
    if primitive.kind == "sphere_list":
        m.scale.y = w
        m.scale.z = w
    r, g, b, a = primitive.colour
    m.color = ColorRGBA(r=float(r), g=float(g), b=float(b), a=float(a))
    m.points = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in primitive.points]
    return m


def marker_array(primitives: list[Primitive], stamp_ns: int) -> MarkerArray:
    """The scene as a MarkerArray: ``DELETEALL`` then one marker per primitive."""
    clear = Marker()
    clear.header = rc.header(stamp_ns, BASE_FRAME)
    clear.action = Marker.DELETEALL
    return MarkerArray(markers=[clear, *(primitive_marker(p, stamp_ns) for p in primitives)])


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
