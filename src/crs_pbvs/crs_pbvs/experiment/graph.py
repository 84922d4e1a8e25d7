"""The in-process node graph on simulated time: the nodes of DESIGN.md section 4 spun in one process,
as fast as the machine allows and deterministic for a seed.

**Clock.** Every node runs with ``use_sim_time`` and the graph owns the clock: it sets the ROS time of
every node's clock directly (``set_ros_time_override``, exactly what the node's ``TimeSource`` does on a
``/clock`` message) instead of publishing ``/clock``, so that no clock message can arrive late. Time jumps
from one timer event to the next (the earliest ``time_until_next_call`` over all timers of the graph).

**Ticks complete before time moves.** After each jump the executor is spun until the graph is quiescent:
no timer is due and, for every topic, every subscribing node has *finished* the callbacks of every
message the graph's nodes published (counted by :class:`crs_common.ros.node.GraphNode`). The nodes
are written so that the order of callbacks inside one tick does not change what they compute (the camera
is triggered by the pose stream, the controller uses the newest estimate older than the joint state), so
two runs with one seed publish bit-identical messages, with either executor. ("Bit-identical" is about
the message fields: the raw CDR bytes on these wheels carry uninitialised alignment padding, so two equal
messages can differ in their padding bytes; the test compares every field, floats by their IEEE bits.)

**Executor.** ``rclpy.experimental.EventsExecutor`` by default (``scripts/bench_executor.py`` measures it
against ``SingleThreadedExecutor`` on this graph; the determinism test checks both give the same bytes). On it a
tick is one ``spin_once`` per due timer and, while deliveries are owed, one ``spin_until_future_complete`` that
the counted callback finishing the last of them ends (:attr:`crs_common.ros.node.DeliveryLedger.on_settled`): the
executor runs a message chain's callbacks back to back in C++ instead of returning to Python after each.

Public API: :class:`InProcessGraph`, :func:`run_in_process`. The pieces it is built from have modules of
their own: the node parameters (:mod:`.parameters`), the ROS-free outcome (:mod:`.outcome`) and the monitor
node (:mod:`.monitor`).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any, Unpack

import rclpy
from rclpy.clock import ROSClock
from rclpy.clock_type import ClockType
from rclpy.context import Context
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy
from rclpy.task import Future
from rclpy.time import Time

from crs_common.ros.node import DeliveryLedger, GraphNode, prepare_spin, tear_down
from crs_common.validation import CrsValueError

from .monitor import GRAPH_MESSAGE_TYPES, IMAGE_MESSAGE_TYPES, GraphMonitor
from .outcome import GraphRun, RunAccumulator, RunResult
from .parameters import ScenarioOverrides, recorder_tf_parameters, scenario_parameters, scenario_with_overrides
from .scenario import Scenario

NODE_NAMES = ("robot_sim", "vision_sim", "pose_estimator", "pbvs_controller", "scene")
EXECUTORS = ("events", "single_threaded")


class GraphError(CrsValueError):
    """The graph cannot be built or driven (bad option, lost or foreign messages, no progress)."""


def _make_executor(kind: str, context: Context) -> Executor:
    if kind == "events":
        return EventsExecutor(context=context)
    if kind == "single_threaded":
        return SingleThreadedExecutor(context=context)
    raise GraphError(f"executor: expected one of {', '.join(EXECUTORS)}, got {kind!r}")


class InProcessGraph(GraphRun):
    """robot_sim, vision_sim, pose_estimator, pbvs_controller and scene (+ a bag recorder, which also writes
    /tf) on one fresh Context.

    ``estimator``, ``pixel_noise`` and ``seed`` override the scenario's fields; ``image_rate`` > 0 (Hz) turns
    on vision_sim's rendered ``/camera/image/compressed`` (monitored and recorded too; :attr:`topics`).
    Use as a context manager or call :meth:`close`. :attr:`nodes` maps node names to the node objects
    (``graph_monitor`` included).
    """

    def __init__(
        self,
        scenario: Scenario,
        *,
        bag_dir: str | Path | None = None,
        executor: str = "events",
        keep_messages: bool = False,
        domain_id: int | None = None,
        tick_timeout: float = 10.0,
        image_rate: float = 0.0,
        **overrides: Unpack[ScenarioOverrides],
    ) -> None:
        from crs_pose_estimation.pose_estimator_node import PoseEstimatorNode
        from crs_robot_sim.robot_sim_node import RobotSimNode
        from crs_vision_sim.vision_sim_node import VisionSimNode

        from ..controller_node import PBVSControllerNode
        from ..scene.scene_node import SceneNode

        self.scenario = scenario_with_overrides(scenario, **overrides)
        if executor not in EXECUTORS:
            raise GraphError(f"executor: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
        self.tick_timeout = float(tick_timeout)
        self.bag_dir = None if bag_dir is None else Path(bag_dir)
        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        self._closed = False
        self._now_ns = 0
        self.nodes: dict[str, Node] = {}
        self._extra_nodes: list[Node] = []
        self._gone_published: Counter[str] = Counter()  # messages published by nodes since removed
        self._baseline: dict[int, Counter[str]] = {}  # per node added late: messages it could never receive
        self._ledger = DeliveryLedger()  # deliveries in flight, kept by the nodes' counters (O(1) per message)
        self._clocks: list[Any] | None = None  # every node's ROS clock, set on each tick
        #: the recorder's write_held: it holds a tick's messages, written when the tick is settled (one batch)
        self._write_held: Callable[[], None] | None = None
        try:
            params = scenario_parameters(self.scenario)
            classes = {
                "robot_sim": RobotSimNode,
                "vision_sim": VisionSimNode,
                "pose_estimator": PoseEstimatorNode,
                "pbvs_controller": PBVSControllerNode,
                "scene": SceneNode,
            }
            if image_rate > 0:
                params["vision_sim"]["image_rate"] = float(image_rate)
            self.topics: dict[str, Any] = {**GRAPH_MESSAGE_TYPES, **(IMAGE_MESSAGE_TYPES if image_rate > 0 else {})}
            sim_time = Parameter("use_sim_time", value=True)
            self._classes: dict[str, Any] = classes
            self._overrides = {
                name: [sim_time, *(Parameter(k, value=v) for k, v in params[name].items())] for name in classes
            }
            for name, cls in classes.items():
                self.nodes[name] = cls(context=self.context, parameter_overrides=self._overrides[name])
            self.accumulator = RunAccumulator(self.scenario)
            self.monitor = GraphMonitor(self.accumulator, keep_messages=keep_messages, topics=self.topics,
                                        context=self.context, parameter_overrides=[sim_time])
            self.nodes["graph_monitor"] = self.monitor
            self.recorder: Any = None
            if self.bag_dir is not None:
                self.recorder = self._make_recorder(self.bag_dir, sim_time)
                self.nodes["bag_recorder"] = self.recorder
                self._write_held = self.recorder.write_held
            self.executor = _make_executor(executor, self.context)
            self._spin_until_settled = self._events_spin_until_settled if executor == "events" else None
            for node in self.nodes.values():
                self.executor.add_node(node)
            self._reset_ledger()
            self._set_clocks(0)
            self._wait_for_matching()
            prepare_spin()  # the process's one-time costs (a node's first log line) before the first callback
            self._settle()
        except BaseException:
            self.close()
            raise
        self._wall_start = time.perf_counter()

    def _make_recorder(self, bag_dir: Path, sim_time: Parameter) -> Any:
        from ..bag.recorder_node import BagRecorderNode

        overrides = [sim_time, Parameter("output", value=str(bag_dir)), Parameter("topics", value=list(self.topics)),
                     *(Parameter(k, value=v) for k, v in recorder_tf_parameters(self.scenario).items())]
        custom = {"scenario": self.scenario.to_yaml(), "run_mode": "in_process"}
        # The monitor already takes every data topic raw: it hands each message to the recorder (a tap), so
        # recording adds no second DDS reader and no executor event per message (scripts/bench_recorder.py).
        recorder = BagRecorderNode(
            context=self.context, parameter_overrides=overrides, custom_data=custom, subscribe=False,
            hold_taps=True,
        )
        self.monitor.set_recorder(recorder)
        return recorder

    def add_tap(self, tap: Callable[[str, bytes], object]) -> None:
        """Hand every raw message the monitor receives also to ``tap(topic, data)`` (after the recorder)."""
        previous = self.monitor.tap
        if previous is None:
            self.monitor.tap = tap
            return

        def both(topic: str, data: bytes) -> None:
            previous(topic, data)
            tap(topic, data)

        self.monitor.tap = both

    # -- clock and progress -------------------------------------------------------------------------------

    @property
    def now(self) -> float:
        """Simulated time, s."""
        return self._now_ns * 1e-9

    @property
    def now_ns(self) -> int:
        return self._now_ns

    def _all_nodes(self) -> list[Node]:
        return [*self.nodes.values(), *self._extra_nodes]

    def add_node(self, node: Node) -> None:
        """Add a node of this graph's :attr:`context` (e.g. a parameter client) to the executor and clock."""
        self._extra_nodes.append(node)
        self._join(node)

    def _join(self, node: Node) -> None:
        if isinstance(node, GraphNode):
            # A late subscriber gets only what is published from now on (plus the one latched message).
            published = self._published()
            baseline: Counter[str] = Counter()
            for sub in node.subscriptions:
                latched = sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                sent = published[sub.topic_name]
                baseline[sub.topic_name] = sent - (1 if latched and sent > 0 else 0)
            self._baseline[id(node)] = baseline
        self.executor.add_node(node)
        self._set_node_clock(node, self._now_ns)
        self._reset_ledger()

    def kill(self, name: str) -> None:
        """Remove a node from the graph and destroy it (its publishers disappear), as a crashed process."""
        node = self.nodes.pop(name, None)
        if node is None:
            raise GraphError(f"kill: no node {name!r} in the graph; nodes: {', '.join(self.nodes)}")
        if isinstance(node, GraphNode):
            self._gone_published.update(node.published)
        self.executor.remove_node(node)
        node.destroy_node()
        self._reset_ledger()

    def respawn(self, name: str) -> Node:
        """Create a killed node of the graph again, with its scenario parameters (as a restarted process)."""
        if name in self.nodes or name not in self._classes:
            raise GraphError(f"respawn: expected a killed node of {', '.join(self._classes)}, got {name!r}")
        node = self._classes[name](context=self.context, parameter_overrides=self._overrides[name])
        self.nodes[name] = node
        self._join(node)
        self._settle()
        return node

    def _set_node_clock(self, node: Node, ns: int) -> None:
        clock = node.get_clock()
        if not isinstance(clock, ROSClock):
            raise GraphError(f"{node.get_name()}: expected a ROS clock (use_sim_time), got {type(clock).__name__}")
        clock.set_ros_time_override(Time(nanoseconds=ns, clock_type=clock.clock_type))

    def _set_clocks(self, ns: int) -> None:
        if self._write_held is not None:
            self._write_held()  # what came before the clocks move (e.g. while matching) is logged at its time
        if self._clocks is None:  # (re)built after a node joins or leaves
            for node in self._all_nodes():
                self._set_node_clock(node, ns)  # checks that each is a ROS clock
            self._clocks = [node.get_clock().handle for node in self._all_nodes()]
        # one stamp for every clock of the tick, set as ROSClock.set_ros_time_override sets it (on the clock's handle)
        now = Time(nanoseconds=ns, clock_type=ClockType.ROS_TIME)._time_handle
        for handle in self._clocks:
            with handle:
                handle.set_ros_time_override(now)
        self._now_ns = ns

    def _graph_nodes(self) -> list[GraphNode]:
        return [n for n in self._all_nodes() if isinstance(n, GraphNode)]

    def _published(self) -> Counter[str]:
        published = Counter(self._gone_published)
        for node in self._graph_nodes():
            published.update(node.published)
        return published

    def _unbalanced(self) -> list[str]:
        """Topics on which some node has not finished every message the graph published (empty: quiescent)."""
        published = self._published()
        problems = []
        for node in self._graph_nodes():
            baseline = self._baseline.get(id(node), Counter())
            for topic in node.subscribed_topics:
                got, sent = node.received[topic], published[topic] - baseline[topic]
                if got > sent:
                    raise GraphError(
                        f"{node.get_name()} received {got} messages on {topic} but the graph published {sent}: "
                        "another process in this ROS_DOMAIN_ID publishes on it (use a domain of your own)"
                    )
                if got < sent:
                    problems.append(f"{node.get_name()} {topic} {got}/{sent}")
        return problems

    def _reset_ledger(self) -> None:
        """Fan-out per topic and deliveries owed, recomputed exactly (after a node joins or leaves)."""
        self._clocks = None
        nodes = self._graph_nodes()
        fanout: Counter[str] = Counter()
        for node in nodes:
            fanout.update(node.subscribed_topics)
            node.ledger = self._ledger
        self._ledger.fanout = dict(fanout)
        published = self._published()
        self._ledger.published = dict(published)
        pending = 0
        for node in nodes:
            baseline = self._baseline.get(id(node), Counter())
            node.ledger_baseline = {topic: baseline[topic] for topic in node.subscribed_topics if baseline[topic]}
            for topic in node.subscribed_topics:
                pending += published[topic] - baseline[topic] - node.received[topic]
        self._ledger.pending = pending
        self._unbalanced()  # a surplus already there raises now; later ones the nodes' counters note in the ledger

    def _quiescent(self, timers: list[Any]) -> bool:
        """No delivery owed and no timer of ``timers`` due. The ledger's count says when nothing is in flight, and
        its surplus check (run by the nodes' counters at each callback) that no foreign message made up for a
        missing one in the count: then every subscribing node has finished every message the graph published
        (the per-topic :meth:`_unbalanced`, in O(1) per message instead of per (node, topic) between spins)."""
        ledger = self._ledger
        if ledger.surplus is not None:
            raise GraphError(ledger.surplus)
        if ledger.pending != 0:  # (< 0 only with a surplus, which is raised above)
            return False
        for timer in timers:
            if not timer.is_canceled():
                left = timer.time_until_next_call()
                if left is not None and left <= 0:
                    return False
        return True

    def _sim_timers(self) -> list[Any]:
        """The running timers on the simulated (ROS) clock; wall-clock timers (a recorder's poll) are not steps."""
        return [
            timer
            for node in self._all_nodes()
            for timer in node.timers
            if not timer.is_canceled() and timer.clock.clock_type == ClockType.ROS_TIME
        ]

    def _settle(self, timers: list[Any] | None = None) -> None:
        """Spin until no timer is due and every published message has been handled by every subscriber.

        ``timers``: the graph's simulated-time timers (default: looked up now). A timer created by a callback
        during the settling cannot be due before time moves (its first call is a period ahead), so the list
        looked up when the tick starts is the list of every timer that can be due in it."""
        if timers is None:
            timers = self._sim_timers()
        deadline = time.monotonic() + self.tick_timeout
        spin_once = self.executor.spin_once
        spin_until = self._spin_until_settled
        ledger, monotonic = self._ledger, time.monotonic
        # _quiescent's first test written out (deliveries owed: spin on); a foreign message is raised by _quiescent
        while (ledger.pending > 0 and ledger.surplus is None) or not self._quiescent(timers):
            if ledger.pending > 0 and spin_until is not None:
                spin_until()
            else:
                spin_once(timeout_sec=0.01)
            if monotonic() > deadline:
                raise GraphError(
                    f"the tick at {self.now:.4f} s did not complete within {self.tick_timeout} s: "
                    f"{', '.join(self._unbalanced()) or 'a timer stays due'}"
                )
        if self._write_held is not None:
            self._write_held()  # the tick's messages, into the bag before step() returns

    def _events_spin_until_settled(self) -> None:
        """Spin the EventsExecutor until the deliveries owed are done (the ledger's ``on_settled``), at most 10 ms: the
        executor runs the callbacks one after another in C++ without returning to Python between them."""
        future: Future = Future()
        ledger = self._ledger

        def settled() -> None:
            ledger.on_settled = None
            future.set_result(None)

        ledger.on_settled = settled
        try:
            self.executor.spin_until_future_complete(future, timeout_sec=0.01)
        finally:
            ledger.on_settled = None

    def _wait_for_matching(self) -> None:
        """Wait until every publisher of the graph matches every subscription of the graph on its topic."""
        expected: Counter[str] = Counter()
        for node in self._graph_nodes():
            expected.update(node.subscribed_topics)
        deadline = time.monotonic() + self.tick_timeout
        while True:
            missing = [
                f"{pub.topic_name} {pub.get_subscription_count()}/{expected[pub.topic_name]}"
                for node in self._graph_nodes()
                for pub in node.publishers
                if pub.topic_name in expected and pub.get_subscription_count() < expected[pub.topic_name]
            ]
            if not missing:
                return
            if time.monotonic() > deadline:
                raise GraphError(f"publishers not matched within {self.tick_timeout} s: {', '.join(missing)}")
            self.executor.spin_once(timeout_sec=0.01)

    def step(self) -> float:
        """Advance to the next timer event of the graph and complete its message chain; returns the time, s."""
        if self._closed:
            raise GraphError("step: the graph is closed")
        timers = self._sim_timers()
        waits = [w for w in (timer.time_until_next_call() for timer in timers) if w is not None]
        if not waits:
            raise GraphError("step: no timer is running in the graph, simulated time cannot advance")
        self._set_clocks(self._now_ns + max(0, min(waits)))
        self._settle(timers)
        return self.now

    def step_until(self, condition: Callable[[], bool], timeout_sim_s: float) -> bool:
        """Step until ``condition()`` holds (True) or ``timeout_sim_s`` of simulated time pass (False)."""
        end = self._now_ns + round(timeout_sim_s * 1e9)
        while not condition():
            if self._now_ns >= end:
                return False
            self.step()
        return True

    def spin_until(self, condition: Callable[[], bool], timeout_s: float = 10.0) -> bool:
        """Spin the executor *without* advancing simulated time (services, parameter calls) until condition()."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        self._settle()
        return True

    def run(
        self,
        duration: float | None = None,
        progress: Callable[[float, float, float, str], None] | None = None,
        progress_period: float = 0.5,
    ) -> RunResult:
        """Run for ``duration`` s of simulated time (default: the scenario's) and return the result.

        ``progress(t_s, translation_error_m, rotation_error_rad, controller_status)`` is called every
        ``progress_period`` s of simulated time.
        """
        end_ns = self._now_ns + round((self.scenario.duration if duration is None else duration) * 1e9)
        next_report = self._now_ns
        while self._now_ns < end_ns:
            self.step()
            if progress is not None and self._now_ns >= next_report:
                next_report += round(progress_period * 1e9)
                progress(self.now, *self.accumulator.latest_errors(), self.accumulator.status)
        return self.result()

    def result(self) -> RunResult:
        """The run so far as a :class:`RunResult`."""
        wall = time.perf_counter() - self._wall_start
        published = self._published()
        counts = {t: int(published[t]) for t in self.topics}
        return self.accumulator.result(self.now, wall, bag_dir=self.bag_dir, message_counts=counts)

    # -- teardown -----------------------------------------------------------------------------------------

    def close(self) -> None:
        """Finalise the bag, destroy the nodes and shut the context down (idempotent)."""
        if self._closed:
            return
        self._closed = True
        recorder = getattr(self, "recorder", None)
        if recorder is not None:
            recorder.close()
        tear_down(self.context, getattr(self, "executor", None), self._all_nodes())


def run_in_process(
    scenario: Scenario,
    *,
    bag_dir: str | Path | None = None,
    progress: Callable[[float, float, float, str], None] | None = None,
    executor: str = "events",
    **overrides: Unpack[ScenarioOverrides],
) -> RunResult:
    """Build the graph for ``scenario``, run it for ``scenario.duration`` s of simulated time, close it.

    ``overrides``: ``estimator``, ``pixel_noise``, ``seed`` (:class:`.parameters.ScenarioOverrides`).
    """
    with InProcessGraph(scenario, bag_dir=bag_dir, executor=executor, **overrides) as graph:
        return graph.run(progress=progress)

