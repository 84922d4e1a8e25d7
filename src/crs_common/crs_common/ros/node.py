"""The node base of every node of the graph: parameter declaration with descriptors, validated parameter
changes, counted publishers/subscriptions on the topics of :mod:`crs_common.ros.interfaces` (so that the
in-process graph can tell when a tick's message chain is complete), and the one shutdown path of every
executable.

Shutdown (DESIGN.md section 5). Every executable's ``main()`` is ``run_node(NodeClass, args)``, or
``run_node(factory, args, run=...)`` when the node does something else than spin (the bag player plays,
the recorder maps a write failure to exit 1). ``run_node``:

1. routes SIGINT and SIGTERM to a :class:`ShutdownRequest` (:func:`install_shutdown_handlers`): the
   Python handlers do nothing but exist; the signal number reaches a watcher thread through
   ``signal.set_wakeup_fd`` at once (even while the main thread waits inside rcl), and the watcher sets
   the request and runs its wake-up callbacks. No handler raises, so no ``KeyboardInterrupt`` can land in
   the middle of a callback, a bag write or an rclpy ``Task`` constructor (the cause of the
   ``'Task' object has no attribute '_exception'`` message of ``Task.__del__``);
2. initialises rclpy with ``SignalHandlerOptions.NO``, so that rclpy never shuts the context down
   under a running callback (the cause of ``publisher's context is invalid`` and ``failed to initialize
   wait set``);
3. builds the node (a signal while parameters load is remembered; the node then stops at once), pays the
   process's one-time costs before the first callback (:func:`prepare_spin`: the caller lookup of rclpy's
   logger warmed) and runs
   ``run(node, request)``, by default :func:`spin_lean_until_shutdown`: :func:`spin_until_shutdown`, an
   executor spun until the request, woken by a guard condition, here a
   :class:`~crs_common.ros.lean_executor.LeanExecutor` (rclpy's single-threaded dispatch with its wait set
   planned once: 40-60 % less CPU per message); ``CRS_EXECUTOR=single`` gives rclpy's SingleThreadedExecutor
   itself. With ``CRS_EXECUTOR=events`` (:data:`SPINS`) it is
   :func:`spin_events_until_shutdown`: rclpy's ``EventsExecutor``, woken by a zero-period timer of the node
   that the request starts (the executor has no guard conditions, and its ``spin()`` holds the GIL, so the
   loop is ``spin_once``, which releases it); half the CPU per message, but see :data:`SPINS` for why it is
   not the default;
4. tears down in order: the executor is shut down first (no callback runs after it), then the node is
   destroyed (the recorder closes its bag there), then the context is shut down.

Exit codes: 0 on SIGINT/SIGTERM or when ``run`` returns; 2 when the node cannot start (invalid
parameters: the reason is logged as one line, no traceback); 1 when a ``CrsValueError`` ends the run or
the teardown fails (logged as one line). A second SIGINT/SIGTERM while shutting down ends the process at
once with 128 + the signal number (130 / 143). A signal before ``run_node`` starts, while the console
script still imports the node module, ends it with 130 / 143 as well (``entry_points``).

A new executable: ``def main(args=None) -> int: return run_node(MyNode, args)``, plus its line in
``crs_common.ros.entry_points.EXECUTABLES`` and a console_scripts line pointing at that module, so that a
signal during its imports is clean too (see there).
"""

from __future__ import annotations

import faulthandler
import inspect
import math
import os
import signal
import socket
import sys
import threading
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, Self, TypeVar

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.qos import DurabilityPolicy, QoSProfile
from rclpy.signals import SignalHandlerOptions

from crs_common.ros.interfaces import Topic, TopicQos
from crs_common.se3 import euler_to_T
from crs_common.validation import CrsValueError, FloatArray, as_float_array

ConfigT = TypeVar("ConfigT")
MsgT = TypeVar("MsgT")
NodeT = TypeVar("NodeT", bound=Node)


