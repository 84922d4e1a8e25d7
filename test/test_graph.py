"""The in-process graph (issue 5): convergence, estimator switch through the parameter service, determinism,
dead nodes stopping the arm, publishers that disappear and come back.

Every graph has its own Context; DDS isolation comes from the repository conftest (per-run ROS_DOMAIN_ID,
LOCALHOST discovery). Waits are on conditions of simulated time, never on sleeps.
"""

from __future__ import annotations

import array
import struct
from collections.abc import Iterator

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.serialization import deserialize_message

from crs_common.ros import conversions as rc
from crs_common.ros.interfaces import GRAPH_TOPICS
from crs_pbvs.experiment.graph import GraphError, InProcessGraph, run_in_process
from crs_pbvs.experiment.parameters import scenario_parameters
from crs_pbvs.experiment.scenario import load_scenario
from crs_robot_sim.kinematics import JOINT_NAMES

pytestmark = pytest.mark.ros


@pytest.fixture
def scenario():  # type: ignore[no-untyped-def]
    return load_scenario(None)


@pytest.fixture
def graph(scenario) -> Iterator[InProcessGraph]:  # type: ignore[no-untyped-def]
    with InProcessGraph(scenario) as g:
        yield g


def _joint_velocities(graph: InProcessGraph) -> np.ndarray:
    msg = graph.monitor.latest["/joint_states"]
    return np.asarray(msg.velocity)


def _controller_converged(graph: InProcessGraph) -> bool:
    out = graph.nodes["pbvs_controller"].last_output  # type: ignore[attr-defined]
    return out is not None and out.converged


def test_scenario_parameters_cover_the_four_nodes(scenario) -> None:  # type: ignore[no-untyped-def]
    params = scenario_parameters(scenario)
    assert set(params) == {"robot_sim", "vision_sim", "pose_estimator", "pbvs_controller", "scene"}
    assert params["pose_estimator"]["estimator"] == scenario.estimator
    # The goal handed to the controller is the view from the desired joints, as a 6-vector round trip.
    from crs_common.se3 import euler_to_T

    T_Cd_O = euler_to_T(params["pbvs_controller"]["desired_pose"])
    np.testing.assert_allclose(T_Cd_O, scenario.T_cameradesired_object, atol=1e-12)


def test_graph_runs_on_the_simulated_clock(graph: InProcessGraph, scenario) -> None:  # type: ignore[no-untyped-def]
    # Ten control periods: every node's clock is the graph's, and the joint states sit on the 1/control_rate grid.
    for _ in range(10):
        graph.step()
    period_ns = round(1e9 / scenario.control_rate)
    assert graph.now_ns == 10 * period_ns
    for node in graph.nodes.values():
        assert node.get_clock().now().nanoseconds == graph.now_ns
    js = graph.monitor.latest["/joint_states"]
    assert rc.stamp_to_ns(js.header.stamp) == graph.now_ns
    assert list(js.name) == list(JOINT_NAMES)
    # One image per 1/camera_rate on average, each with the stamp of the pose it was taken from.
    features = graph.monitor.latest["/camera/features"]
    truth = graph.monitor.latest["/ground_truth/object_pose"]
    assert features.header.stamp == truth.header.stamp
    assert len(features.polygon.points) == 8


def test_default_scenario_converges_in_process(graph: InProcessGraph, scenario) -> None:  # type: ignore[no-untyped-def]
    assert graph.step_until(lambda: _controller_converged(graph), scenario.duration)
    result = graph.result()
    # The *true* pose (ground truth, not the estimate) is at the goal within the scenario's tolerances.
    assert result.converged
    assert result.final_translation_error_m <= scenario.convergence_translation
    assert result.final_rotation_error_rad <= scenario.convergence_rotation
    assert result.time_to_converge is not None and 0 < result.time_to_converge <= graph.now
    # It started far away: the run did something.
    assert graph.accumulator.translation_error[0] > 100 * scenario.convergence_translation
    assert result.status_changes[-1][1] == "converged"
    assert result.estimate_failures == 0


def _set_estimator(graph: InProcessGraph, client: AsyncParameterClient, name: str) -> tuple[bool, str]:
    future = client.set_parameters([Parameter("estimator", value=name)])
    assert graph.spin_until(future.done, 10.0), "parameter service did not answer"
    result = future.result().results[0]
    return bool(result.successful), str(result.reason)


