"""bag_recorder node: records topics of the ROS graph, as raw CDR, into a rosbag2 MCAP bag (thin adapter).

Subscribes with ``raw=True`` (the bytes as they came over the wire; DESIGN.md section 6) to the topics
its parameters select (``recording.select_topics``): the listed topics of DESIGN.md section 4 are
subscribed at once (their types are known), any other topic when the graph announces it (a wall-clock
timer polls ``get_topic_names_and_types``). The subscription QoS adapts to the publishers (reliable
unless one is best-effort, transient-local if all are, as rosbag2 does); the publishers' offered QoS
and the type hash go into the bag when the topic's first message arrives. (The middleware's
message-lost event is not used: on these wheels a destroyed subscription with that event handler makes
a later spin fail with ``InvalidHandle``; the reliable, deep subscription queue is what prevents loss.)

Log time = receive time on the node clock (simulated time under ``use_sim_time``). Publish time = the
sender's DDS source timestamp when the node is built with ``message_info=True`` (``main()`` does, it
spins a SingleThreadedExecutor); otherwise the log time, because ``rclpy.experimental.EventsExecutor``
on these wheels fails ("SystemError: null argument to internal routine") on subscriptions whose callback
takes the message info, and in simulated time the wall-clock source timestamp would mean nothing.
With ``tf:=true`` each recorded ``/joint_states`` message also yields a ``/tf`` message
(``tf2_msgs/msg/TFMessage`` of the same stamp and log time: ``base_link -> tool0 -> camera_optical_frame``,
``base_link -> object`` from ``tf_hand_eye`` and ``tf_object_pose``; ``crs_pbvs.scene.tf``), written into
the bag only (there are no tf2 wheels, and nothing else here subscribes to /tf).
``close()`` finalises the bag; in ``main()`` SIGINT and SIGTERM do (exit 0, bag complete). A write error (full disk) is
logged and raised from the callback at once: the recording stops visibly, and the bag up to the last
complete chunk is recoverable with ``repair_bag``.

Usable inside another process's executor (the in-process graph adds it next to its nodes: it is a
``GraphNode``, so the graph waits until it has written every message of a tick), as a tap
(``subscribe=False``: a process that already takes every message raw hands them to ``record()``, which
saves the extra DDS reader and executor event per message; with ``hold_taps=True`` the tap's messages are held and
written in one batch by ``write_held()``, which the in-process graph calls at the end of each tick of simulated
time: the same bag, the writer's per-message work once per tick), and on its own as
``bag_recorder_node --ros-args -p output:=bags/run1 -p compression:=zstd``.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from typing import Any

import rclpy
from rclpy.clock import Clock, ClockType

from crs_common.ros import interfaces as itf
from crs_common.ros.node import GraphNode, ParamSpec, ShutdownRequest, clock_ns, run_node, spin_until_shutdown
from crs_common.se3 import euler_to_T
from crs_common.validation import CrsValueError, as_float_array
from crs_pbvs.bag.errors import BagError, BagWriteError
from crs_pbvs.bag.msgdefs import message_definition
from crs_pbvs.bag.qos import QosProfile, adapted_profile
from crs_pbvs.bag.reader import message_class
from crs_pbvs.bag.recording import (
    GRAPH_TOPIC_TYPES,
    RecorderConfig,
    make_recorder_config,
    select_topics,
    wanted,
)
from crs_pbvs.bag.ros_qos import offered_profiles, to_rclpy_qos
from crs_pbvs.bag.writer import BagWriter, profiles_yaml
from crs_pbvs.scene.tf import TF_TOPIC, TF_TYPE, JointStateTf
from crs_vision_sim.object_model import DEFAULT_OBJECT_POSE

PARAMETERS = (
    ParamSpec("output", "", "bag folder to create (must not exist); empty: bags/rosbag2_<date>-<time>", read_only=True),
    ParamSpec("topics", list(GRAPH_TOPIC_TYPES), "topics to record (absolute names)", read_only=True),
    ParamSpec("topic_regex", "", "also record topics whose name matches this regular expression", read_only=True),
    ParamSpec("exclude_regex", "", "never record topics whose name matches this regular expression", read_only=True),
    ParamSpec("all_topics", False, "record every message topic of the graph", read_only=True),
    ParamSpec("compression", "none", "MCAP chunk compression: none or zstd", read_only=True),
    ParamSpec("custom_data", [""], "key=value strings stored in metadata.yaml custom_data", read_only=True),
    ParamSpec("chunk_size", 1024 * 1024, "MCAP chunk size, bytes", 1024, 2**30, read_only=True),
    ParamSpec("flush_interval", 1.0, "longest wall-clock time a chunk stays in memory, s", 0.001, 3600.0, True),
    ParamSpec("fsync", True, "fsync every written chunk (survives a power cut)", read_only=True),
    ParamSpec("discovery_period", 0.5, "period of the graph poll for new topics, wall-clock s", 0.01, 60.0, True),
    ParamSpec("queue_depth", 1000, "subscription queue depth, messages", 1, 100_000, read_only=True),
    ParamSpec("tf", False, "also write /tf from each /joint_states (base_link, tool0, camera_optical_frame, object)",
              read_only=True),
    ParamSpec("tf_hand_eye", [0.0] * 6, "/tf: T_tool0_camera as [x y z (m), phi alpha psi (rad, ZYX Euler)]",
              read_only=True),
    ParamSpec("tf_object_pose", [float(v) for v in DEFAULT_OBJECT_POSE],
              "/tf: T_base_object as [x y z (m), phi alpha psi (rad, ZYX Euler)]", read_only=True),
    ParamSpec("tf_period", 0.0, "/tf: shortest time between two messages (0: one per joint state), s", 0.0, 60.0,
              read_only=True),
)
#: /tf as tf2 offers it (reliable, volatile, depth 100).
TF_QOS = QosProfile(depth=itf.TF.qos.depth)
#: Types of the table's topics that the recorder subscribes to (/tf it writes itself, from /joint_states).
_SUBSCRIBED_TYPES = {name: t.type_name for name, t in itf.TOPICS.items() if t is not itf.TF}


def _joint_state_tf(values: dict[str, Any]) -> JointStateTf | None:
    if not values["tf"]:
        return None
    hand_eye = as_float_array(values["tf_hand_eye"], (6,), "tf_hand_eye [x y z phi alpha psi]", BagError)
    object_pose = as_float_array(values["tf_object_pose"], (6,), "tf_object_pose [x y z phi alpha psi]", BagError)
    return JointStateTf(euler_to_T(hand_eye), euler_to_T(object_pose), round(float(values["tf_period"]) * 1e9))


class BagRecorderNode(GraphNode):
    """The recorder; see the module docstring. ``custom_data`` (kwarg) is merged into the parameter's."""

    def __init__(
        self,
        *,
        custom_data: Mapping[str, str] | None = None,
        node_name: str = "bag_recorder",
        message_info: bool = False,
        subscribe: bool = True,
        hold_taps: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(node_name, PARAMETERS, **kwargs)
        if hold_taps and subscribe:
            raise BagError("hold_taps: only for a tap (subscribe=False)")
        self._message_info = message_info
        self._subscribe_enabled = subscribe
        self._taps: dict[str, Callable[..., None]] = {}
        self._hold = hold_taps
        self._held: list[tuple[str, bytes, int | None]] = []  # (topic, CDR, publish time) of write_held
        self._held_ns = 0  # the node clock's time when the first of them came
        self.config: RecorderConfig = make_recorder_config(self.parameter_values(), custom_data)
        self._tf = _joint_state_tf(self.parameter_values())
        self.writer = BagWriter(
            self.config.output,
            compression=self.config.compression,
            custom_data=self.config.custom_data,
            chunk_size=self.config.chunk_size,
            fsync=self.config.fsync,
            flush_interval_s=self.config.flush_interval_s,
        )
        self.error: BagError | None = None
        self.problems: dict[str, str] = {}  # wanted topics that cannot be recorded, with the reason
        self._types: dict[str, str] = {}  # subscribed topic -> pkg/msg/Type
        self._registered: set[str] = set()
        self._subscriptions: list[Any] = []
        self._closed = False
        for topic in self.config.topics:  # known topics at once: nothing is missed
            if topic in _SUBSCRIBED_TYPES:
                if subscribe:
                    self._subscribe(topic, _SUBSCRIBED_TYPES[topic])
                else:  # a tap: listed in the bag even if no message comes
                    self._types[topic] = _SUBSCRIBED_TYPES[topic]
        self._load_definitions()
        self._discover()
        self._timer = self.create_timer(
            self.config.discovery_period_s, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        # At low message rates a chunk is written by this wall-clock timer; under simulated time the
        # messages themselves close chunks (a wall-clock timer would add events to a simulated-time graph).
        self._flush_timer = None
        if not self.get_parameter("use_sim_time").value:
            self._flush_timer = self.create_timer(
                self.config.flush_interval_s, self._flush, clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        self._check_done()
        self.get_logger().info(f"recording {len(self._types)} topics to {self.writer.path}")

    def _load_definitions(self) -> None:
        """Read the definitions of the listed topics' types now (cached), not at their first messages mid-run, and
        format the QoS their publishers offer now (cached YAML: what their channels will most likely be given)."""
        for type_name in sorted({*self._types.values(), *([TF_TYPE] if self._tf else [])}):
            message_definition(type_name)
        for offered in {tuple(offered_profiles(self, topic)) for topic in self._types} | {(TF_QOS,)}:
            if offered:
                profiles_yaml(offered)

    def _flush(self) -> None:
        """Write a chunk that has waited ``flush_interval`` s (a write error stops the recording visibly)."""
        if self._closed:
            return
        try:
            self.writer.flush_if_due()
        except BagWriteError as exc:
            if self.error is None:
                self.error = exc
                self.get_logger().error(f"recording stopped: {exc}")
            raise

    # -- discovery -------------------------------------------------------------------------------------
    def _discover(self) -> None:
        if self._closed or not self._subscribe_enabled:
            return
        available = {name: types for name, types in self.get_topic_names_and_types() if name not in self._types}
        for choice in select_topics(self.config, available):
            if choice.type_name is None:
                if self.problems.get(choice.name) != choice.problem:
                    self.get_logger().warning(f"{choice.name}: {choice.problem}")
                    self.problems[choice.name] = choice.problem or ""
                continue
            self._subscribe(choice.name, choice.type_name)
        self._check_done()

    def _check_done(self) -> None:
        done = self.config.fixed_topics_only and all(t in self._types for t in self.config.topics)
        if done or not self._subscribe_enabled:
            timer = getattr(self, "_timer", None)
            if timer is not None:
                timer.cancel()

    def _subscribe(self, topic: str, type_name: str) -> None:
        cls = message_class(type_name)
        if cls is None:
            if topic not in self.problems:
                self.problems[topic] = f"type {type_name} is not installed; not recorded"
                self.get_logger().warning(f"{topic}: {self.problems[topic]}")
            return
        latched = topic in itf.TOPICS and itf.TOPICS[topic].qos.latched
        profile = adapted_profile(offered_profiles(self, topic), self.config.queue_depth, latched_if_unknown=latched)
        qos = to_rclpy_qos(profile)
        sub = self.create_subscription(cls, topic, self._on_message(topic), qos, raw=True)
        self._subscriptions.append(sub)
        self._types[topic] = type_name
        self.subscribed_topics.add(topic)

    def _register(self, topic: str) -> None:
        self.writer.add_topic(topic, self._types[topic], offered_profiles(self, topic))
        self._registered.add(topic)

    def _register_once(self, topic: str) -> None:
        """Add ``topic``'s channel to the bag at its first message (with the QoS its publishers offer then)."""
        if topic not in self._registered:
            self._register(topic)

    # -- messages --------------------------------------------------------------------------------------
    def record(self, topic: str, data: bytes, type_name: str | None = None, publish_time_ns: int = 0) -> bool:
        """Record one message handed over by the caller (a tap) instead of a subscription of our own.

        For a process that already takes every message raw (the in-process graph's monitor): built with
        ``subscribe=False`` the recorder adds no DDS reader and no executor event per message; the bytes,
        the log time (node clock) and the bag are the same. Topics the parameters do not select are
        ignored (returns False, as after :meth:`close`); ``type_name`` is needed for topics outside DESIGN.md
        section 4. With ``hold_taps=True`` the message is held until :meth:`write_held` (or :meth:`close`).
        """
        tap = None if self._closed else self._taps.get(topic) or self.tap_callback(topic, type_name)
        if tap is None:
            return False
        tap(data, publish_time_ns)
        return True

    def tap_callback(self, topic: str, type_name: str | None = None) -> Callable[..., None] | None:
        """``callback(data, publish_time_ns=0)``: :meth:`record` of ``topic`` (None: a topic not recorded), for a tap
        that hands over the messages of one topic and looks this up once."""
        tap = self._taps.get(topic)
        if tap is None:
            if self._closed or not wanted(self.config, topic):
                return None
            type_name = type_name or self._types.get(topic) or _SUBSCRIBED_TYPES.get(topic)
            if type_name is None:
                raise BagWriteError(f"{self.writer.path}: type of {topic} unknown; pass type_name='pkg/msg/Type'")
            self._types[topic] = type_name
            tap = self._taps[topic] = self._hold_callback(topic) if self._hold else self._write_callback(topic)
        return tap

    def write_held(self) -> None:
        """Write the messages the taps hold (``hold_taps=True``) in one batch, logged at the time the first came.

        For an owner whose node clock stands still between the messages and this call: the in-process graph calls
        it at the end of each tick of simulated time (before the clocks move), so the log times are those of
        :meth:`record` and the bag is the same, with the per-message work of the writer done once per tick
        (``BagWriter.write_batch``). A clock that moved since the first held message raises (the log time would
        be wrong); the messages stay held and :meth:`close` writes them."""
        held = self._held
        if not held or self._closed:
            return
        now_ns = clock_ns(self.get_clock())
        if now_ns != self._held_ns:
            raise BagWriteError(
                f"{self.writer.path}: {len(held)} held messages came at {self._held_ns} ns but the node clock is at "
                f"{now_ns} ns: write_held() must be called before the clock moves"
            )
        self._write_held()

    def _write_held(self) -> None:
        batch = self._held.copy()
        self._held.clear()  # a failed write is not repeated: the writer refuses more after it
        try:
            self.writer.write_batch(batch, self._held_ns)
        except BagWriteError as exc:
            self._stopped(exc)
            raise

    def _stopped(self, exc: BagWriteError) -> None:
        """A write failed: the recording stops visibly (logged once; the caller raises)."""
        if self.error is None:
            self.error = exc
            self.get_logger().error(f"recording stopped: {exc}")

    def _hold_callback(self, topic: str) -> Callable[..., None]:
        """A held tap's ``callback(data, publish_time_ns=0)``: the message (and its /tf) kept for :meth:`write_held`."""
        clock = self.get_clock()
        held = self._held
        hold = held.append
        received = self.received
        tf = self._tf if topic == itf.JOINT_STATES.name else None
        registered = False

        def on_message(data: bytes, publish_ns: int = 0) -> None:
            nonlocal registered
            if self._closed:
                return  # a message still queued when the bag was closed on shutdown
            received[topic] += 1
            try:
                if not registered:
                    self._register_once(topic)
                    registered = True
                if not held:
                    self._held_ns = clock_ns(clock)
                hold((topic, data, publish_ns or None))
                if tf is not None:
                    item = self._tf_message(tf, data)
                    if item is not None:
                        hold((TF_TOPIC, item[1], item[0]))
            except BagWriteError as exc:  # a channel could not be added (the writer failed)
                self._stopped(exc)
                raise

        return on_message

    def _on_message(self, topic: str) -> Callable[..., None]:
        on_message = self._write_callback(topic)

        def on_message_info(data: bytes, info: Any) -> None:
            on_message(data, int(info["source_timestamp"]))

        return on_message_info if self._message_info else on_message

    def _write_callback(self, topic: str) -> Callable[..., None]:
        clock = self.get_clock()
        write = self.writer.write
        count_received = self.count_received
        received = self.received
        tapped = not self._subscribe_enabled  # a tap's topics are no subscriptions of this node: counted here only
        tf = self._tf if topic == itf.JOINT_STATES.name else None
        registered = False  # this topic's channel is in the bag (added at its first message, with the offered QoS)

        def on_message(data: bytes, publish_ns: int = 0) -> None:
            nonlocal registered
            try:
                if not registered:
                    self._register_once(topic)
                    registered = True
                log_ns = clock_ns(clock)
                write(topic, data, log_ns, publish_ns or log_ns)
                if tf is not None:
                    item = self._tf_message(tf, data)
                    if item is not None:
                        write(TF_TOPIC, item[1], log_ns, item[0])
            except BagWriteError as exc:
                if self._closed:
                    return  # a message still queued when the bag was closed on shutdown
                self._stopped(exc)
                raise
            finally:
                if tapped:
                    received[topic] += 1
                else:
                    count_received(topic)

        return on_message

    def _tf_message(self, tf: JointStateTf, joint_state_cdr: bytes) -> tuple[int, bytes] | None:
        """(stamp ns, /tf CDR) of a recorded joint state, or None (within ``tf_period``, or a bad message: logged)."""
        try:
            item = tf(joint_state_cdr)
        except CrsValueError as exc:
            self.get_logger().error(f"no /tf for a /joint_states message: {exc}", throttle_duration_sec=1.0)
            return None
        if item is not None and TF_TOPIC not in self._registered:
            self.writer.add_topic(TF_TOPIC, TF_TYPE, [TF_QOS])
            self._registered.add(TF_TOPIC)
        return item

    # -- state and closing -----------------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, str]:
        """Subscribed topics -> ``pkg/msg/Type``."""
        return dict(self._types)

    @property
    def message_counts(self) -> dict[str, int]:
        return self.writer.message_counts

    def close(self) -> None:
        """Stop recording and finalise the bag (idempotent). Topics without messages are listed too."""
        if self._closed:
            return
        if self._held and not self.writer.closed and self.error is None:
            try:
                self._write_held()
            except BagError as exc:
                self.error = self.error or exc
        self._closed = True
        self._timer.cancel()
        if self._flush_timer is not None:
            self._flush_timer.cancel()
        for sub in self._subscriptions:
            self.destroy_subscription(sub)
        self._subscriptions.clear()
        if self.writer.closed:
            return
        try:
            for topic in self._types:
                if topic not in self._registered:
                    self._register(topic)
        except BagError as exc:
            self.error = self.error or exc
        md = self.writer.close()
        self.get_logger().info(f"bag {self.writer.bag_dir} closed: {md.message_count} messages")

    def destroy_node(self) -> None:
        try:
            self.close()
        finally:
            super().destroy_node()


def _record(node: BagRecorderNode, request: ShutdownRequest) -> int:
    """Spin the recorder until SIGINT/SIGTERM; a write failure ends it with exit code 1."""
    try:
        spin_until_shutdown(node, request)
    except BagWriteError as exc:
        rclpy.logging.get_logger("bag_recorder").error(f"recording failed: {exc}")
        return 1
    return 0


def main(args: list[str] | None = None) -> int:
    """``bag_recorder_node``: record until SIGINT/SIGTERM; exit 0, 1 if a write failed, 2 if it cannot start.

    The shutdown path of every executable (``run_node``): the signal handlers raise nothing, so a signal
    never lands inside a chunk write (which would leave a chunk on disk but not in the MCAP index); the
    executor stops, then ``destroy_node`` closes the bag, then the context is shut down.
    """
    return run_node(lambda: BagRecorderNode(message_info=True), args, run=_record, logger_name="bag_recorder")


if __name__ == "__main__":
    sys.exit(main())
