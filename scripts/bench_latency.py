"""Multi-process latency (issue 12 item 4): image -> estimate -> command across three processes at 100 Hz (``--rate``).

Two chains run in the same run, in interleaved blocks of frames, so both see the same machine load:

- **graph**: ``vision_sim_node -> pose_estimator_node -> pbvs_controller_node`` (the real executables, the
  default scenario's parameters, ``camera_rate`` 100 Hz);
- **relay**: three bare rclpy processes (this script with ``--relay-stage``) on ``/latency_relay/...`` topics, the
  same hops, message types, QoS and executor (the nodes' ``run_node`` and its spin loop) doing no work: raw
  subscriptions, and per hop one message serialised at start-up whose stamp is patched in the bytes:
  PoseStamped -> PolygonStamped, PolygonStamped -> PoseStamped, PoseStamped (+ JointState) -> Float64MultiArray.

The probe (this process) is the source and the sink. Every 10 ms it publishes ``/camera/pose`` (the camera at
the scenario's start, fixed) stamped with the wall time of a 10 ms grid, and records the wall time just before
the publish. The controller computes a command on each joint state (it is clocked by ``/joint_states``, as
from robot_sim), so the probe plays the robot's part for the last hop: when the estimate of a frame arrives
(``/object_pose``, stamped with the image time), it publishes ``/joint_states`` stamped 1 us after that image,
and the controller answers with ``/joint_velocity_controller/commands``. A command has no header: commands are
matched to joint states by order within each block (one writer, reliable QoS, so in order; see
``Chain.command_arrivals``); for the graph the ``/pbvs/error``
published beside each command carries the image stamp and checks that the command used that frame's
estimate (counted as ``stale`` otherwise). The latency of a frame is the command's arrival at the probe minus
the camera pose's publish time: five DDS deliveries (pose -> camera, features -> estimator, estimate -> probe,
joint state -> controller, command -> probe), the same five in both chains.

Each block waits for its commands (until the chain is quiet for 1 s, at most 15 s) before the next starts; a
frame is dropped when no command for it has arrived by the end of its block's wait (p50/p99 are over the frames
answered). ``without_estimate`` counts the dropped frames whose estimate never reached the probe (lost before
the controller), ``stale`` the graph's commands computed from an older estimate (the joint state overtook the
estimate). ``CPU per frame`` is each process's user + system time over the measured blocks divided by the
frames of its chain (the work each chain costs the machine). The script exits 1 if the graph dropped a frame,
2 if the p99 ratio misses ``--limit``, 3 if the relay chain dropped a frame (its p99 is then no floor: the ratio is
reported as not a measure).
``--profile N`` instead calls each node's callback N times in this process and prints the median cost against
the relay's and a cProfile of each. ``--trace DIR`` (the stall detector) records in every process, the probe
included, each publish and each take with DDS's source and reception timestamps, the garbage collections over
1 ms and the page faults, and prints for each frame later than ``--stall-ms`` (or lost) the hop that took the
time: the DDS delivery, a stage's executor (received, not yet taken) or its callback. What it found (session 7):
the controller's first log line held its callback 130 ms (``run_node`` now pays that before the spin:
``prepare_spin``), and twice a whole stage stopped receiving for about 330 ms (DDS reception timestamps late
too; no collection or log line then; not explained); either way the depth-10 queues overwrote frames.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

RELAY_PREFIX = "/latency_relay"
JOINT_STATE_OFFSET_NS = 1_000  # the joint state follows its image by 1 us (the controller takes older estimates)


# -- the relay processes --------------------------------------------------------------------------------------


def relay_stage(stage: int) -> int:
    """One bare relay process (stage 1, 2 or 3): the graph nodes' executable path (``run_node``: the same
    executor, spin loop and QoS), raw subscriptions and, per hop, one message of the graph's type
    serialised once at start-up whose header stamp is patched in the bytes (CDR: the stamp follows the 4-byte
    encapsulation header), so that a hop costs DDS and the executor only: the floor of the same hops."""
    import rclpy
    from geometry_msgs.msg import Point32, PolygonStamped, PoseStamped
    from rclpy.node import Node
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from crs_common.ros import interfaces as itf
    from crs_common.ros.node import qos_profile, run_node

    def name(topic: Any) -> str:
        return RELAY_PREFIX + topic.name

    def make_node() -> Node:
        node = rclpy.create_node(f"latency_relay_{stage}")

        def relay(sub_topic: Any, pub_topic: Any, template: Any) -> None:
            """On every message of sub_topic: publish template (its stamp set to the message's) on pub_topic."""
            out = bytearray(serialize_message(template))
            pub = node.create_publisher(pub_topic.msg_type(), name(pub_topic), qos_profile(pub_topic))

            def on_message(data: bytes) -> None:
                out[4:12] = data[4:12]  # builtin_interfaces/Time: int32 sec, uint32 nanosec
                pub.publish(bytes(out))

            node.create_subscription(sub_topic.msg_type(), name(sub_topic), on_message, qos_profile(sub_topic),
                                     raw=True)  # fmt: skip

        if stage == 1:  # camera: PoseStamped -> PolygonStamped of 8 points (u, v, 0)
            features = PolygonStamped()
            features.header.frame_id = itf.FEATURES.frame_id
            features.polygon.points = [Point32(x=320.0 + j, y=240.0 + j, z=0.0) for j in range(8)]
            relay(itf.CAMERA_POSE, itf.FEATURES, features)
        elif stage == 2:  # estimator: PolygonStamped -> PoseStamped
            pose = PoseStamped()
            pose.header.frame_id = itf.OBJECT_POSE.frame_id
            pose.pose.position.z = 0.35
            pose.pose.orientation.w = 1.0
            relay(itf.FEATURES, itf.OBJECT_POSE, pose)
        else:  # controller: keeps the newest PoseStamped; on each JointState -> Float64MultiArray of 5 values
            command = serialize_message(Float64MultiArray(data=[0.0] * 5))
            pub = node.create_publisher(Float64MultiArray, name(itf.JOINT_COMMANDS), qos_profile(itf.JOINT_COMMANDS))
            latest: list[bytes] = []

            def on_estimate(data: bytes) -> None:
                latest[:] = [data]

            def on_joint_state(data: bytes) -> None:
                pub.publish(command)

            node.create_subscription(PoseStamped, name(itf.OBJECT_POSE), on_estimate, qos_profile(itf.OBJECT_POSE),
                                     raw=True)  # fmt: skip
            node.create_subscription(JointState, name(itf.JOINT_STATES), on_joint_state,
                                     qos_profile(itf.JOINT_STATES), raw=True)  # fmt: skip
        return node

    return run_node(make_node, [], logger_name=f"latency_relay_{stage}")


# -- where the time goes: the three nodes' callbacks in one process ------------------------------------------------


def profile_callbacks(calls: int, top: int) -> int:
    """Each node's callback of the chain called directly ``calls`` times (publishing to no one), against the
    relay's no-op conversion + publish of the same message type: median wall time per call and the functions
    that take the time (cProfile, cumulative)."""
    import cProfile
    import pstats

    import rclpy
    from geometry_msgs.msg import Point32, PolygonStamped
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message, serialize_message

    import crs_common.ros.conversions as rc
    from crs_common.ros import interfaces as itf
    from crs_common.ros.cdr_write import with_stamp
    from crs_pbvs.controller_node import PBVSControllerNode
    from crs_pbvs.experiment.parameters import scenario_parameters
    from crs_pbvs.experiment.scenario import load_scenario
    from crs_pose_estimation.pose_estimator_node import PoseEstimatorNode
    from crs_robot_sim.kinematics import JOINT_NAMES, forward_kinematics
    from crs_vision_sim.vision_sim_node import VisionSimNode

    scenario = load_scenario().replace(camera_rate=100.0)
    params = scenario_parameters(scenario)
    context = rclpy.Context()
    rclpy.init(context=context)

    def overrides(name: str) -> list[Parameter]:
        return [Parameter(k, value=v) for k, v in params[name].items()]

    vision = VisionSimNode(context=context, parameter_overrides=overrides("vision_sim"))
    estimator = PoseEstimatorNode(context=context, parameter_overrides=overrides("pose_estimator"))
    controller = PBVSControllerNode(context=context, parameter_overrides=overrides("pbvs_controller"))
    relay = rclpy.create_node("latency_profile_relay", context=context)
    relay_pub = relay.create_publisher(PolygonStamped, RELAY_PREFIX + itf.FEATURES.name, 10)
    q = np.asarray(scenario.initial_joint_positions, dtype=float)
    T_base_camera = forward_kinematics(q) @ scenario.T_tool0_camera
    T_camera_object = np.linalg.inv(T_base_camera) @ scenario.T_base_object
    estimator._on_camera_info(rc.camera_info_msg(scenario_camera_info(vision), 0, itf.CAMERA_INFO.frame_id))
    uv = rc.polygon_to_features(deserialize_message(vision_features(vision, T_base_camera), PolygonStamped))
    t0 = 10**18

    def stamp(k: int) -> int:
        return t0 + k * 10_000_000

    # the nodes take their chain inputs raw: each call gets the serialised message, its stamp patched in the bytes
    camera_pose = serialize_message(rc.T_to_pose_stamped(T_base_camera, 0, itf.CAMERA_POSE.frame_id))
    features = serialize_message(rc.features_to_polygon(uv, 0, itf.FEATURES.frame_id))
    estimate = serialize_message(rc.T_to_pose_stamped(T_camera_object, 0, itf.OBJECT_POSE.frame_id))
    joints = serialize_message(rc.joint_state(JOINT_NAMES, q, np.zeros(5), 0))

    def call_vision(k: int) -> None:
        vision._on_camera_pose(with_stamp(camera_pose, stamp(k)))

    def call_estimator(k: int) -> None:
        estimator._on_features(with_stamp(features, stamp(k)))

    entry: list[float] = []  # where a case's critical path begins, if not at its call (the controller's joint state)

    def call_controller(k: int) -> None:
        controller._on_estimate(with_stamp(estimate, stamp(k)))
        data = with_stamp(joints, stamp(k) + JOINT_STATE_OFFSET_NS)
        entry.append(time.perf_counter())
        controller._on_joint_state(data)

    def call_relay(k: int) -> None:
        msg = rc.T_to_pose_stamped(T_base_camera, stamp(k), itf.CAMERA_POSE.frame_id)
        out = PolygonStamped(header=msg.header)
        out.polygon.points = [Point32(x=float(msg.pose.position.x), y=float(j), z=0.0) for j in range(8)]
        relay_pub.publish(out)

    cases = {"relay stage 1 (baseline)": call_relay, "vision_sim _on_camera_pose": call_vision,
             "pose_estimator _on_features": call_estimator,
             "pbvs_controller _on_estimate + _on_joint_state": call_controller}  # fmt: skip
    # the critical publish of each stage: the message the next hop of the chain waits for
    critical = {"relay stage 1 (baseline)": relay_pub, "vision_sim _on_camera_pose": vision._pub_features,
                "pose_estimator _on_features": estimator._pub_pose,
                "pbvs_controller _on_estimate + _on_joint_state": controller._pub_command}  # fmt: skip
    medians, to_critical = {}, {}
    for name, fn in cases.items():
        for k in range(20):  # warm-up
            fn(k)
        times, splits = [], []
        pub = critical[name]
        publish = pub.publish
        marks: list[float] = []

        def marked(msg: Any, publish: Any = publish, marks: list[float] = marks) -> None:
            marks.append(time.perf_counter())  # the critical publish begins (the next hop's message is ready)
            publish(msg)

        pub.publish = marked  # type: ignore[method-assign]
        try:
            for k in range(calls):
                marks.clear()
                entry.clear()
                t = time.perf_counter()
                fn(1000 + k)
                times.append(time.perf_counter() - t)
                if marks:
                    splits.append(marks[-1] - (entry[-1] if entry else t))
        finally:
            pub.publish = publish  # type: ignore[method-assign]
        medians[name] = float(np.median(times)) * 1e6
        to_critical[name] = float(np.median(splits)) * 1e6 if splits else float("nan")
    base = medians["relay stage 1 (baseline)"]
    print(f"callback cost per call, median of {calls} (load average {os.getloadavg()[0]:.1f}); the critical path: the "
          f"callback's entry (the controller's: its joint state's) to the publish the next hop waits for:")
    for name, us in medians.items():
        print(f"  {name:48s} {us:9.1f} us  {us / base:6.1f} x relay  (critical path {to_critical[name]:7.1f} us)")
    for name, fn in cases.items():
        if name.startswith("relay"):
            continue
        prof = cProfile.Profile()
        prof.enable()
        for k in range(calls):
            fn(5000 + k)
        prof.disable()
        print(f"\n--- {name}: top {top} by cumulative time ---")
        pstats.Stats(prof).sort_stats("cumulative").print_stats(top)
        print(f"\n--- {name}: top {top} by own time ---")
        pstats.Stats(prof).sort_stats("tottime").print_stats(top)
    for node in (vision, estimator, controller, relay):
        node.destroy_node()
    context.try_shutdown()
    return 0


def scenario_camera_info(vision: Any) -> Any:
    return vision._told_camera().camera_info()


def vision_features(vision: Any, T_base_camera: np.ndarray) -> Any:
    """The features vision_sim publishes for one camera pose (serialised; its own publisher, captured)."""
    from rclpy.serialization import serialize_message

    import crs_common.ros.conversions as rc
    from crs_common.ros import interfaces as itf

    captured: list[Any] = []
    publish = vision._pub_features.publish
    vision._pub_features.publish = captured.append
    try:
        msg = rc.T_to_pose_stamped(T_base_camera, 10**17, itf.CAMERA_POSE.frame_id)
        vision._on_camera_pose(serialize_message(msg))
    finally:
        vision._pub_features.publish = publish
    return captured[0]


# -- the probe --------------------------------------------------------------------------------------------------


@dataclass
class Chain:
    """One chain's topics, seen from the probe, and what it measured."""

    name: str
    prefix: str
    sent: dict[int, int] = field(default_factory=dict)  # image stamp ns -> wall ns just before the publish
    js_order: list[int] = field(default_factory=list)  # image stamps in the order their joint states were sent
    commands: list[int] = field(default_factory=list)  # arrival wall ns of each command, in order
    errors: dict[int, int] = field(default_factory=dict)  # /pbvs/error image stamp -> arrival wall ns
    estimates: dict[int, int] = field(default_factory=dict)  # estimate image stamp -> arrival wall ns
    measure: set[int] = field(default_factory=set)  # the stamps that count (after the warm-up)
    last_activity: float = 0.0  # monotonic time of the last estimate or command from this chain
    #: per block: (first, end) index in js_order of its joint states, (first, end) index in commands of the
    #: commands that arrived between its start and the end of its drain
    blocks: list[tuple[int, int, int, int]] = field(default_factory=list)

    def estimate_latencies_ms(self) -> tuple[np.ndarray, int]:
        """(image -> estimate latency of each measured frame with an estimate, ms), frames without an estimate."""
        measured = sorted(self.measure)
        lat = np.array([(self.estimates[s] - self.sent[s]) * 1e-6 for s in measured if s in self.estimates])
        return lat, sum(1 for s in measured if s not in self.estimates)

    def command_arrivals(self) -> dict[int, int]:
        """Image stamp -> arrival wall ns of its command: within each block, the block's commands matched to its
        joint states in order (one writer, reliable: in order), a command that arrived before the block's first
        joint state was sent (a late one of an earlier block) skipped. A command has no header, so a frame lost
        on the way shifts the matching until the block ends, never beyond it (before, a command lost once, e.g.
        in the warm-up, paired every later command with the frame before its own and the last frames of every
        block with the next block's first commands: a "stall" of one block period)."""
        got: dict[int, int] = {}
        for js_first, js_end, cmd_first, cmd_end in self.blocks:
            stamps = self.js_order[js_first:js_end]
            if not stamps:
                continue
            first_sent = self.estimates[stamps[0]]  # taken just before its joint state was published
            arrivals = [a for a in self.commands[cmd_first:cmd_end] if a >= first_sent]
            for stamp, arrival in zip(stamps, arrivals, strict=False):
                got[stamp] = arrival
        return got

    def latencies_ms(self) -> tuple[np.ndarray, int, int]:
        """(latency of each measured frame with a command, ms), dropped frames, stale commands."""
        got = self.command_arrivals()
        measured = [s for s in sorted(self.measure)]
        lat = np.array([(got[s] - self.sent[s]) * 1e-6 for s in measured if s in got])
        dropped = sum(1 for s in measured if s not in got)
        stale = sum(1 for s in measured if s in got and self.prefix == "" and s not in self.errors)
        return lat, dropped, stale


def start_processes(tmp: Path, args: argparse.Namespace) -> dict[str, subprocess.Popen[bytes]]:
    from crs_pbvs.experiment.multiprocess import EXECUTABLES, child_environment, executable
    from crs_pbvs.experiment.parameters import scenario_parameters, write_params_file
    from crs_pbvs.experiment.scenario import load_scenario

    scenario = load_scenario().replace(camera_rate=float(args.rate), estimator=args.estimator)
    params = write_params_file(scenario_parameters(scenario), tmp / "params.yaml")
    procs: dict[str, subprocess.Popen[bytes]] = {}
    env = child_environment()
    env["CRS_EXECUTOR"] = args.executor  # both chains spin on the same executor (run_node's choice)

    wrapped = args.cprofile is not None or args.trace is not None

    def traced(name: str) -> list[str]:  # --cprofile: the child runs under cProfile; --trace: with a MessageTrace
        if args.cprofile is not None:
            return [sys.executable, __file__, "--traced-child", str(args.cprofile / f"{name}.prof"), "--"]
        if args.trace is not None:
            return [sys.executable, __file__, "--trace-child", str(args.trace / f"{name}.json"), "--"]
        return []

    for name in ("vision_sim", "pose_estimator", "pbvs_controller"):
        target = [f"entry:{EXECUTABLES[name]}"] if wrapped else [executable(EXECUTABLES[name])]
        cmd = [*traced(name), *target, "--ros-args", "--params-file", str(params)]
        procs[name] = subprocess.Popen(cmd, stdout=open(tmp / f"{name}.log", "wb"), stderr=subprocess.STDOUT,
                                       env=env, process_group=0)  # fmt: skip
    for stage in (1, 2, 3):
        cmd = [*traced(f"relay_{stage}"), sys.executable, __file__, "--relay-stage", str(stage)]
        if wrapped:
            cmd = [*traced(f"relay_{stage}"), f"relay:{stage}"]
        procs[f"relay_{stage}"] = subprocess.Popen(cmd, stdout=open(tmp / f"relay_{stage}.log", "wb"),
                                                   stderr=subprocess.STDOUT, env=env, process_group=0)  # fmt: skip
    return procs


def cpu_seconds(procs: dict[str, subprocess.Popen[bytes]]) -> dict[str, float]:
    """User + system CPU time (s) each child has used so far (Linux ``/proc``; empty elsewhere)."""
    ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    out: dict[str, float] = {}
    for name, p in procs.items():
        try:
            fields = Path(f"/proc/{p.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        out[name] = (int(fields[11]) + int(fields[12])) / ticks  # utime, stime (fields 14 and 15 of stat)
    return out


def thread_cpu_seconds(procs: dict[str, subprocess.Popen[bytes]]) -> dict[str, tuple[float, float]]:
    """Per child: (CPU s of its main thread, the Python one that runs the callbacks; CPU s of all its other threads:
    the DDS layer's, the signal watcher), from ``/proc/PID/task`` (Linux; empty elsewhere)."""
    ticks = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    out: dict[str, tuple[float, float]] = {}
    for name, p in procs.items():
        main = other = 0
        try:
            tasks = list(Path(f"/proc/{p.pid}/task").iterdir())
        except OSError:
            continue
        for task in tasks:
            try:
                fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue  # a thread that ended meanwhile
            used = int(fields[11]) + int(fields[12])
            if int(task.name) == p.pid:
                main += used
            else:
                other += used
        out[name] = (main / ticks, other / ticks)
    return out


def traced_child(out: Path, target: list[str]) -> int:
    """Run one chain process under cProfile timed by its main thread's CPU (``--cprofile``): ``entry:NAME ARGS``
    (an executable of ``crs_common.ros.entry_points``) or ``relay:STAGE``; the statistics go to ``out`` when it
    stops (SIGINT: ``run_node`` returns)."""
    import cProfile

    run = child_target(target)
    from crs_common.ros.lean_executor import LeanExecutor

    prof = cProfile.Profile(time.thread_time)
    start, stop = out.with_name("measure.start"), out.with_name("measure.stop")  # written by the probe
    on = [False]
    spin_once = LeanExecutor.spin_once

    def measured_spin_once(self: LeanExecutor, timeout_sec: float | None = None) -> None:
        """Profile the spins (wait, dispatch, callbacks) between the probe's two marks: the measured blocks."""
        want = start.exists() and not stop.exists()
        if want != on[0]:
            (prof.enable if want else prof.disable)()
            on[0] = want
        spin_once(self, timeout_sec)

    LeanExecutor.spin_once = measured_spin_once  # type: ignore[method-assign]
    try:
        code = run()
    finally:
        prof.disable()
        prof.dump_stats(str(out))
    return code


# -- the stall detector: when each message of a process was published, received by DDS and taken --------------


#: the topics whose messages carry a header (their stamp follows the 4-byte CDR encapsulation header)
_STAMPED_TYPES = ("PoseStamped", "PolygonStamped", "JointState", "TwistStamped", "CameraInfo")


def _cdr_stamp(data: Any) -> int:
    """The header stamp (ns) of a serialised stamped message (-1 when the message has none or is not bytes)."""
    if not isinstance(data, bytes | bytearray) or len(data) < 12:
        return -1
    return int.from_bytes(data[4:8], "little", signed=True) * 1_000_000_000 + int.from_bytes(data[8:12], "little")


def _msg_stamp(msg: Any) -> int:
    header = getattr(msg, "header", None)
    if header is None:
        return _cdr_stamp(msg)
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


class MessageTrace:
    """Records, in this process, every take (topic, header stamp, the writer's source timestamp, the reader's
    reception timestamp, the wall time the callback began) and every publish (topic, stamp, wall time before and
    after the call): installed by wrapping ``Node.create_subscription`` (the callback is given rclpy's message
    info), ``Publisher.publish`` and ``CountedPublisher.publish`` (the nodes'); also every garbage collection of
    the main thread over 1 ms (generation, start, end) and, at the end, the process's page faults and context
    switches. ``dump`` writes them as JSON:
    ``{"takes": [...], "publishes": [...], "gc": [...], "rusage": {...}}``."""

    def __init__(self) -> None:
        self.takes: list[tuple[str, int, int, int, int]] = []
        self.publishes: list[tuple[str, int, int, int]] = []
        self.collections: list[tuple[int, int, int]] = []

    def install(self) -> None:
        from rclpy.node import Node
        from rclpy.publisher import Publisher

        from crs_common.ros.node import CountedPublisher

        create_subscription, publish = Node.create_subscription, Publisher.publish
        counted_publish = CountedPublisher.publish
        takes, publishes = self.takes, self.publishes

        def traced_create_subscription(node: Node, msg_type: Any, topic: str, callback: Any, *args: Any,
                                       **kwargs: Any) -> Any:  # fmt: skip
            import inspect

            try:
                inspect.signature(callback).bind(object(), object())
                with_info = True
            except TypeError:
                with_info = False

            def traced(msg: Any, info: Any) -> None:
                takes.append((topic, _msg_stamp(msg), int(info["source_timestamp"]), int(info["received_timestamp"]),
                              time.time_ns()))  # fmt: skip
                if with_info:
                    callback(msg, info)
                else:
                    callback(msg)

            return create_subscription(node, msg_type, topic, traced, *args, **kwargs)  # type: ignore[arg-type]

        counted = [0]  # inside CountedPublisher.publish: its message is recorded there, not again by Publisher.publish

        def traced_publish(pub: Publisher, msg: Any) -> None:
            before = time.time_ns()
            publish(pub, msg)
            if not counted[0]:
                publishes.append((pub.topic_name, _msg_stamp(msg), before, time.time_ns()))

        def traced_counted_publish(pub: CountedPublisher[Any], msg: Any) -> None:
            before = time.time_ns()
            counted[0] += 1
            try:
                counted_publish(pub, msg)
            finally:
                counted[0] -= 1
            publishes.append((pub.topic_name, _msg_stamp(msg), before, time.time_ns()))

        Node.create_subscription = traced_create_subscription  # type: ignore[method-assign,assignment]
        Publisher.publish = traced_publish  # type: ignore[method-assign,assignment]
        # the graph nodes publish through CountedPublisher, which calls the publisher's handle itself (s7-graph)
        CountedPublisher.publish = traced_counted_publish  # type: ignore[method-assign]
        import gc

        started = [0]
        collections = self.collections

        def on_collection(phase: str, info: dict[str, int]) -> None:
            now = time.time_ns()
            if phase == "start":
                started[0] = now
            elif now - started[0] > 1_000_000:
                collections.append((info["generation"], started[0], now))

        gc.callbacks.append(on_collection)

    def dump(self, out: Path) -> None:
        import resource

        use = resource.getrusage(resource.RUSAGE_SELF)
        rusage = {"major_faults": use.ru_majflt, "minor_faults": use.ru_minflt, "voluntary_switches": use.ru_nvcsw,
                  "involuntary_switches": use.ru_nivcsw}  # fmt: skip
        out.write_text(json.dumps({"takes": self.takes, "publishes": self.publishes, "gc": self.collections,
                                   "rusage": rusage}))  # fmt: skip


def child_target(target: list[str]) -> Any:
    """The function that runs one chain process: ``entry:NAME ARGS`` (an executable of
    ``crs_common.ros.entry_points``) or ``relay:STAGE``."""
    kind, _, what = target[0].partition(":")
    if kind == "entry":
        from crs_common.ros.entry_points import launch

        sys.argv = [what, *target[1:]]
        return lambda: launch(what)
    if kind == "relay":
        return lambda: relay_stage(int(what))
    raise SystemExit(f"bench_latency: traced child: expected entry:NAME or relay:STAGE, got {target[0]!r}")


def message_traced_child(out: Path, target: list[str]) -> int:
    """Run one chain process with a :class:`MessageTrace` (``--trace``), written to ``out`` when it stops."""
    trace = MessageTrace()
    trace.install()
    run = child_target(target)
    try:
        return int(run())
    finally:
        trace.dump(out)


#: the hops of a frame, as :func:`print_stalls` splits it (each the time between two records of the trace)
FRAME_HOPS = ("probe -> camera DDS", "camera executor", "camera callback", "camera -> estimator DDS",
              "estimator executor", "estimator callback", "estimator -> probe DDS", "probe executor",
              "probe callback", "probe -> controller DDS", "controller executor", "controller callback",
              "controller -> probe DDS", "probe executor (command)")  # fmt: skip


def frame_paths(trace_dir: Path, chain: Chain) -> dict[int, list[int | None]]:
    """Per image stamp of ``chain``: the wall times (ns) along its path, from the ``--trace`` files: the probe's
    camera pose publish; in each of the three stages the DDS reception and the take of its input and the publish
    of its output (the controller's input: the joint state); the probe's reception and take of the estimate, its
    joint state publish, the reception and take of the command (None: no record)."""
    import bisect

    from crs_common.ros import interfaces as itf

    p = chain.prefix
    stages = ("vision_sim", "pose_estimator", "pbvs_controller") if p == "" else ("relay_1", "relay_2", "relay_3")
    probe, cam, est, ctl = (json.loads((trace_dir / f"{n}.json").read_text()) for n in ("probe", *stages))

    def takes(trace: dict[str, Any], topic: str) -> dict[int, tuple[int, int]]:
        return {stamp: (recv, take) for t, stamp, _, recv, take in trace["takes"] if t == p + topic}

    def publishes(trace: dict[str, Any], topic: str) -> dict[int, int]:
        return {stamp: before for t, stamp, before, _ in trace["publishes"] if t == p + topic}

    pose_pub, js_pub = publishes(probe, itf.CAMERA_POSE.name), publishes(probe, itf.JOINT_STATES.name)
    cam_take, feat_pub = takes(cam, itf.CAMERA_POSE.name), publishes(cam, itf.FEATURES.name)
    est_take, est_pub = takes(est, itf.FEATURES.name), publishes(est, itf.OBJECT_POSE.name)
    probe_est, js_take = takes(probe, itf.OBJECT_POSE.name), takes(ctl, itf.JOINT_STATES.name)
    cmd_topic = p + itf.JOINT_COMMANDS.name
    cmd_pub = sorted(before for t, _, before, _ in ctl["publishes"] if t == cmd_topic)
    cmd_take = sorted((source, recv, take) for t, _, source, recv, take in probe["takes"] if t == cmd_topic)
    sources = [c[0] for c in cmd_take]
    out: dict[int, list[int | None]] = {}
    for stamp in sorted(chain.measure):
        js = stamp + JOINT_STATE_OFFSET_NS
        row: list[int | None] = [pose_pub.get(stamp), *cam_take.get(stamp, (None, None)), feat_pub.get(stamp),
                                 *est_take.get(stamp, (None, None)), est_pub.get(stamp),
                                 *probe_est.get(stamp, (None, None)), js_pub.get(js),
                                 *js_take.get(js, (None, None)), None, None, None]  # fmt: skip
        taken = row[11]
        if taken is not None:
            i = bisect.bisect_left(cmd_pub, taken)  # the first command published after the take
            if i < len(cmd_pub):
                row[12] = cmd_pub[i]
                j = bisect.bisect_left(sources, cmd_pub[i])  # its source timestamp is taken inside the publish
                if j < len(cmd_take):
                    row[13], row[14] = cmd_take[j][1], cmd_take[j][2]
        out[stamp] = row
    return out


def hop_percentiles(paths: dict[int, list[int | None]]) -> dict[str, tuple[float, float, int]]:
    """Per hop of :data:`FRAME_HOPS`: (p50 ms, p99 ms, frames) over the frames whose path has both ends of it."""
    out: dict[str, tuple[float, float, int]] = {}
    for i, hop in enumerate(FRAME_HOPS):
        gaps = [(row[i + 1] - row[i]) * 1e-6 for row in paths.values()  # type: ignore[operator]
                if row[i] is not None and row[i + 1] is not None]  # fmt: skip
        if gaps:
            out[hop] = (float(np.percentile(gaps, 50)), float(np.percentile(gaps, 99)), len(gaps))
    return out


def estimate_delivery_order(trace_dir: Path, chain: Chain) -> tuple[int, int]:
    """(frames whose estimate DDS delivered to the probe before stage 3, frames seen by both), from the ``--trace``
    reception timestamps. The estimate is the one message of the chain with two readers, and a writer delivers to
    its readers one after the other (the order in which it matched them): the reader served second waits for the
    first one's delivery (and, on two cores, for the process it wakes), so the order must be the same in both
    chains for their ratio to compare like with like."""
    from crs_common.ros import interfaces as itf

    topic = chain.prefix + itf.OBJECT_POSE.name
    stage3 = "pbvs_controller" if chain.prefix == "" else "relay_3"
    probe, ctl = (json.loads((trace_dir / f"{n}.json").read_text()) for n in ("probe", stage3))
    at_probe = {stamp: recv for t, stamp, _, recv, _ in probe["takes"] if t == topic}
    at_stage3 = {stamp: recv for t, stamp, _, recv, _ in ctl["takes"] if t == topic}
    both = [s for s in chain.measure if s in at_probe and s in at_stage3]
    return sum(1 for s in both if at_probe[s] <= at_stage3[s]), len(both)


def print_hops(trace_dir: Path, chains: list[Chain]) -> dict[str, Any]:
    """Where a frame's time goes, hop by hop, in each chain (``--trace``): p50 / p99 of each hop side by side, so
    that the hops where the graph is slower than the relay stand out (a stage's callback hop is its critical path:
    the take of its input to the publish of the message the next hop waits for). Returns them for the report:
    per chain, per hop ``{"p50_ms", "p99_ms", "frames"}``, and ``estimate_to_probe_first`` (see
    :func:`estimate_delivery_order`)."""
    table = {chain.name: hop_percentiles(frame_paths(trace_dir, chain)) for chain in chains}
    print("  per hop, p50 / p99 ms (" + " | ".join(c.name for c in chains) + "):")
    for hop in FRAME_HOPS:
        cells = [f"{table[c.name][hop][0]:6.3f} / {table[c.name][hop][1]:6.3f}" if hop in table[c.name] else "-"
                 for c in chains]  # fmt: skip
        print(f"    {hop:28s} " + " | ".join(cells))
    report: dict[str, Any] = {}
    for chain in chains:
        first, both = estimate_delivery_order(trace_dir, chain)
        print(f"  {chain.name}: the estimate reached the probe before stage 3 in {first} of {both} frames")
        hops = {hop: {"p50_ms": p50, "p99_ms": p99, "frames": n} for hop, (p50, p99, n) in table[chain.name].items()}
        report[chain.name] = {"hops": hops, "estimate_to_probe_first": [first, both]}
    return report


def print_stalls(trace_dir: Path, chain: Chain, stall_ms: float, detail: int = 6) -> None:
    """The frames of ``chain`` answered later than ``stall_ms`` (or not at all), each with the hop of its path
    that took the most time (``--trace``), and the processes' page faults and garbage collections (over 1 ms, in
    the measured blocks)."""
    got = chain.command_arrivals()
    late = [s for s in sorted(chain.measure) if s not in got or (got[s] - chain.sent[s]) * 1e-6 > stall_ms]
    print(f"  {chain.name}: {len(late)} frames later than {stall_ms:g} ms or unanswered")
    if not late:
        return
    paths = frame_paths(trace_dir, chain)
    worst: dict[str, int] = {}
    for n, stamp in enumerate(late):
        row = paths[stamp]
        gaps = [None if a is None or b is None else (b - a) * 1e-6 for a, b in itertools.pairwise(row)]
        known = [(g, hop) for g, hop in zip(gaps, FRAME_HOPS, strict=True) if g is not None]
        hop = max(known)[1] if known else "no record"
        missing = next((i for i, t in enumerate(row) if t is None), None)
        if missing is not None:
            hop += f" (no record from hop '{FRAME_HOPS[max(missing - 1, 0)]}' on)"
        worst[hop] = worst.get(hop, 0) + 1
        if n < detail:
            total = "-" if stamp not in got else f"{(got[stamp] - chain.sent[stamp]) * 1e-6:.1f}"
            print(f"    frame {stamp}: latency {total} ms; hops (ms): "
                  + ", ".join("-" if g is None else f"{g:.1f}" for g in gaps))  # fmt: skip
    print(f"    the hop that took the most: {worst}")
    since = min(chain.sent[s] for s in chain.measure)  # the measured blocks (the start-up's collections are long)
    for name in sorted(trace_dir.glob("*.json")):
        trace = json.loads(name.read_text())
        long_gc = [(g, round((b - a) * 1e-6, 1)) for g, a, b in trace.get("gc", []) if a >= since]
        print(f"    {name.stem}: {trace.get('rusage', {})}, collections over 1 ms while measured: {long_gc[:5]}")

def print_cprofile(directory: Path, names: list[str], frames: int, top: int) -> None:
    """The functions that take each traced process's main-thread CPU, per frame of its chain (tottime)."""
    import pstats

    for name in names:
        path = directory / f"{name}.prof"
        if not path.exists():
            print(f"--- {name}: no profile written", file=sys.stderr)
            continue
        stats = pstats.Stats(str(path))
        rows = sorted(stats.stats.items(), key=lambda kv: kv[1][2], reverse=True)  # type: ignore[attr-defined]
        total = sum(v[2] for _, v in rows)
        print(f"--- {name}: main thread {total * 1e3 / frames:.3f} ms per frame under cProfile (the measured blocks, "
              f"{frames} frames); top {top} by own time, us per frame (calls per frame):")
        for (file, line, func), (_, ncalls, tottime, cumtime, _) in rows[:top]:
            print(f"  {tottime * 1e6 / frames:8.1f} us  cum {cumtime * 1e6 / frames:8.1f}  ({ncalls / frames:5.2f})  "
                  f"{Path(file).name}:{line}({func})")


def _interrupt(signum: int, frame: object) -> None:
    """SIGTERM as SIGINT: KeyboardInterrupt in the main thread, so that ``main``'s finally stops the children."""
    raise KeyboardInterrupt(f"signal {signum}")


def stop_processes(procs: dict[str, subprocess.Popen[bytes]]) -> dict[str, int | None]:
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    codes: dict[str, int | None] = {}
    for name, p in procs.items():
        try:
            codes[name] = p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
            codes[name] = p.wait()
    return codes


class Probe:
    """Source and sink of both chains (one node, its executor on a thread of its own)."""

    def __init__(self, rate: float, executor: str = "events") -> None:
        import rclpy
        from rclpy.experimental import EventsExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import Float64MultiArray

        import crs_common.ros.conversions as rc
        from crs_common.ros import interfaces as itf
        from crs_common.ros.node import qos_profile
        from crs_pbvs.experiment.scenario import load_scenario
        from crs_robot_sim.kinematics import JOINT_NAMES, forward_kinematics

        self.rc, self.itf = rc, itf
        self.period_ns = round(1e9 / rate)
        self.context = rclpy.Context()
        # no rclpy signal handlers: SIGINT/SIGTERM raise KeyboardInterrupt in main() (see _interrupt), whose finally
        # stops the six chain processes (rclpy's handlers only shut the context down: the script went on, or died
        # on SIGTERM, and left its children running)
        rclpy.init(context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("latency_probe", context=self.context)
        scenario = load_scenario()
        self.q = np.asarray(scenario.initial_joint_positions, dtype=float)
        self.joint_names = JOINT_NAMES
        self.T_base_camera = forward_kinematics(self.q) @ scenario.T_tool0_camera
        self.lock = threading.Lock()
        self.chains = {"graph": Chain("graph", ""), "relay": Chain("relay", RELAY_PREFIX)}
        self.pose_pub: dict[str, Any] = {}
        self.js_pub: dict[str, Any] = {}
        for chain in self.chains.values():
            p = chain.prefix
            self.pose_pub[chain.name] = self.node.create_publisher(
                itf.CAMERA_POSE.msg_type(), p + itf.CAMERA_POSE.name, qos_profile(itf.CAMERA_POSE))
            self.js_pub[chain.name] = self.node.create_publisher(
                itf.JOINT_STATES.msg_type(), p + itf.JOINT_STATES.name, qos_profile(itf.JOINT_STATES))
            self.node.create_subscription(itf.OBJECT_POSE.msg_type(), p + itf.OBJECT_POSE.name,
                                          self._on_estimate(chain), qos_profile(itf.OBJECT_POSE))
            self.node.create_subscription(Float64MultiArray, p + itf.JOINT_COMMANDS.name,
                                          self._on_command(chain), qos_profile(itf.JOINT_COMMANDS))
        self.node.create_subscription(itf.PBVS_ERROR.msg_type(), itf.PBVS_ERROR.name, self._on_error,
                                      qos_profile(itf.PBVS_ERROR))
        # the probe is common to both chains; the cheapest rclpy executor keeps its own share of the latency small.
        # --probe-executor lean: the nodes' LeanExecutor instead (is a 3-s stall of one chain the probe's?)
        if executor == "events":
            self.executor: Any = EventsExecutor(context=self.context)
        else:
            from crs_common.ros.lean_executor import LeanExecutor

            self.executor = LeanExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._spinning = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self._spinning and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_estimate(self, chain: Chain) -> Any:
        def callback(msg: Any) -> None:
            stamp = self.rc.stamp_to_ns(msg.header.stamp)
            js = self.rc.joint_state(self.joint_names, self.q, np.zeros(5), stamp + JOINT_STATE_OFFSET_NS)
            with self.lock:
                chain.last_activity = time.monotonic()
                chain.estimates[stamp] = time.time_ns()
                chain.js_order.append(stamp)
            self.js_pub[chain.name].publish(js)

        return callback

    def _on_command(self, chain: Chain) -> Any:
        def callback(msg: Any) -> None:
            now = time.time_ns()
            with self.lock:
                chain.last_activity = time.monotonic()
                chain.commands.append(now)

        return callback

    def _on_error(self, msg: Any) -> None:
        now = time.time_ns()
        with self.lock:
            self.chains["graph"].errors[self.rc.stamp_to_ns(msg.header.stamp)] = now

    def run_block(self, chain: Chain, frames: int, measure: bool, drain_s: float = 15.0) -> None:
        """Publish ``frames`` camera poses on the grid, then wait for their commands until all came, the chain has
        been quiet for 1 s or ``drain_s`` passed: a backlog must not run into the other chain's block."""
        t0 = (time.time_ns() // self.period_ns + 2) * self.period_ns
        with self.lock:
            js_first, cmd_first = len(chain.js_order), len(chain.commands)
        for k in range(frames):
            stamp = t0 + k * self.period_ns
            delay = (stamp - time.time_ns()) * 1e-9
            if delay > 0:
                time.sleep(delay)
            msg = self.rc.T_to_pose_stamped(self.T_base_camera, stamp, self.itf.CAMERA_POSE.frame_id)
            with self.lock:
                chain.sent[stamp] = time.time_ns()
                if measure:
                    chain.measure.add(stamp)
            self.pose_pub[chain.name].publish(msg)
        deadline = time.monotonic() + drain_s
        while time.monotonic() < deadline:
            with self.lock:
                answered = len(chain.commands) - cmd_first
                quiet = time.monotonic() - max(chain.last_activity, deadline - drain_s)
            if answered >= frames or quiet > 1.0:
                break
            time.sleep(0.01)
        with self.lock:
            chain.blocks.append((js_first, len(chain.js_order), cmd_first, len(chain.commands)))

    def wait_ready(self, timeout_s: float) -> None:
        """Send warm-up blocks on both chains until each answers every frame of a block that began with both
        readers of its estimate (the probe and stage 3) discovered (deadline). Stage 3 answers every joint state,
        estimate or not, so answered frames alone do not show that its estimate subscription is matched (under
        load it once came one measured block late: that block's estimates reached the probe only)."""
        deadline = time.monotonic() + timeout_s
        ready = {name: False for name in self.chains}
        while not all(ready.values()):
            if time.monotonic() > deadline:
                raise SystemExit(f"bench_latency: chains not answering within {timeout_s:.0f} s: {ready}")
            for name, chain in self.chains.items():
                if ready[name]:
                    continue
                readers = self.node.count_subscribers(chain.prefix + self.itf.OBJECT_POSE.name)
                before = len(chain.commands)
                self.run_block(chain, 20, measure=False, drain_s=1.0)
                ready[name] = readers >= 2 and len(chain.commands) - before >= 20

    def close(self) -> None:
        self._spinning = False
        self.thread.join(timeout=5)
        self.executor.shutdown()
        self.node.destroy_node()
        self.context.try_shutdown()


def summary(chain: Chain) -> dict[str, Any]:
    lat, dropped, stale = chain.latencies_ms()
    est, no_estimate = chain.estimate_latencies_ms()
    out: dict[str, Any] = {"frames": len(chain.measure), "answered": int(lat.size), "dropped": dropped, "stale": stale,
                           "without_estimate": no_estimate}  # fmt: skip
    if est.size:
        out.update(estimate_p50_ms=float(np.percentile(est, 50)), estimate_p99_ms=float(np.percentile(est, 99)),
                   estimate_max_ms=float(est.max()))  # fmt: skip
    if lat.size:
        out.update(p50_ms=float(np.percentile(lat, 50)), p99_ms=float(np.percentile(lat, 99)),
                   max_ms=float(lat.max()), mean_ms=float(lat.mean()))  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--frames", type=int, default=2000, help="measured frames per chain (at 100 Hz)")
    parser.add_argument("--rate", type=float, default=100.0, help="frame rate (camera pose and camera_rate), Hz")
    parser.add_argument("--block", type=int, default=200, help="frames per interleaved block")
    parser.add_argument("--limit", type=float, default=1.5, help="target: graph p99 <= limit x relay p99")
    parser.add_argument("--estimator", default="posit", help="pose_estimator's estimator")
    parser.add_argument("--executor", choices=("single", "events", "lean"), default="lean",
                        help="the executor of run_node in every process (CRS_EXECUTOR)")
    parser.add_argument("--probe-executor", choices=("events", "lean"), default="events",
                        help="the executor of this process's probe (source and sink of both chains)")
    parser.add_argument("--out", type=Path, help="also write the report (JSON) here")
    parser.add_argument("--ready-timeout", type=float, default=120.0, help="start-up deadline, s")
    parser.add_argument("--profile", type=int, metavar="CALLS", help="instead: profile the callbacks in-process")
    parser.add_argument("--cprofile", type=Path, metavar="DIR",
                        help="also run every chain process under cProfile timed by its main thread's CPU, write "
                             "DIR/<process>.prof and print where each one's main-thread CPU goes per frame")
    parser.add_argument("--cprofile-top", type=int, default=25, help="functions listed per process with --cprofile")
    parser.add_argument("--trace", type=Path, metavar="DIR",
                        help="also record in every process (probe included) when each message was published, received "
                             "by DDS and taken (DIR/<process>.json) and print, for each frame later than "
                             "--stall-ms, which hop was late")
    parser.add_argument("--stall-ms", type=float, default=100.0, help="a frame later than this is a stall (--trace)")
    parser.add_argument("--relay-stage", type=int, choices=(1, 2, 3), help=argparse.SUPPRESS)
    parser.add_argument("--traced-child", type=Path, help=argparse.SUPPRESS)
    if argv is None:
        argv = sys.argv[1:]
    if argv[:1] == ["--traced-child"]:  # ``--traced-child OUT -- TARGET ARGS...`` (the target's own arguments)
        return traced_child(Path(argv[1]), argv[3:])
    if argv[:1] == ["--trace-child"]:  # ``--trace-child OUT -- TARGET ARGS...``
        return message_traced_child(Path(argv[1]), argv[3:])
    args = parser.parse_args(argv)
    if args.cprofile is not None and args.trace is not None:
        parser.error("expected one of --cprofile and --trace, got both")
    if args.trace is not None and args.probe_executor != "lean":
        parser.error("--trace: expected --probe-executor lean, got events (rclpy 7.1's EventsExecutor fails with "
                     "SystemError on callbacks that take the message info, which the trace needs)")  # fmt: skip
    probe_trace = None
    if args.trace is not None:
        args.trace.mkdir(parents=True, exist_ok=True)
        probe_trace = MessageTrace()
        probe_trace.install()
    if args.cprofile is not None:
        args.cprofile.mkdir(parents=True, exist_ok=True)
        for mark in ("measure.start", "measure.stop"):
            (args.cprofile / mark).unlink(missing_ok=True)
    if args.relay_stage:
        return relay_stage(args.relay_stage)
    if args.profile:
        return profile_callbacks(args.profile, top=12)
    if args.frames < 1 or args.block < 1 or not 0 < args.rate <= 1000:
        parser.error(f"expected --frames, --block >= 1 and 0 < --rate <= 1000, got {args.frames}, {args.block}, "
                     f"{args.rate}")

    load = os.getloadavg()
    signal.signal(signal.SIGTERM, _interrupt)  # SIGINT raises KeyboardInterrupt already
    with tempfile.TemporaryDirectory(prefix="bench_latency_") as tmp_name:
        tmp = Path(tmp_name)
        procs = start_processes(tmp, args)
        probe = None
        cpu_ms: dict[str, float] = {}
        thread_ms: dict[str, list[float]] = {}
        try:
            probe = Probe(args.rate, args.probe_executor)
            probe.wait_ready(args.ready_timeout)
            if args.cprofile is not None:
                (args.cprofile / "measure.start").touch()
            cpu_before, threads_before = cpu_seconds(procs), thread_cpu_seconds(procs)
            done = 0
            while done < args.frames:
                n = min(args.block, args.frames - done)
                for name in ("graph", "relay"):
                    probe.run_block(probe.chains[name], n, measure=True)
                done += n
            cpu_after, threads_after = cpu_seconds(procs), thread_cpu_seconds(procs)
            if args.cprofile is not None:
                (args.cprofile / "measure.stop").touch()
            cpu_ms = {name: (cpu_after[name] - cpu_before[name]) * 1e3 / args.frames
                      for name in cpu_after if name in cpu_before}  # fmt: skip
            thread_ms = {name: [(threads_after[name][i] - threads_before[name][i]) * 1e3 / args.frames for i in (0, 1)]
                         for name in threads_after if name in threads_before}  # fmt: skip
        finally:
            if probe is not None:
                probe.close()
            codes = stop_processes(procs)
            logs = {name: (tmp / f"{name}.log").read_text(errors="replace")[-2000:] for name in procs}
    report: dict[str, Any] = {name: summary(chain) for name, chain in probe.chains.items()}
    g, r = report["graph"], report["relay"]
    ratio = g["p99_ms"] / r["p99_ms"] if "p99_ms" in g and "p99_ms" in r else float("nan")
    report.update(cpu_ms_per_frame=cpu_ms, thread_cpu_ms_per_frame=thread_ms, p99_ratio=ratio, limit=args.limit,
                  probe_executor=args.probe_executor, load_average=list(load), exit_codes=codes,
                  estimator=args.estimator, rate_hz=args.rate)  # fmt: skip
    print(f"multi-process latency at {args.rate:g} Hz, {args.frames} frames per chain, interleaved blocks "
          f"of {args.block} (load average at start {load[0]:.1f} {load[1]:.1f} {load[2]:.1f})")
    for name in ("graph", "relay"):
        s = report[name]
        figures = f"p50 {s['p50_ms']:.2f} ms  p99 {s['p99_ms']:.2f} ms  max {s['max_ms']:.2f} ms" if "p99_ms" in s \
            else "no answers"
        print(f"  {name:5s}: {figures}  frames {s['frames']}  dropped {s['dropped']}  stale {s['stale']}")
        if "estimate_p99_ms" in s:
            print(f"         image -> estimate hop: p50 {s['estimate_p50_ms']:.2f} ms  "
                  f"p99 {s['estimate_p99_ms']:.2f} ms  max {s['estimate_max_ms']:.2f} ms  "
                  f"frames without an estimate {s['without_estimate']}")
    if cpu_ms:
        graph_cpu = sum(v for k, v in cpu_ms.items() if not k.startswith("relay"))
        relay_cpu = sum(v for k, v in cpu_ms.items() if k.startswith("relay"))
        print(f"  CPU per frame: graph {graph_cpu:.2f} ms, relay {relay_cpu:.2f} ms ("
              + ", ".join(f"{k} {v:.2f}" for k, v in cpu_ms.items()) + ")")
    if thread_ms:
        print("  of which main thread (Python, callbacks + executor) / other threads (DDS): "
              + ", ".join(f"{k} {v[0]:.2f} / {v[1]:.2f}" for k, v in thread_ms.items()))
    floor_ok = not r["dropped"]
    print(f"  p99 ratio graph / relay: {ratio:.2f} (target <= {args.limit})"
          + ("" if floor_ok else f"  NOT A MEASURE: the relay (the floor) dropped {r['dropped']} frames"))
    if probe_trace is not None and args.trace is not None:
        probe_trace.dump(args.trace / "probe.json")
        report["trace"] = print_hops(args.trace, [probe.chains["graph"], probe.chains["relay"]])
        for name in ("graph", "relay"):
            print_stalls(args.trace, probe.chains[name], args.stall_ms)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    if args.cprofile is not None:
        names = ["vision_sim", "pose_estimator", "pbvs_controller", "relay_1", "relay_2", "relay_3"]
        print_cprofile(args.cprofile, names, args.frames, top=args.cprofile_top)
    bad = {name: code for name, code in codes.items() if code != 0}
    if bad:
        print(f"bench_latency: processes exited uncleanly: {bad}", file=sys.stderr)
        for name in bad:
            print(f"--- {name} log tail ---\n{logs[name]}", file=sys.stderr)
    if g["dropped"]:
        print(f"bench_latency: FAIL: the graph dropped {g['dropped']} of {g['frames']} frames at {args.rate:g} Hz",
              file=sys.stderr)
        return 1
    if not floor_ok:
        print(f"bench_latency: INVALID: the relay chain dropped {r['dropped']} of {r['frames']} frames, so its p99 "
              f"is no floor; run again", file=sys.stderr)
        return 3
    if not ratio <= args.limit:
        print(f"bench_latency: FAIL: graph p99 is {ratio:.2f} x the relay's, target <= {args.limit}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
