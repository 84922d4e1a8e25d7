"""Replay a bag on the ROS graph: each message published raw with its recorded timing (the ROS adapter).

``BagPlayer(bag, options, node=...)`` makes one publisher per played topic (QoS adapted from the
recorded offered profiles, ``qos.playback_profile``) on the given node, or on a node of its own on
``context``; ``play()`` blocks until the bag (or, with ``loop``, ``stop()``) ends and returns a
``PlaybackReport``. Timing and selection are in ``playback``; topics whose message types are not
installed are skipped and named in the report (and logged), never fatal.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rclpy.context import Context
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from crs_common.ros import interfaces as itf
from crs_common.ros.node import qos_profile
from crs_pbvs.bag.errors import PlaybackError
from crs_pbvs.bag.playback import PlaybackOptions, choose_topics
from crs_pbvs.bag.qos import playback_profile
from crs_pbvs.bag.reader import BagReader, message_class, open_bag
from crs_pbvs.bag.ros_qos import to_rclpy_qos


@dataclass
class PlaybackReport:
    """What a playback did: messages published per (target) topic, loops, skipped types, wall time (s)."""

    bag: Path
    published: Counter[str] = field(default_factory=Counter)
    clock_messages: int = 0
    loops: int = 0
    skipped_types: dict[str, list[str]] = field(default_factory=dict)
    stopped: bool = False
    wall_time_s: float = 0.0

    @property
    def message_count(self) -> int:
        return sum(self.published.values())


class BagPlayer:
    """Publishes a bag's messages with their timing; see the module docstring."""

    def __init__(
        self,
        bag: str | os.PathLike[str] | BagReader,
        options: PlaybackOptions | None = None,
        *,
        node: Node | None = None,
        context: Context | None = None,
        node_name: str = "bag_player",
    ) -> None:
        self.options = options or PlaybackOptions()
        self.reader = bag if isinstance(bag, BagReader) else open_bag(bag)
        try:
            self._setup(node, context, node_name)
        except BaseException:
            self.reader.close()
            raise

    def _setup(self, node: Node | None, context: Context | None, node_name: str) -> None:
        self._own_node = node is None
        self.node = node if node is not None else Node(node_name, context=context)
        self._stop = threading.Event()
        installed = {t: message_class(t) is not None for t in set(self.reader.topics.values())}
        self.topics, skipped = choose_topics(self.reader.topics, self.options, installed, str(self.reader.path))
        self.report = PlaybackReport(bag=self.reader.path, skipped_types=skipped)
        for type_name, names in skipped.items():
            self.node.get_logger().warning(f"{self.reader.path}: type {type_name} is not installed; skipping {names}")
        self.publishers: dict[str, Any] = {}
        for name, type_name in self.topics.items():
            offered = list(self.reader.topic_metadata[name].offered_qos_profiles)
            qos = to_rclpy_qos(playback_profile(offered))
            self.publishers[name] = self.node.create_publisher(message_class(type_name), self.options.target(name), qos)
        self.clock_publisher = (
            self.node.create_publisher(Clock, itf.CLOCK.name, qos_profile(itf.CLOCK))
            if self.options.publish_clock
            else None
        )

    def wait_for_subscribers(self) -> None:
        """Wait (up to ``options.wait_timeout_s``) until every publisher has ``wait_for_subscribers`` readers."""
        need = self.options.wait_for_subscribers
        if need <= 0:
            return
        deadline = time.monotonic() + self.options.wait_timeout_s
        while True:
            missing = {
                self.options.target(t): p.get_subscription_count()
                for t, p in self.publishers.items()
                if p.get_subscription_count() < need
            }
            if not missing:
                return
            if time.monotonic() > deadline:
                raise PlaybackError(
                    f"{self.reader.path}: subscribers missing after {self.options.wait_timeout_s} s "
                    f"(need {need}): {missing}"
                )
            if self._stop.wait(0.01):
                return

    def stop(self) -> None:
        """Ask a running ``play()`` to return (thread-safe)."""
        self._stop.set()

    def _publish_clock(self, ns: int) -> None:
        if self.clock_publisher is not None:
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = divmod(max(0, ns), 1_000_000_000)
            self.clock_publisher.publish(msg)
            self.report.clock_messages += 1

    def _wait_until(self, wall_s: float) -> bool:
        """Sleep until ``wall_s`` (monotonic); False if stopped meanwhile."""
        delay = wall_s - time.monotonic()
        if delay > 0:
            return not self._stop.wait(delay)
        return not self._stop.is_set()

    def play(self) -> PlaybackReport:
        """Publish the selected messages with their recorded timing; returns the report."""
        self.wait_for_subscribers()
        opts = self.options
        start_ns = opts.start_ns(self.reader.start_ns)
        clock_period = 1.0 / opts.clock_rate_hz
        t_begin = time.monotonic()
        try:
            while not self._stop.is_set():
                wall0 = time.monotonic()
                next_clock = wall0
                if self.clock_publisher is not None:
                    self._publish_clock(start_ns)
                    next_clock += clock_period
                for msg in self.reader.messages(topics=list(self.topics), start_ns=start_ns):
                    due = opts.due_s(msg.log_time_ns, start_ns, wall0)
                    while self.clock_publisher is not None and next_clock < due and not math.isinf(opts.rate):
                        if not self._wait_until(next_clock):
                            break
                        self._publish_clock(opts.bag_time_ns(next_clock, start_ns, wall0))
                        next_clock += clock_period
                    if not self._wait_until(due):
                        break
                    self._publish_clock(msg.log_time_ns)
                    self.publishers[msg.topic].publish(msg.data)
                    self.report.published[opts.target(msg.topic)] += 1
                self.report.loops += 1
                if not opts.loop:
                    break
        finally:
            self.report.stopped = self._stop.is_set()
            self.report.wall_time_s = time.monotonic() - t_begin
        return self.report

    def close(self) -> None:
        """Destroy the publishers (and the node, if the player made it) and close the bag."""
        for pub in self.publishers.values():
            self.node.destroy_publisher(pub)
        if self.clock_publisher is not None:
            self.node.destroy_publisher(self.clock_publisher)
        self.publishers.clear()
        if self._own_node:
            self.node.destroy_node()
        self.reader.close()

    def __enter__(self) -> BagPlayer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def play_bag(
    bag: str | os.PathLike[str],
    *,
    rate: float = 1.0,
    start_offset_s: float = 0.0,
    topics: list[str] | None = None,
    remap: dict[str, str] | None = None,
    loop: bool = False,
    publish_clock: bool = False,
    clock_rate_hz: float = 100.0,
    wait_for_subscribers: int = 0,
    node: Node | None = None,
    context: Context | None = None,
) -> PlaybackReport:
    """Play ``bag`` once (or in a loop until stopped) on ``node`` or a node of its own on ``context``."""
    options = PlaybackOptions(
        rate=rate,
        start_offset_s=start_offset_s,
        topics=None if topics is None else tuple(topics),
        remap=dict(remap or {}),
        loop=loop,
        publish_clock=publish_clock,
        clock_rate_hz=clock_rate_hz,
        wait_for_subscribers=wait_for_subscribers,
    )
    with BagPlayer(bag, options, node=node, context=context) as player:
        return player.play()