def test_estimator_switch_through_the_parameter_service(scenario) -> None:  # type: ignore[no-untyped-def]
    with InProcessGraph(scenario, estimator="posit", pixel_noise=0.3, seed=3) as graph:
        client_node = rclpy.create_node(
            "estimator_switcher", context=graph.context, parameter_overrides=[Parameter("use_sim_time", value=True)]
        )
        graph.add_node(client_node)
        client = AsyncParameterClient(client_node, "pose_estimator")
        assert graph.spin_until(client.services_are_ready, 10.0)

        ok, reason = _set_estimator(graph, client, "no_such_estimator")
        assert not ok
        for name in ("posit", "posit_refined", "epnp", "ekf"):
            assert name in reason
        acc = graph.accumulator
        jumps = []
        for switch_at, name in ((1.0, "ekf"), (2.0, "epnp"), (3.0, "posit_refined")):
            graph.step_until(lambda t=switch_at: graph.now >= t, 5.0)
            before = np.asarray([e[1] for e in acc.estimate_errors[-15:]])  # translation error vs truth, m
            n_before = len(acc.estimate_errors)
            ok, reason = _set_estimator(graph, client, name)
            assert ok, reason
            assert graph.nodes["pose_estimator"].get_parameter("estimator").value == name
            graph.step_until(lambda n=n_before: len(acc.estimate_errors) > n, 1.0)
            after = acc.estimate_errors[n_before][1]
            jumps.append((name, after, before))
            assert graph.nodes["pose_estimator"].estimator.name == name  # type: ignore[attr-defined]
        # No jump at a switch larger than the estimation noise just before it (5 sigma, 1 mm floor).
        for name, after, before in jumps:
            noise = max(float(np.sqrt(np.mean(before**2))), 1e-3 / 5)
            assert after <= 5 * noise, f"switch to {name}: error {after:.2e} m, noise before {noise:.2e} m"
        assert graph.step_until(lambda: _controller_converged(graph), scenario.duration)
        result = graph.result()
        assert result.final_translation_error_m < 5 * scenario.convergence_translation
        switches = graph.nodes["pose_estimator"].switches  # type: ignore[attr-defined]
        assert [s[2] for s in switches] == ["ekf", "epnp", "posit_refined"]


def _recorded(scenario, executor: str, seconds: float) -> dict[str, list[bytes]]:  # type: ignore[no-untyped-def]
    with InProcessGraph(scenario, pixel_noise=0.5, seed=11, executor=executor, keep_messages=True) as graph:
        graph.run(duration=seconds)
        return {topic: list(msgs) for topic, msgs in graph.monitor.messages.items()}


def _canonical(value: object) -> object:
    """A message as nested tuples, every float as its IEEE-754 bytes: equal iff equal bit for bit (NaN too).

    (The raw CDR bytes cannot be compared directly: the serializer leaves its alignment padding
    uninitialised, so two identical messages may differ in the padding.)
    """
    if hasattr(value, "get_fields_and_field_types"):
        return tuple((name, _canonical(getattr(value, name))) for name in value.get_fields_and_field_types())
    if isinstance(value, float | np.floating):
        return struct.pack("<d", float(value))
    if isinstance(value, list | tuple | array.array | np.ndarray):
        return tuple(_canonical(v) for v in value)
    return value


def _per_source(messages: dict[str, list[bytes]]) -> dict[str, list[object]]:
    """Canonical messages per topic; /diagnostics split by the sending node (nodes interleave differently)."""
    out: dict[str, list[object]] = {}
    for topic, raw in messages.items():
        for data in raw:
            msg = deserialize_message(data, GRAPH_TOPICS[topic].msg_type())
            key = f"{topic}[{msg.status[0].name}]" if topic == "/diagnostics" else topic
            out.setdefault(key, []).append(_canonical(msg))
    return out


def test_same_seed_gives_bit_identical_messages(scenario) -> None:  # type: ignore[no-untyped-def]
    first = _per_source(_recorded(scenario, "events", 1.5))
    second = _per_source(_recorded(scenario, "events", 1.5))
    other_executor = _per_source(_recorded(scenario, "single_threaded", 1.5))
    assert set(first) >= set(GRAPH_TOPICS) - {"/diagnostics", "/object_pose_with_covariance"}
    for topic, msgs in first.items():
        assert msgs == second[topic], f"{topic} differs between two runs with the same seed"
        assert msgs == other_executor[topic], f"{topic} differs between EventsExecutor and SingleThreadedExecutor"
    assert len(first["/joint_states"]) == 150 and len(first["/camera/features"]) >= 44
    # The noise is really there (seeded, not absent): a different seed changes the features.
    with InProcessGraph(scenario, pixel_noise=0.5, seed=12, keep_messages=True) as graph:
        graph.run(duration=0.2)
        other_seed = _per_source(graph.monitor.messages)["/camera/features"]
    assert other_seed != first["/camera/features"][: len(other_seed)]


