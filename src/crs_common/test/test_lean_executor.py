"""``LeanExecutor`` against rclpy's ``SingleThreadedExecutor``, the executor it replaces: the same callbacks with
the same messages, in order, for subscriptions (raw, deserialised, with message info), timers, services (a
parameter request and a service of the node), guard conditions and QoS event handlers (waitables); entities made
or destroyed while spinning are picked up (the plan follows rclpy's executor guard condition); ``stop`` leaves
the rest of a wait's work for the next spin; one wait per message where rclpy needs more.
``run_node``'s ``CRS_EXECUTOR=lean`` spin stopping on SIGINT/SIGTERM is in ``test_events_spin.py``."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import String
from std_srvs.srv import Trigger

from crs_common.ros.lean_executor import LeanExecutor

pytestmark = pytest.mark.ros


@pytest.fixture
def context() -> Iterator[rclpy.Context]:
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def spin_until(executor: Executor, condition: Callable[[], bool], timeout: float = 20.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "condition not reached before the deadline"
        executor.spin_once(timeout_sec=0.05)


class Subject:
    """A node with one entity of each kind, recording every callback as (kind, payload) in order."""

    def __init__(self, context: rclpy.Context, name: str, topic: str) -> None:
        self.log: list[tuple[str, Any]] = []
        self.node = Node(name, context=context)
        self.peer = Node(f"{name}_peer", context=context)
        self.pub = self.peer.create_publisher(String, topic, 10)
        self.node.create_subscription(String, topic, lambda m: self.log.append(("msg", m.data)), 10)
        self.node.create_subscription(String, topic, lambda b: self.log.append(("raw", deserialize_message(b, String)
                                                                                .data)), 10, raw=True)  # fmt: skip
        self.node.create_subscription(String, topic, lambda m, info: self.log.append(
            ("info", (m.data, info["publication_sequence_number"] > 0))), 10)  # fmt: skip
        self.ticks = 0
        self.timer = self.node.create_timer(0.01, self._tick)
        self.node.create_service(Trigger, f"/{name}/trigger", self._trigger)
        self.guard = self.node.create_guard_condition(lambda: self.log.append(("guard", None)))
        # a reliable subscription and a best-effort publisher do not match: the subscription's QoS event fires
        events = SubscriptionEventCallbacks(incompatible_qos=lambda e: self.log.append(("qos_event", e.total_count)))
        self.node.create_subscription(String, f"{topic}_qos", lambda m: None,
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
                                      event_callbacks=events)  # fmt: skip
        self.peer.create_publisher(String, f"{topic}_qos", QoSProfile(depth=1,
                                                                     reliability=ReliabilityPolicy.BEST_EFFORT))
        self.client = self.peer.create_client(Trigger, f"/{name}/trigger")

    def _tick(self) -> None:
        self.ticks += 1
        if self.ticks == 3:
            self.timer.cancel()
            self.log.append(("timer", 3))

    def _trigger(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.log.append(("service", None))
        response.success = True
        return response

    def exercise(self, executor: Executor) -> list[tuple[str, Any]]:
        executor.add_node(self.node)
        executor.add_node(self.peer)
        spin_until(executor, lambda: self.pub.get_subscription_count() == 3 and self.client.service_is_ready())
        spin_until(executor, lambda: ("timer", 3) in self.log)
        spin_until(executor, lambda: any(kind == "qos_event" for kind, _ in self.log))
        for k in range(5):
            self.pub.publish(String(data=f"m{k}"))
            spin_until(executor, lambda k=k: ("info", (f"m{k}", True)) in self.log)
        self.guard.trigger()
        spin_until(executor, lambda: ("guard", None) in self.log)
        future = self.client.call_async(Trigger.Request())
        spin_until(executor, future.done)
        assert future.result() is not None and future.result().success  # type: ignore[union-attr]
        assert self.node.set_parameters([Parameter("use_sim_time", value=False)])[0].successful
        executor.remove_node(self.node)
        executor.remove_node(self.peer)
        return self.log

    def close(self) -> None:
        self.node.destroy_node()
        self.peer.destroy_node()


def by_kind(log: list[tuple[str, Any]]) -> dict[str, list[Any]]:
    kinds: dict[str, list[Any]] = {}
    for kind, payload in log:
        kinds.setdefault(kind, []).append(payload)
    return kinds


def test_the_same_callbacks_with_the_same_messages_as_the_single_threaded_executor(context: rclpy.Context) -> None:
    logs = {}
    for name, make in (("single", SingleThreadedExecutor), ("lean", LeanExecutor)):
        subject = Subject(context, f"lean_test_{name}", f"/lean_test_{name}")
        executor = make(context=context)
        try:
            logs[name] = by_kind(subject.exercise(executor))
        finally:
            executor.shutdown()
            subject.close()
    expected = [f"m{k}" for k in range(5)]
    for name, kinds in logs.items():
        assert kinds["msg"] == kinds["raw"] == expected, name  # in order, each once
        assert kinds["info"] == [(m, True) for m in expected], name
        assert kinds["timer"] == [3] and kinds["service"] == [None] and kinds["guard"] == [None], name
        assert kinds["qos_event"][0] >= 1, name
    assert logs["lean"].keys() == logs["single"].keys()


def test_entities_made_and_destroyed_while_spinning_are_followed(context: rclpy.Context) -> None:
    node = Node("lean_test_follow", context=context)
    pub = node.create_publisher(String, "/lean_test_follow", 10)
    got: list[str] = []
    subs: list[Any] = []
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    try:
        def make_subscription() -> None:  # made from a callback, after the plan was built
            if not subs:
                subs.append(node.create_subscription(String, "/lean_test_follow", lambda m: got.append(m.data), 10))

        node.create_timer(0.01, make_subscription)
        spin_until(executor, lambda: pub.get_subscription_count() == 1)
        pub.publish(String(data="a"))
        spin_until(executor, lambda: got == ["a"])
        node.destroy_subscription(subs[0])
        spin_until(executor, lambda: pub.get_subscription_count() == 0)
        pub.publish(String(data="b"))
        for _ in range(20):
            executor.spin_once(timeout_sec=0.01)  # nothing may take "b": its subscription is gone
        assert got == ["a"]
    finally:
        executor.shutdown()
        node.destroy_node()


def test_stop_leaves_the_rest_of_a_wait_for_the_next_spin(context: rclpy.Context) -> None:
    node = Node("lean_test_stop", context=context)
    pub = node.create_publisher(String, "/lean_test_stop", 10)
    got: list[str] = []
    node.create_subscription(String, "/lean_test_stop", lambda m: got.append("first " + m.data), 10)
    node.create_subscription(String, "/lean_test_stop", lambda m: got.append("second " + m.data), 10)
    executor = LeanExecutor(context=context, stop=lambda: len(got) >= 1)
    executor.add_node(node)
    try:
        spin_until(executor, lambda: pub.get_subscription_count() == 2)
        pub.publish(String(data="x"))
        deadline = time.monotonic() + 20.0
        while not got:
            assert time.monotonic() < deadline
            executor.spin_once(timeout_sec=0.05)
        assert len(got) == 1  # the other subscription's message waits, although it was ready in the same wait
        executor._stop = lambda: False
        spin_until(executor, lambda: len(got) == 2)
        assert sorted(got) == ["first x", "second x"]
    finally:
        executor.shutdown()
        node.destroy_node()


def test_one_wait_per_message(context: rclpy.Context) -> None:
    node = Node("lean_test_waits", context=context)
    peer = Node("lean_test_waits_peer", context=context)
    pub = peer.create_publisher(String, "/lean_test_waits", 10)
    got: list[str] = []
    node.create_subscription(String, "/lean_test_waits", lambda m: got.append(m.data), 10)
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 20.0
        while pub.get_subscription_count() != 1:
            assert time.monotonic() < deadline
            time.sleep(0.01)  # discovery runs in DDS's threads; nothing to spin for it
        executor.spin_once(timeout_sec=0.0)  # the plan
        waits = executor.waits
        for k in range(20):
            pub.publish(String(data=str(k)))
            executor.spin_once(timeout_sec=10.0)  # returns when the message is there (same process: at once)
            assert got == [str(j) for j in range(k + 1)]
        assert executor.waits - waits == 20  # rclpy's executor: a second, empty wait after each message
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()


def test_an_rclpy_without_the_internals_it_uses_is_refused_by_name(
    context: rclpy.Context, monkeypatch: pytest.MonkeyPatch
) -> None:
    import crs_common.ros.lean_executor as lean

    assert LeanExecutor(context=context) is not None  # the pinned rclpy has every one of them
    monkeypatch.setattr(lean, "_EXECUTOR_INTERNALS", (*lean._EXECUTOR_INTERNALS, "_no_such_internal"))
    with pytest.raises(RuntimeError, match=r"_no_such_internal.*CRS_EXECUTOR=single"):
        LeanExecutor(context=context)
