"""``CountedPublisher`` counts every message and, apart, those sent before its last subscription matched
(the soak's measure of what a volatile recorder cannot have; ``scripts/soak.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import pytest
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from std_msgs.msg import String

from crs_common.ros.node import CountedPublisher, GraphNode

pytestmark = pytest.mark.ros


def spin_until(executor: SingleThreadedExecutor, condition: Callable[[], bool], timeout_s: float = 30.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        executor.spin_once(timeout_sec=0.05)
    return True


@contextmanager
def _loopback() -> Iterator[tuple[SingleThreadedExecutor, GraphNode, CountedPublisher[String], list[str]]]:
    """A GraphNode on a context of its own whose counted subscription collects (into the list) what its counted
    publisher on the same topic sends; the executor spins it, and everything is torn down after."""
    context = Context()
    rclpy.init(args=[], context=context)
    executor = SingleThreadedExecutor(context=context)
    node = GraphNode("counting_publisher", (), context=context)
    try:
        executor.add_node(node)
        got: list[str] = []
        node.counted_subscription(String, "/counting_test", lambda m: got.append(m.data), 10)
        pub = node.counted_publisher(String, "/counting_test", 10)
        assert spin_until(executor, lambda: pub.publisher.get_subscription_count() == 1)
        yield executor, node, pub, got
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_messages_sent_before_the_last_match_are_counted_apart() -> None:
    context = Context()
    rclpy.init(args=[], context=context)
    executor = SingleThreadedExecutor(context=context)
    node = GraphNode("counting_publisher", (), context=context)
    probe = rclpy.create_node("counting_probe", context=context)
    try:
        executor.add_node(node)
        executor.add_node(probe)
        pub = node.counted_publisher(String, "/counting_test", 10)
        for _ in range(3):  # nobody listens yet
            pub.publish(String(data="early"))
        got: list[str] = []
        probe.create_subscription(String, "/counting_test", lambda m: got.append(m.data), 10)
        assert spin_until(executor, lambda: pub.publisher.get_subscription_count() == 1)
        for _ in range(4):
            pub.publish(String(data="late"))
        assert spin_until(executor, lambda: len(got) == 4)
        second: list[str] = []
        probe.create_subscription(String, "/counting_test", lambda m: second.append(m.data), 10)
        assert spin_until(executor, lambda: pub.publisher.get_subscription_count() == 2)
        pub.publish(String(data="both"))
        assert spin_until(executor, lambda: len(second) == 1 and len(got) == 5)
        assert node.published["/counting_test"] == 8
        # 3 before the first subscription, then 4 more before the second one: 7 before the last match.
        assert node.published_before_matched["/counting_test"] == 7
        assert got == ["late"] * 4 + ["both"] and second == ["both"]  # volatile: nothing from before a match
    finally:
        executor.shutdown()
        probe.destroy_node()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_bytes_and_objects_publish_alike_and_a_wrong_type_is_refused() -> None:
    """The publish on the publisher's handle does what rclpy's ``Publisher.publish`` does: a message object and its
    serialised bytes arrive as the same message, anything else is a TypeError naming both types (nothing counted)."""
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Int32

    with _loopback() as (executor, node, pub, got):
        pub.publish(String(data="object"))
        pub.publish(serialize_message(String(data="bytes")))
        assert spin_until(executor, lambda: len(got) == 2)
        assert got == ["object", "bytes"]
        with pytest.raises(TypeError, match=r"Expected .*String.*, got .*Int32"):
            pub.publish(Int32(data=1))  # type: ignore[arg-type]
        assert node.published["/counting_test"] == 2 and node.received["/counting_test"] == 2


def test_the_ledger_is_told_once_when_the_last_delivery_owed_is_done() -> None:
    """``DeliveryLedger.on_settled`` is called by the counted callback that takes ``pending`` to 0, and only then
    (the in-process graph's EventsExecutor spin stops there)."""
    from crs_common.ros.node import DeliveryLedger

    with _loopback() as (executor, node, pub, got):
        ledger = DeliveryLedger()
        ledger.fanout = {"/counting_test": 1}
        node.ledger = ledger
        seen: list[tuple[int, int]] = []  # (pending, deliveries done) at each call
        ledger.on_settled = lambda: seen.append((ledger.pending, len(got)))
        for data in "abc":
            pub.publish(String(data=data))
        assert ledger.pending == 3 and ledger.published == {"/counting_test": 3}
        assert spin_until(executor, lambda: len(got) == 3)
        assert seen == [(0, 3)] and ledger.surplus is None
        pub.publish(String(data="d"))
        assert spin_until(executor, lambda: len(got) == 4)
        assert seen == [(0, 3), (0, 4)] and ledger.surplus is None
