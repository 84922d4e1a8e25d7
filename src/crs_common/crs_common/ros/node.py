"""The node base of every node of the graph: parameter declaration with descriptors, validated parameter
changes, counted publishers/subscriptions on the topics of :mod:`crs_common.ros.interfaces` (so that the
in-process graph can tell when a tick's message chain is complete), and the Jazzy ``main()`` pattern with
SIGINT/SIGTERM handling.
"""

from __future__ import annotations

import sys
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile

from crs_common.ros.interfaces import Topic, TopicQos
from crs_common.validation import CrsValueError

ConfigT = TypeVar("ConfigT")
MsgT = TypeVar("MsgT")


def qos_profile(qos: Topic | TopicQos) -> QoSProfile:
    """The ``rclpy`` profile of a table entry: keep-last, reliable, transient-local when latched."""
    spec = qos.qos if isinstance(qos, Topic) else qos
    durability = DurabilityPolicy.TRANSIENT_LOCAL if spec.latched else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=spec.depth, durability=durability)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter: name, default value, description (with its unit), optional range, read-only flag.

    ``low``/``high`` become a ``FloatingPointRange`` (float default) or an ``IntegerRange`` (int default);
    array parameters are range-checked by the node's configuration instead (ROS ranges are scalar).
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(name=self.name, description=self.description, read_only=self.read_only)
        if self.low is not None and self.high is not None:
            if isinstance(self.default, bool):
                pass
            elif isinstance(self.default, int):
                d.integer_range = [IntegerRange(from_value=int(self.low), to_value=int(self.high), step=0)]
            elif isinstance(self.default, float):
                d.floating_point_range = [FloatingPointRange(from_value=self.low, to_value=self.high, step=0.0)]
        return d


class GraphNode(Node):
    """A node whose parameters are declared once from :class:`ParamSpec` and validated as a whole.

    ``make_config(values)`` turns the dict of parameter values into the node's frozen configuration or
    raises a ``ValueError``; a change is accepted only if the configuration with the change applied is
    valid (reason = the error message), and the node's ``apply_config`` then receives the new
    configuration after the parameters are set (never half-applied).

    Publishers and subscriptions created through :meth:`counted_publisher` / :meth:`counted_subscription`
    count messages per topic in :attr:`published` and :attr:`received` (a message counts as received once
    its callback has returned), which the in-process graph uses to know that a tick is complete.
    """

    def __init__(self, node_name: str, specs: Sequence[ParamSpec], **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.published: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.subscribed_topics: set[str] = set()
        self._specs = {s.name: s for s in specs}
        for spec in specs:
            self.declare_parameter(spec.name, spec.default, spec.descriptor())

    # -- parameters -------------------------------------------------------------------------------

    def parameter_values(self, changes: Sequence[Parameter] = ()) -> dict[str, Any]:
        """Current values of the declared parameters, with ``changes`` applied on top."""
        values = {name: self.get_parameter(name).value for name in self._specs}
        values.update({p.name: p.value for p in changes if p.name in self._specs})
        return values

    def watch_parameters(
        self, make_config: Callable[[dict[str, Any]], ConfigT], apply_config: Callable[[ConfigT], None]
    ) -> ConfigT:
        """Build the configuration from the current values and install validate-then-apply callbacks."""
        config = make_config(self.parameter_values())

        def validate(params: list[Parameter]) -> SetParametersResult:
            try:
                make_config(self.parameter_values(params))
            except (ValueError, TypeError) as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            return SetParametersResult(successful=True)

        def apply(params: list[Parameter]) -> None:
            apply_config(make_config(self.parameter_values()))

        self.add_on_set_parameters_callback(validate)
        self.add_post_set_parameters_callback(apply)
        return config

    # -- counted communication --------------------------------------------------------------------

    def counted_publisher(self, msg_type: Any, topic: str, qos: QoSProfile | int = 10) -> CountedPublisher[Any]:
        return CountedPublisher(self, self.create_publisher(msg_type, topic, qos))

    def counted_subscription(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile | int = 10,
        *,
        raw: bool = False,
    ) -> Any:
        holder: dict[str, str] = {}

        def counted(msg: Any) -> None:
            try:
                callback(msg)
            finally:
                self.received[holder["topic"]] += 1

        sub = self.create_subscription(msg_type, topic, counted, qos, raw=raw)
        holder["topic"] = sub.topic_name
        self.subscribed_topics.add(sub.topic_name)
        return sub

    def topic_publisher(self, topic: Topic) -> CountedPublisher[Any]:
        """A counted publisher on a topic of the interface table, with the table's type and QoS."""
        return self.counted_publisher(topic.msg_type(), topic.name, qos_profile(topic))

    def topic_subscription(self, topic: Topic, callback: Callable[[Any], None], *, raw: bool = False) -> Any:
        """A counted subscription to a topic of the interface table, with the table's type and QoS."""
        return self.counted_subscription(topic.msg_type(), topic.name, callback, qos_profile(topic), raw=raw)

    def now_ns(self) -> int:
        """The node clock's time in integer nanoseconds (simulated time under ``use_sim_time``)."""
        return int(self.get_clock().now().nanoseconds)


class CountedPublisher(Generic[MsgT]):
    """A publisher that counts what it sends in its node's :attr:`GraphNode.published`."""

    def __init__(self, node: GraphNode, publisher: Publisher) -> None:
        self._node = node
        self.publisher = publisher
        self.topic_name: str = publisher.topic_name

    def publish(self, msg: MsgT) -> None:
        self.publisher.publish(msg)
        self._node.published[self.topic_name] += 1


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """The Jazzy ``main()`` (STYLE.md item 3): SIGINT and SIGTERM end it cleanly; returns the exit code.

    Exit code 0 on SIGINT/SIGTERM/shutdown, 2 when the node cannot start (invalid parameters: the reason
    is logged, no traceback).
    """
    # rclpy installs its SIGINT and SIGTERM handlers here (SignalHandlerOptions.ALL): either signal shuts
    # the context down, which wakes the executor and ends spin() with ExternalShutdownException.
    rclpy.init(args=sys.argv if args is None else args)
    node: Node | None = None
    code = 0
    try:
        node = node_factory()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (CrsValueError, ParameterException) as exc:
        rclpy.logging.get_logger("crs").error(f"cannot start: {exc}")
        code = 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return code