def _arm_stopped(graph: InProcessGraph) -> bool:
    return bool(np.all(_joint_velocities(graph) == 0.0))


def _kill_while_servoing(
    graph: InProcessGraph, victim: str, watcher: str, timeout_parameter: str
) -> tuple[float, float]:
    """Servo 0.5 s (the arm moving), kill node ``victim``; (the kill time, ``watcher``'s ``timeout_parameter``), s."""
    graph.step_until(lambda: graph.now >= 0.5, 1.0)
    assert not _arm_stopped(graph)
    killed_at = graph.now
    graph.kill(victim)
    return killed_at, graph.nodes[watcher].get_parameter(timeout_parameter).value


def test_dead_controller_stops_the_arm_within_the_command_timeout(graph: InProcessGraph) -> None:
    killed_at, timeout = _kill_while_servoing(graph, "pbvs_controller", "robot_sim", "command_timeout")
    period = 1.0 / graph.scenario.control_rate
    assert graph.step_until(lambda: _arm_stopped(graph), timeout + 2 * period)
    assert graph.now - killed_at <= timeout + 2 * period
    q_stopped = np.asarray(graph.monitor.latest["/joint_states"].position)
    graph.step_until(lambda: graph.now >= killed_at + 1.0, 2.0)
    np.testing.assert_array_equal(graph.monitor.latest["/joint_states"].position, q_stopped)


def test_dead_estimator_stops_the_arm_and_a_new_one_resumes(graph: InProcessGraph) -> None:
    killed_at, timeout = _kill_while_servoing(graph, "pose_estimator", "pbvs_controller", "estimate_timeout")
    period = 1.0 / graph.scenario.control_rate
    frame = 1.0 / graph.scenario.camera_rate
    # The last estimate may be up to one frame old when the estimator dies.
    assert graph.step_until(lambda: _arm_stopped(graph), timeout + frame + 3 * period)
    assert graph.nodes["pbvs_controller"].last_output.status.value == "no_estimate"  # type: ignore[attr-defined]
    graph.step_until(lambda: graph.now >= killed_at + 1.0, 2.0)
    # The publisher comes back: nothing crashed, servoing resumes on the new estimates.
    graph.respawn("pose_estimator")
    assert graph.step_until(lambda: not _arm_stopped(graph), 1.0)
    out = graph.nodes["pbvs_controller"].last_output  # type: ignore[attr-defined]
    assert out.status.value != "no_estimate"


def test_robot_restart_is_survived(graph: InProcessGraph) -> None:
    # The arm's publishers disappear and come back (a restarted robot_sim starts again at its initial joints).
    graph.step_until(lambda: graph.now >= 0.3, 1.0)
    graph.kill("robot_sim")
    with pytest.raises(GraphError, match="no timer"):
        graph.step()  # the arm's timer drives simulated time: without it time cannot advance (said, not hung)
    graph.respawn("robot_sim")
    stamp_before = graph.monitor.latest["/joint_states"].header.stamp
    assert graph.step_until(lambda: graph.monitor.latest["/joint_states"].header.stamp != stamp_before, 0.1)
    assert graph.step_until(lambda: not _arm_stopped(graph), 1.0)


def test_run_in_process_returns_a_result(scenario) -> None:  # type: ignore[no-untyped-def]
    short = scenario.replace(duration=0.5)
    seen: list[float] = []
    result = run_in_process(short, progress=lambda t, *_: seen.append(t))
    assert result.sim_duration == pytest.approx(0.5)
    assert result.frames >= 14 and result.message_counts["/joint_states"] == 50
    assert seen and seen[-1] <= 0.5
    assert result.estimate_rms_translation_m < 1e-3
    assert result.wall_time > 0 and result.real_time_factor > 0


def test_bag_of_an_in_process_run_holds_every_message(scenario, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from rosbags.highlevel import AnyReader

    bag = tmp_path / "run"
    with InProcessGraph(scenario, bag_dir=bag) as graph:
        graph.run(duration=0.5)
        published = graph.result().message_counts
    # Read back with an independent reader: the same number of messages per topic as the graph published,
    # logged at the simulated receive time (= the stamp of the tick that published them).
    with AnyReader([bag]) as reader:
        counts: dict[str, int] = {}
        late = 0
        for connection, log_ns, data in reader.messages():
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            if connection.topic == "/joint_states":
                msg = reader.deserialize(data, connection.msgtype)
                late += log_ns != msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    for topic in ("/joint_states", "/camera/features", "/object_pose", "/joint_velocity_controller/commands"):
        assert counts[topic] == published[topic]
    assert late == 0
