"""The four executables as separate processes, checked from outside (issue 5): the topics and types of
DESIGN.md section 4, a parameter swap accepted and an invalid one rejected with its reason, convergence,
and every process exiting 0 on SIGINT (and on SIGTERM, and 2 with a reason on an invalid parameter).

Slow (wall-clock servoing, ~15 s): marked ``slow`` and ``ros``; the conftest gives the run its own domain.
Deadlines are generous (``START_S``): on a loaded two-core machine a node's imports alone can take 25 s;
a deadline only bounds how long a failure takes to report, every wait ends as soon as its condition holds.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from crs_common.ros.interfaces import GRAPH_TOPICS, Topic
from crs_pbvs.experiment.multiprocess import EXECUTABLES, MultiProcessGraph, executable
from crs_pbvs.experiment.scenario import load_scenario

pytestmark = [pytest.mark.slow, pytest.mark.ros]
START_S = 120.0  # for a process to start and show in the ROS graph
EXIT_S = 60.0  # for a signalled process to exit


def _type_name(topic: Topic) -> str:
    msg_type = topic.msg_type()
    module = msg_type.__module__.split(".")
    return f"{module[0]}/msg/{msg_type.__name__}"


def _call(graph: MultiProcessGraph, future, timeout: float = 10.0):  # type: ignore[no-untyped-def]
    assert graph.wait_for(future.done, timeout), "no answer from the parameter service"
    return future.result()


def test_four_processes_servo_and_exit_cleanly() -> None:
    scenario = load_scenario(None)
    with MultiProcessGraph(scenario, start_timeout=START_S) as graph:
        # Topics and types, as seen by a participant of another process (the monitor's graph view).
        def all_topics() -> bool:
            seen = dict(graph.monitor.get_topic_names_and_types())
            return all(_type_name(t) in seen.get(name, []) for name, t in GRAPH_TOPICS.items())

        assert graph.wait_for(all_topics, START_S), graph.monitor.get_topic_names_and_types()
        assert graph.wait_for(lambda: set(EXECUTABLES) <= set(graph.monitor.get_node_names()), START_S)

        client = AsyncParameterClient(graph.monitor, "pose_estimator")
        assert graph.wait_for(client.services_are_ready, START_S)
        with graph._lock:
            future = client.set_parameters([Parameter("estimator", value="epnp")])
        result = _call(graph, future).results[0]
        assert result.successful, result.reason
        with graph._lock:
            future = client.set_parameters([Parameter("estimator", value="pnp_magic")])
        result = _call(graph, future).results[0]
        assert not result.successful
        assert "posit" in result.reason and "ekf" in result.reason and "pnp_magic" in result.reason
        with graph._lock:
            future = client.get_parameters(["estimator"])
        assert _call(graph, future).values[0].string_value == "epnp"

        run = graph.run(duration=180.0, until_converged=True)  # ends at convergence (~10 s on an idle machine)
        assert run.status_changes and run.status_changes[-1][1] == "converged", graph.logs()
        assert run.final_translation_error_m <= 2 * scenario.convergence_translation
        codes = graph.stop(timeout=EXIT_S)
        logs = graph.logs()
    assert codes == {name: 0 for name in EXECUTABLES}, logs
    assert "Traceback" not in logs


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_node_exits_zero_on_a_signal(sig: signal.Signals) -> None:
    # A node name of this test only: a pose_estimator of an earlier test may still be in the DDS graph cache.
    name = f"exit_probe_{sig.name.lower()}_{os.getpid()}"
    proc = subprocess.Popen([executable("pose_estimator_node"), "--ros-args", "-r", f"__node:={name}"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=os.environ.copy())
    # Wait until the node is up (its last subscription is in the ROS graph), then signal it.
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    try:
        watcher = rclpy.create_node("watcher", context=ctx)
        deadline = time.monotonic() + START_S

        def up() -> bool:  # its last subscription exists: the constructor has finished
            infos = watcher.get_subscriptions_info_by_topic("/camera/features")
            return any(i.node_name == name for i in infos) or proc.poll() is not None

        while time.monotonic() < deadline and not up():
            time.sleep(0.05)  # the graph cache is filled by DDS discovery; poll it with a deadline
        assert up() and proc.poll() is None
        watcher.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
    proc.send_signal(sig)
    out, _ = proc.communicate(timeout=EXIT_S)
    assert proc.returncode == 0, out.decode()
    assert b"Traceback" not in out


def test_an_invalid_start_parameter_is_refused_with_its_reason() -> None:
    proc = subprocess.run(
        [executable("pose_estimator_node"), "--ros-args", "-p", "estimator:=magic"],
        capture_output=True, timeout=START_S, env=os.environ.copy(), check=False,
    )
    text = (proc.stdout + proc.stderr).decode()
    assert proc.returncode == 2, text
    assert "magic" in text and "posit_refined" in text
    assert "Traceback" not in text


def test_run_multiprocess_records_a_readable_bag(tmp_path) -> None:  # type: ignore[no-untyped-def]
    from rosbags.highlevel import AnyReader

    from crs_pbvs.experiment.multiprocess import run_multiprocess

    seen: list[float] = []
    bag = tmp_path / "mp"
    # Until converged (a condition; ~10 s on an idle machine), so every topic has flowed for a while and the
    # recorder, matched by DDS discovery on its own, has some of each; 180 s only bounds a failure.
    result = run_multiprocess(
        load_scenario(None), bag_dir=bag, timeout=180.0, until_converged=True, progress=lambda t, *_: seen.append(t)
    )
    assert all(code == 0 for code in result.exit_codes.values()), result.exit_codes
    assert set(result.exit_codes) == {*EXECUTABLES, "bag_recorder"}
    assert seen and result.frames > 0
    assert result.status_changes and result.status_changes[-1][1] == "converged"
    with AnyReader([bag]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    for topic in ("/joint_states", "/camera/features", "/object_pose", "/joint_velocity_controller/commands"):
        assert counts.get(topic, 0) > 0, counts