def qos_profile(qos: Topic | TopicQos) -> QoSProfile:
    """The ``rclpy`` profile of a table entry: keep-last, reliable, transient-local when latched."""
    spec = qos.qos if isinstance(qos, Topic) else qos
    durability = DurabilityPolicy.TRANSIENT_LOCAL if spec.latched else DurabilityPolicy.VOLATILE
    return QoSProfile(depth=spec.depth, durability=durability)


def pose_parameter(values: Mapping[str, Any], name: str, error: type[ValueError]) -> FloatArray:
    """``T`` (4,4) of the pose parameter ``name``, [x y z (m), phi alpha psi (rad, ZYX Euler)].

    Anything but 6 finite numbers raises ``error``, naming the parameter.
    """
    return euler_to_T(as_float_array(values[name], (6,), f"{name} [x y z phi alpha psi] (m, rad)", error))


class ParameterValues(Mapping[str, Any]):
    """A node's parameter values as its configuration reads them (``p["name"]`` is the raw value).

    Each reader converts one value and raises ``error``, the node's ``ValueError`` subclass, with a
    message that names the parameter and says what was expected and what was received.
    """

    def __init__(self, values: Mapping[str, Any], error: type[ValueError]) -> None:
        self._values = dict(values)
        self.error = error

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def array(self, name: str, shape: tuple[int, ...], unit: str) -> FloatArray:
        """A finite float array of ``shape``."""
        return as_float_array(self[name], shape, f"{name} ({unit})", self.error)

    def pose(self, name: str) -> FloatArray:
        """``T`` (4,4) of a pose parameter; see :func:`pose_parameter`."""
        return pose_parameter(self, name, self.error)

    def positive(self, name: str) -> float:
        """A number > 0 (rates, periods, timeouts)."""
        value = float(self[name])
        if not value > 0:
            raise self.error(f"{name}: expected a value > 0, got {self[name]}")
        return value

    def integer(self, name: str, low: int) -> int:
        """An integer >= ``low``."""
        value = int(self[name])
        if value < low:
            raise self.error(f"{name}: expected an integer >= {low}, got {self[name]}")
        return value


