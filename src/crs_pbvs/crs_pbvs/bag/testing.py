"""Sample messages of every graph topic (DESIGN.md section 4) and NaN-aware comparison, for tests and benchmarks."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Point, Point32, PolygonStamped, PoseStamped, PoseWithCovarianceStamped, TwistStamped
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, CompressedImage, JointState
from std_msgs.msg import Float64MultiArray
from visualization_msgs.msg import Marker, MarkerArray

from crs_common.ros import interfaces as itf
from crs_pbvs.bag.recording import GRAPH_TOPIC_TYPES
from crs_robot_sim.kinematics import JOINT_NAMES

#: The topics a recorder records by default, and /clock, with their type names.
SAMPLE_TOPIC_TYPES: dict[str, str] = {**GRAPH_TOPIC_TYPES, itf.CLOCK.name: itf.CLOCK.type_name}


def stamp(t_ns: int) -> Time:
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def sample_message(topic: str, i: int, rng: np.random.Generator) -> Any:
    """A message for ``topic`` (of the interface table) with values drawn from ``rng`` (NaN feature rows
    included); the message type is the table's, and so is the frame id of a pose."""
    entry = itf.topic(topic)
    t = stamp(1_000_000_000 + 33_000_000 * i)
    m: Any
    if entry.type_name == "sensor_msgs/msg/JointState":
        m = JointState(name=list(JOINT_NAMES))
        m.position = rng.normal(size=5).tolist()
        m.velocity = rng.normal(size=5).tolist()
    elif entry.type_name == "geometry_msgs/msg/PoseStamped":
        m = PoseStamped()
        m.pose.position.x, m.pose.position.y, m.pose.position.z = rng.normal(size=3).tolist()
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w = q.tolist()
        m.header.frame_id = entry.frame_id
    elif entry.type_name == "std_msgs/msg/Float64MultiArray":
        return Float64MultiArray(data=rng.normal(size=5).tolist())
    elif entry.type_name == "sensor_msgs/msg/CameraInfo":
        m = CameraInfo(width=1280, height=1024, distortion_model="plumb_bob", d=[0.0] * 5)
        m.k = [600.0, 0.0, 640.0, 0.0, 600.0, 512.0, 0.0, 0.0, 1.0]
        m.p = [600.0, 0.0, 640.0, 0.0, 0.0, 600.0, 512.0, 0.0, 0.0, 0.0, 1.0, 0.0]
        m.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    elif entry.type_name == "geometry_msgs/msg/PolygonStamped":
        m = PolygonStamped()
        uv = rng.uniform(0, 1000, size=(8, 2)).astype(np.float32).astype(np.float64)  # Point32 is float32
        uv[i % 8] = math.nan
        m.polygon.points = [Point32(x=float(u), y=float(v), z=0.0) for u, v in uv]
    elif entry.type_name == "geometry_msgs/msg/PoseWithCovarianceStamped":
        m = PoseWithCovarianceStamped()
        m.pose.pose.position.z = float(rng.uniform(0.3, 0.6))
        m.pose.pose.orientation.w = 1.0
        m.pose.covariance = rng.normal(size=36).tolist()
    elif entry.type_name == "geometry_msgs/msg/TwistStamped":
        m = TwistStamped()
        m.twist.linear.x, m.twist.linear.y, m.twist.linear.z = rng.normal(size=3).tolist()
        m.twist.angular.x, m.twist.angular.y, m.twist.angular.z = rng.normal(size=3).tolist()
    elif entry.type_name == "diagnostic_msgs/msg/DiagnosticArray":
        m = DiagnosticArray()
        m.status = [
            DiagnosticStatus(
                level=DiagnosticStatus.WARN, name="pose_estimator", message=f"step {i}",
                values=[KeyValue(key="estimator", value="posit"), KeyValue(key="iterations", value=str(i))],
            )
        ]  # fmt: skip
    elif entry.type_name == "visualization_msgs/msg/MarkerArray":
        marker = Marker(ns=f"part{i}", type=Marker.LINE_STRIP, action=Marker.ADD)
        marker.header.stamp = t
        marker.header.frame_id = itf.BASE_FRAME
        marker.pose.orientation.w = 1.0
        marker.scale.x = 0.01
        marker.color.r, marker.color.a = 1.0, 1.0
        marker.points = [Point(x=x, y=y, z=z) for x, y, z in rng.normal(size=(3 + i % 4, 3)).tolist()]
        return MarkerArray(markers=[Marker(action=Marker.DELETEALL), marker])
    elif entry.type_name == "sensor_msgs/msg/CompressedImage":
        m = CompressedImage(format="png")
        m.header.frame_id = entry.frame_id
        m.data = rng.integers(0, 256, size=100 + 7 * i, dtype=np.uint8).tobytes()
    elif entry.type_name == "rosgraph_msgs/msg/Clock":
        return Clock(clock=t)
    else:
        raise KeyError(topic)
    m.header.stamp = t
    return m


def same_message(a: Any, b: Any) -> bool:
    """Equality of rclpy messages that treats NaN as equal to NaN (features carry NaN rows)."""
    if type(a) is not type(b):
        return False
    for name in a.get_fields_and_field_types():
        x, y = getattr(a, name), getattr(b, name)
        if hasattr(x, "get_fields_and_field_types"):
            if not same_message(x, y):
                return False
        elif isinstance(x, list | tuple) or hasattr(x, "__array__"):
            xs, ys = list(x), list(y)
            if len(xs) != len(ys):
                return False
            for u, v in zip(xs, ys, strict=True):
                if hasattr(u, "get_fields_and_field_types"):
                    if not same_message(u, v):
                        return False
                elif not (u == v or (isinstance(u, float) and math.isnan(u) and math.isnan(v))):
                    return False
        elif not (x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))):
            return False
    return True
