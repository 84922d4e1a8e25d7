"""Test support shared by every package's node tests: one node under test and a probe node in an isolated
rclpy Context, spun by one executor, with a wait-for-a-condition helper (a deadline, never a sleep); and
``message_fields``, a message's content as comparable plain values (the CDR writer and marker tests).

Only tests import this module (it imports rclpy); no library or node module may import it.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Sequence
from typing import Any, Generic, TypeVar

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from crs_common.ros.node import tear_down

NodeT = TypeVar("NodeT", bound=Node)


def message_fields(msg: Any) -> Any:
    """A message as nested plain values, floats as their IEEE bits (so NaN == NaN and -0.0 != 0.0): two messages
    hold the same content when their ``message_fields`` are equal."""
    if hasattr(msg, "get_fields_and_field_types"):
        return {name: message_fields(getattr(msg, name)) for name in msg.get_fields_and_field_types()}
    if isinstance(msg, float):
        return struct.pack("<d", msg)
    if isinstance(msg, list | tuple) or hasattr(msg, "tolist"):
        return [message_fields(v) for v in (msg.tolist() if hasattr(msg, "tolist") else msg)]
    return msg


class NodeHarness(Generic[NodeT]):
    """A fresh ``rclpy.Context``, the node under test (``self.node``), a node named ``probe`` for the test's
    own publishers and subscriptions (``self.probe``) and a ``SingleThreadedExecutor`` spinning both.

    ``make_node(context)`` builds the node under test; if it raises, the context is shut down and the error
    propagates. ``probe_overrides`` are parameter overrides of the probe (e.g. ``use_sim_time``). Entities
    the subclass creates on the probe after this constructor are picked up by the executor on its next spin.
    """

    def __init__(self, make_node: Callable[[rclpy.Context], NodeT], probe_overrides: Sequence[Parameter] = ()) -> None:
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context)
        try:
            self.node: NodeT = make_node(self.context)
        except BaseException:
            rclpy.try_shutdown(context=self.context)
            raise
        self.probe = Node("probe", context=self.context, parameter_overrides=list(probe_overrides))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.probe)

    def spin_until(self, condition: Callable[[], bool], timeout: float = 10.0) -> bool:
        """Spin in 10 ms slices until ``condition()`` holds (True) or ``timeout`` seconds pass (False)."""
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def close(self) -> None:
        """Destroy both nodes, shut the executor down and shut the context down (safe if already shut)."""
        tear_down(self.context, self.executor, [self.node, self.probe])