class NodeConfig(ABC):
    """Base of a node's configuration: a frozen dataclass built from the node's parameter values.

    A subclass builds itself in :meth:`read` from a :class:`ParameterValues`; :meth:`from_parameters` is
    what the node gives :meth:`GraphNode.watch_parameters`. Each subclass gets its own error class,
    ``error``, named after it (``SceneConfig`` -> ``SceneConfigError``) and derived from the
    ``error_base`` of its class statement (default :class:`CrsValueError`), e.g. the package's error:
    ``class SceneConfig(NodeConfig, error_base=SceneError)``.
    """

    error: ClassVar[type[ValueError]]

    def __init_subclass__(cls, *, error_base: type[ValueError] = CrsValueError, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        doc = f"An invalid parameter value of {cls.__name__}."
        cls.error = type(f"{cls.__name__}Error", (error_base,), {"__doc__": doc, "__module__": cls.__module__})

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> Self:
        return cls.read(ParameterValues(values, cls.error))

    @classmethod
    @abstractmethod
    def read(cls, p: ParameterValues) -> Self:
        """The configuration of the values ``p``, or ``cls.error`` naming the first invalid parameter."""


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
    its callback has returned), which the in-process graph uses to know that a tick is complete; with a
    :attr:`ledger` set (by that graph) they also keep its count of deliveries still owed up to date.
    """

    def __init__(self, node_name: str, specs: Sequence[ParamSpec], **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.published: Counter[str] = Counter()
        self.published_before_matched: Counter[str] = Counter()  # see CountedPublisher
        self.received: Counter[str] = Counter()
        self.ledger: DeliveryLedger | None = None
        #: per subscribed topic, the graph's messages this node could never receive (it joined late); set by the
        #: graph with :attr:`ledger`, so that a surplus (a foreign message) is seen at the callback that has it
        self.ledger_baseline: dict[str, int] = {}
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
        """A :class:`CountedPublisher` without rclpy's two default QoS event handlers (incompatible QoS, incompatible
        type): each is a waitable that a SingleThreadedExecutor adds to, and checks in, its wait set in Python on
        every wake of the node, for every publisher (``bench_latency.py``: 0.3 ms of the pose estimator's CPU per
        frame). A subscription that cannot match one of these publishers still says so: the warning is the
        subscriber's (rclpy's and rclcpp's default handlers, ``ros2 topic echo``), and this node's own
        subscriptions keep theirs."""
        return CountedPublisher(self, self.create_publisher(msg_type, topic, qos, event_callbacks=_NO_EVENT_HANDLERS))

    def counted_subscription(
        self,
        msg_type: Any,
        topic: str,
        callback: Callable[[Any], None],
        qos: QoSProfile | int = 10,
        *,
        raw: bool = False,
    ) -> Any:
        # the topic is the subscription's resolved name, known once it exists
        name = ""
        count = self._count_delivery

        def counted(msg: Any) -> None:
            try:
                callback(msg)
            finally:
                count(name)

        sub = self.create_subscription(msg_type, topic, counted, qos, raw=raw)
        name = sub.topic_name
        self.subscribed_topics.add(name)
        return sub

    def count_received(self, topic: str) -> None:
        """Count one message of ``topic`` as handled: in :attr:`received` and, for a topic this node subscribes
        to (:attr:`subscribed_topics`), in the graph's :attr:`ledger`. A node whose subscriptions are not
        :meth:`counted_subscription` (the bag recorder's own) calls this when its callback is done.

        With a ledger, a node that now has more messages of ``topic`` than the ledger's nodes published on it
        (a foreign publisher on the domain) is noted in :attr:`DeliveryLedger.surplus` at once."""
        if topic in self.subscribed_topics:
            self._count_delivery(topic)
        else:
            self.received[topic] += 1

    def _count_delivery(self, topic: str) -> None:
        """:meth:`count_received` of a subscribed topic (what every counted subscription's callback ends with)."""
        received = self.received
        got = received[topic] + 1
        received[topic] = got
        ledger = self.ledger
        if ledger is not None:
            pending = ledger.pending = ledger.pending - 1
            sent = ledger.published.get(topic, 0) - self.ledger_baseline.get(topic, 0)
            if got > sent:
                self._note_surplus(ledger, topic, got, sent)
            if pending == 0 and ledger.on_settled is not None:
                ledger.on_settled()

    def _note_surplus(self, ledger: DeliveryLedger, topic: str, got: int, sent: int) -> None:
        """Note in ``ledger`` (the first only) that this node has ``got`` messages of ``topic``, more than ``sent``."""
        if ledger.surplus is None:
            ledger.surplus = (
                f"{self.get_name()} received {got} messages on {topic} but the graph published {sent}: "
                "another process in this ROS_DOMAIN_ID publishes on it (use a domain of your own)"
            )

    def topic_publisher(self, topic: Topic) -> CountedPublisher[Any]:
        """A counted publisher on a topic of the interface table, with the table's type and QoS."""
        return self.counted_publisher(topic.msg_type(), topic.name, qos_profile(topic))

    def topic_subscription(self, topic: Topic, callback: Callable[[Any], None], *, raw: bool = False) -> Any:
        """A counted subscription to a topic of the interface table, with the table's type and QoS."""
        return self.counted_subscription(topic.msg_type(), topic.name, callback, qos_profile(topic), raw=raw)

    def now_ns(self) -> int:
        """The node clock's time in integer nanoseconds (simulated time under ``use_sim_time``)."""
        return clock_ns(self.get_clock())


def clock_ns(clock: Clock) -> int:
    """``clock.now().nanoseconds`` without building a ``Time`` (called for every message on hot paths)."""
    handle = clock.handle
    with handle:
        return int(handle.get_now().nanoseconds)


#: rclpy's publisher event callbacks with neither a callback nor the defaults: no event handler is made
_NO_EVENT_HANDLERS = PublisherEventCallbacks(use_default_callbacks=False)


class DeliveryLedger:
    """The deliveries a set of :class:`GraphNode` still owes: a publish on a topic adds ``fanout[topic]`` (the
    number of the set's nodes subscribed to it) and counts in ``published[topic]``, a finished counted callback
    takes one off ``pending``. O(1) per message, so a graph can tell between two spins whether anything is still
    in flight (``pending > 0``).

    A callback that leaves its node with more messages of a topic than ``published`` (minus the node's
    :attr:`GraphNode.ledger_baseline`) sets ``surplus`` (the message naming node and topic): a message from
    outside the set. While ``surplus`` is None every (node, topic) pair has received at most what was sent, so
    ``pending == 0`` means every pair is exactly balanced (a sum of non-negative terms is 0 only if each is)."""

    __slots__ = ("fanout", "on_settled", "pending", "published", "surplus")

    def __init__(self) -> None:
        self.fanout: dict[str, int] = {}
        self.pending = 0
        #: called (by the counted callback that finishes it) when the last delivery owed is done: ``pending`` fell to 0
        self.on_settled: Callable[[], object] | None = None
        self.published: dict[str, int] = {}
        self.surplus: str | None = None


class CountedPublisher(Generic[MsgT]):
    """A publisher that counts what it sends in its node's :attr:`GraphNode.published` (and ledger).

    It also counts, in :attr:`GraphNode.published_before_matched`, the messages it sent before it had
    matched the most subscriptions it has had so far: a volatile subscription gets nothing sent before its
    writer matched it, so a recorder that loses no message has at least ``published -
    published_before_matched`` of them (the soak's count; ``scripts/soak.py``).
    """

    def __init__(self, node: GraphNode, publisher: Publisher) -> None:
        self._node = node
        self.publisher = publisher
        self._handle = publisher.handle
        self._msg_type: Any = publisher.msg_type
        self.topic_name: str = publisher.topic_name
        self._most_matched = 0
        self._sent = 0
        self._sent_before_match = 0

    def publish(self, msg: MsgT | bytes) -> None:
        """Publish a message object, or its serialised bytes (rclpy's ``publish_raw``: no conversion).

        What ``Publisher.publish`` and ``get_subscription_count`` do (the same type check and error), on the
        publisher's handle held once for both calls."""
        handle, node, topic = self._handle, self._node, self.topic_name
        with handle:
            matched = handle.get_subscription_count()
            if matched > self._most_matched:  # a subscription matched since the last message
                self._most_matched = matched
                node.published_before_matched[topic] += self._sent - self._sent_before_match
                self._sent_before_match = self._sent
            if isinstance(msg, bytes):
                handle.publish_raw(msg)
            elif isinstance(msg, self._msg_type):
                handle.publish(msg)
            else:
                raise TypeError(f"Expected {self._msg_type}, got {type(msg)}")
        self._sent += 1
        node.published[topic] += 1
        ledger = node.ledger
        if ledger is not None:
            ledger.pending += ledger.fanout.get(topic, 0)
            published = ledger.published
            published[topic] = published.get(topic, 0) + 1


SHUTDOWN_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class ShutdownRequest:
    """A request to stop, set by the first SIGINT/SIGTERM (or by :meth:`request`); thread-safe.

    ``on_request(callback)`` registers a wake-up: called once, from the thread that sets the request (the
    signal watcher), or at once if the request is already set. Callbacks must be quick and must not
    raise (trigger a guard condition, set an event). ``remove(callback)`` returns only when the callback
    is not running, so what it wakes can be destroyed afterwards.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._event = threading.Event()
        self._callbacks: list[Callable[[], None]] = []
        self.signum: int | None = None
        self.signals_received = 0

    @property
    def requested(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until the request is set (or ``timeout`` s); True if it is set."""
        return self._event.wait(timeout)

    def request(self, signum: int | None = None) -> None:
        """Set the request (idempotent) and run the wake-up callbacks."""
        with self._lock:
            if self._event.is_set():
                return
            self.signum = signum
            self._event.set()
            for callback in self._callbacks:
                callback()

    def on_request(self, callback: Callable[[], None]) -> None:
        with self._lock:
            self._callbacks.append(callback)
            if self._event.is_set():
                callback()

    def remove(self, callback: Callable[[], None]) -> None:
        with self._lock:
            if callback in self._callbacks:
                self._callbacks.remove(callback)

    def _on_signal(self, signum: int) -> None:
        """The watcher's action: the first signal requests the shutdown, a second one exits at once."""
        self.signals_received += 1
        if self.signals_received == 1:
            self.request(signum)
            return
        name = signal.Signals(signum).name
        os.write(2, f"[crs] second signal ({name}) while shutting down: exiting at once\n".encode())
        os._exit(128 + signum)


_installed: ShutdownRequest | None = None
_installed_sockets: list[socket.socket] = []  # the wake-up socket pair, open for the life of the process


def tear_down(context: rclpy.Context, executor: Executor | None, nodes: Sequence[Node | None]) -> None:
    """Close a set of nodes in the order of DESIGN.md section 5: take each node off the executor and destroy
    it, shut the executor down, then the context (safe if the context is already shut down)."""
    for node in nodes:
        if node is None:
            continue
        if executor is not None:
            executor.remove_node(node)
        node.destroy_node()
    if executor is not None:
        executor.shutdown()
    rclpy.try_shutdown(context=context)


def _ignore_signal(signum: int, frame: object) -> None:
    """The Python-level handler: the work is done by the watcher thread (see the module docstring)."""


def install_shutdown_handlers() -> ShutdownRequest:
    """Route SIGINT and SIGTERM of this process to a :class:`ShutdownRequest` (main thread only).

    Installed once per process (later calls return the same request). The C-level signal handler writes
    the signal number to a socket (``signal.set_wakeup_fd``), read by a daemon thread that calls
    ``ShutdownRequest._on_signal``: the request is set within microseconds, whatever the main thread is
    doing (waiting in rcl, sleeping, writing a bag chunk), and nothing is raised in the main thread.
    """
    global _installed
    if _installed is not None:
        return _installed
    request = ShutdownRequest()
    reader, writer = socket.socketpair()
    writer.setblocking(False)

    def watch() -> None:
        while True:
            data = reader.recv(64)
            if not data:
                return
            for signum in data:
                request._on_signal(signum)

    threading.Thread(target=watch, name="crs-signal-watcher", daemon=True).start()
    # The wake-up fd first, then the handlers: a signal that arrives in between is still seen (by the
    # previous handler, or by the watcher), never lost.
    signal.set_wakeup_fd(writer.fileno(), warn_on_full_buffer=False)
    for sig in SHUTDOWN_SIGNALS:
        signal.signal(sig, _ignore_signal)
    _installed = request
    _installed_sockets.extend((reader, writer))
    return request


def spin_until_shutdown(node: Node, request: ShutdownRequest, executor: Executor | None = None) -> None:
    """Spin ``node`` until ``request`` is set, then shut the executor down (step 1 of the teardown).

    A guard condition of the node, triggered by the request, wakes the executor, so a signal ends the
    spin after the callback in progress returns; no callback runs after this function returns.
    """
    executor = executor if executor is not None else SingleThreadedExecutor(context=node.context)
    wake = node.create_guard_condition(_no_op)
    request.on_request(wake.trigger)
    executor.add_node(node)
    try:
        while not request.requested:
            executor.spin_once()
    except ExternalShutdownException:  # the context was shut down by someone else: stop as well
        pass
    finally:
        request.remove(wake.trigger)
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_guard_condition(wake)


def _no_op() -> None:
    """The wake-up guard condition's callback: waking the executor is all it is for."""


#: bound of one ``spin_once`` of :func:`spin_events_until_shutdown` (the timer wakes it at once; this only
#: bounds the wait if the executor ever missed the timer's start)
_EVENTS_POLL_S = 1.0


def spin_events_until_shutdown(node: Node, request: ShutdownRequest) -> None:
    """Spin ``node`` on an ``EventsExecutor`` until ``request`` is set, then shut the executor down.

    ``run_node``'s spin with ``CRS_EXECUTOR=events`` (:data:`SPINS`): it waits and dispatches in C++, where a
    SingleThreadedExecutor rebuilds a wait set in Python for every wait (``make bench-latency``: the relay's
    three bare processes cost 1.9 ms of CPU per frame on it against 5.3 ms on a SingleThreadedExecutor,
    measured on the same machine). It supports no guard condition and its
    ``spin()`` holds the GIL while it waits (the signal watcher could not run), so the loop is
    ``spin_once``, which releases it, and the wake-up is a timer of period 0 created stopped: the request
    starts it (``reset``, thread-safe in rcl, seen by the executor at once), its first call stops it
    again and ``spin_once`` returns. A request set just before ``spin_once`` is not lost (the timer is
    then already due). No callback runs after this function returns.
    """
    executor = EventsExecutor(context=node.context)
    timers: list[Any] = []
    wake = node.create_timer(0.0, lambda: timers[0].cancel(), autostart=False)
    timers.append(wake)
    request.on_request(wake.reset)
    executor.add_node(node)
    try:
        while not request.requested:
            executor.spin_once(timeout_sec=_EVENTS_POLL_S)
    except ExternalShutdownException:  # the context was shut down by someone else: stop as well
        pass
    finally:
        request.remove(wake.reset)
        executor.remove_node(node)
        executor.shutdown()
        node.destroy_timer(wake)


def spin_lean_until_shutdown(node: Node, request: ShutdownRequest) -> None:
    """:func:`spin_until_shutdown` on a :class:`~crs_common.ros.lean_executor.LeanExecutor` (its wait set planned
    once, plain callbacks called directly), which also stops between two callbacks of one wait once ``request`` is
    set: ``run_node``'s spin with ``CRS_EXECUTOR=lean``."""
    from crs_common.ros.lean_executor import LeanExecutor

    spin_until_shutdown(node, request, LeanExecutor(context=node.context, stop=lambda: request.requested))


#: The spins :func:`run_node` can use when its caller names none, by the value of :data:`EXECUTOR_ENV`
#: (default ``lean``). ``make bench-latency ARGS="--executor events"`` compares them on the three chain
#: nodes: on a quiet machine the EventsExecutor spin took half the CPU per frame (4.3-5.1 ms against 8.9-10.5)
#: with p99 from 5.8 ms, but two of its five runs had stalls of 3 s and ~190 commands on a stale estimate, and
#: it has not yet been through a passing shutdown stress run as every node's spin, so it is not the default.
#: The lean spin (session 5): graph 4.3-5.5 ms, relay 1.7-2.3 ms of CPU per frame against 8.1-8.5 and 4.5-4.9 on
#: ``single`` in the same runs, and a passing shutdown stress run as every node's spin (the 3-s stalls seen on
#: every executor, the relay's too, were Fast DDS's 3 s heartbeat: :mod:`crs_common.ros.fastdds`).
SPINS: dict[str, Callable[[Node, ShutdownRequest], None]] = {
    "single": spin_until_shutdown,
    "events": spin_events_until_shutdown,
    "lean": spin_lean_until_shutdown,
}
#: Environment variable naming the spin of :data:`SPINS` for ``run_node`` (``CRS_EXECUTOR=events``).
EXECUTOR_ENV = "CRS_EXECUTOR"


def default_spin() -> Callable[[Node, ShutdownRequest], None]:
    """The spin of :data:`SPINS` that :data:`EXECUTOR_ENV` names (unset or empty: ``lean``)."""
    name = os.environ.get(EXECUTOR_ENV) or "lean"
    if name not in SPINS:
        raise CrsValueError(f"{EXECUTOR_ENV}: expected one of {', '.join(SPINS)}, got {name!r}")
    return SPINS[name]


#: Environment variable: the shutdown deadline of :func:`arm_shutdown_deadline`, s (default 60).
SHUTDOWN_DEADLINE_ENV = "CRS_SHUTDOWN_DEADLINE_S"
_SHUTDOWN_DEADLINE_S = 60.0


def shutdown_deadline_s() -> float:
    """The shutdown deadline, s: :data:`SHUTDOWN_DEADLINE_ENV` if set (a number > 0), else 60."""
    text = os.environ.get(SHUTDOWN_DEADLINE_ENV) or str(_SHUTDOWN_DEADLINE_S)
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not value > 0 or math.isinf(value):
        raise CrsValueError(f"{SHUTDOWN_DEADLINE_ENV}: expected a number of seconds > 0, got {text!r}")
    return value


def arm_shutdown_deadline() -> None:
    """Bound the shutdown: if the process still runs :func:`shutdown_deadline_s` s after the request (a call that
    never returns: a wait without a deadline, a publish or a DDS teardown that blocks), the stacks of all its
    Python threads are written to stderr (``faulthandler``: "Timeout (0:01:00)!" and one traceback per thread) and
    it exits with code 1; 10 s later SIGALRM (its default action) ends it even if it hung where faulthandler no
    longer runs (after the interpreter's finalisation). A request of :func:`run_node` (the watcher thread) arms it.
    An unbounded hang becomes a failed exit that names the call it hung in."""
    try:
        deadline = shutdown_deadline_s()
    except CrsValueError as exc:
        os.write(2, f"[crs] {exc}; using {_SHUTDOWN_DEADLINE_S:g} s\n".encode())
        deadline = _SHUTDOWN_DEADLINE_S
    faulthandler.dump_traceback_later(deadline, exit=True)
    signal.alarm(math.ceil(deadline) + 10)


def warm_caller_lookup() -> None:
    """Fill the module cache that rclpy's logger uses to find its caller (``inspect.getframeinfo``), so that a
    node's first log line does not stall its callback.

    The first lookup in a process resolves the real path of every module loaded (``inspect.getmodule``): about
    500 paths, 110 ms on this machine in a chain process, where a later log line costs about 1 ms. Taken in a
    callback (the controller logs its first status change), that stalled the 100 Hz chain of
    ``scripts/bench_latency.py`` for 130 ms and its depth-10 queues dropped 4 joint states. :func:`run_node` calls
    this once the node is built, before it spins; later lookups resolve only modules imported since."""
    inspect.getframeinfo(inspect.currentframe())  # type: ignore[arg-type]


def prepare_spin() -> None:
    """What :func:`run_node` does between building the node and spinning it, so that no callback pays a one-time
    cost of the process: :func:`warm_caller_lookup`."""
    warm_caller_lookup()


def run_node(
    node_factory: Callable[[], NodeT],
    args: list[str] | None = None,
    *,
    run: Callable[[NodeT, ShutdownRequest], int | None] | None = None,
    logger_name: str = "crs",
) -> int:
    """The ``main()`` of every executable: build the node, run it until SIGINT/SIGTERM, tear down in order.

    ``run(node, request)`` (default :func:`default_spin`: :func:`spin_until_shutdown` unless ``CRS_EXECUTOR``
    says ``events``) returns the exit code (None: 0) and must
    return soon after ``request`` is set. See the module docstring for the order and the exit codes.
    """
    request = install_shutdown_handlers()
    request.on_request(arm_shutdown_deadline)
    rclpy.init(args=sys.argv if args is None else args, signal_handler_options=SignalHandlerOptions.NO)
    logger = rclpy.logging.get_logger(logger_name)
    node: NodeT | None = None
    code = 0
    try:
        spin = run or default_spin()
        node = node_factory()
        prepare_spin()
        if not request.requested:
            code = spin(node, request) or 0
    except ExternalShutdownException:
        pass
    except (CrsValueError, ParameterException) as exc:
        logger.error(f"{'cannot start' if node is None else 'stopped'}: {exc}")
        code = 2 if node is None else 1
    finally:
        if node is not None:
            if isinstance(node, GraphNode) and node.published:
                before = {t: n for t, n in sorted(node.published_before_matched.items()) if n}
                node.get_logger().info(f"published {dict(sorted(node.published.items()))}, "
                                       f"before the last subscription matched {before}")
            try:
                node.destroy_node()
            except CrsValueError as exc:
                logger.error(f"shutdown: {exc}")
                code = code or 1
        rclpy.try_shutdown()
    return code
