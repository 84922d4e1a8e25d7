"""The rclpy side of the bag QoS profiles: offered profiles of a live topic, and a bag profile as rclpy's.

The adaptation rule itself is :func:`crs_pbvs.bag.qos.adapted_profile` (plain Python); the recorder and
the player use these two conversions around it.
"""

from __future__ import annotations

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from crs_pbvs.bag.qos import QosProfile, profile_from_rclpy


def offered_profiles(node: Node, topic: str) -> list[QosProfile]:
    """The QoS profiles of the publishers of ``topic`` that ``node`` currently sees."""
    return [profile_from_rclpy(info.qos_profile) for info in node.get_publishers_info_by_topic(topic)]


def to_rclpy_qos(profile: QosProfile) -> QoSProfile:
    """The rclpy profile of a bag QoS profile (history, depth, reliability, durability)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if profile.history == "keep_all" else HistoryPolicy.KEEP_LAST,
        depth=max(1, profile.depth),
        reliability=ReliabilityPolicy.BEST_EFFORT
        if profile.reliability == "best_effort"
        else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL
        if profile.durability == "transient_local"
        else DurabilityPolicy.VOLATILE,
    )
