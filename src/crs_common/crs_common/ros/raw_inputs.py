"""The inputs of the image -> estimate -> command chain read from their serialised bytes (raw subscriptions).

Each reader takes the bytes in place (:mod:`crs_common.ros.cdr_peek`: 5-10 us, where rclpy's deserialisation
into Python message objects costs 65-115 us) and returns exactly what the message conversion of
:mod:`crs_common.ros.conversions` returns for the same message. Whatever the fast path does not accept as is (a
NaN, a zero quaternion, joints in another order, bytes it cannot read) goes through the message: deserialised
and converted, so that the result, or the :class:`~crs_common.ros.conversions.ConversionError` and its message,
is the conversion's own. ``test_raw_inputs`` checks both paths against the conversions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

import crs_common.ros.conversions as rc
from crs_common.ros import cdr_peek
from crs_common.validation import CrsValueError, FloatArray


def pose_stamped_T(data: bytes) -> tuple[int, FloatArray]:
    """(stamp ns, ``T_a_b`` (4,4)) of a serialised ``PoseStamped``, as ``conversions.pose_stamped_to_T``."""
    try:
        return cdr_peek.pose_stamped_T(data)
    except CrsValueError:
        msg = deserialize_message(data, PoseStamped)
        return rc.stamp_to_ns(msg.header.stamp), rc.pose_stamped_to_T(msg)


def polygon_features(data: bytes) -> tuple[int, FloatArray]:
    """(stamp ns, (N,2) pixels, NaN rows) of a serialised ``PolygonStamped``, as ``conversions.polygon_to_features``."""
    try:
        stamp, points = cdr_peek.polygon_points(data)
    except cdr_peek.CdrPeekError:
        points = None
    if points is None or np.isinf(points[:, :2]).any():
        msg = deserialize_message(data, PolygonStamped)
        return rc.stamp_to_ns(msg.header.stamp), rc.polygon_to_features(msg)
    uv = np.ascontiguousarray(points[:, :2])
    uv[np.isnan(uv).any(axis=1)] = np.nan
    return stamp, uv


def joint_positions(data: bytes, names: Sequence[str]) -> tuple[int, FloatArray]:
    """(stamp ns, positions in the order of ``names``, rad) of a serialised ``JointState``, as
    ``conversions.joint_positions``."""
    try:
        stamp, got_names, positions = cdr_peek.joint_state(data)
    except cdr_peek.CdrPeekError:
        got_names, positions = (), np.empty(0)
    if got_names == tuple(names) and len(positions) == len(names) and math.isfinite(float(positions.sum())):
        return stamp, positions
    msg = deserialize_message(data, JointState)
    return rc.stamp_to_ns(msg.header.stamp), rc.joint_positions(msg, names)
