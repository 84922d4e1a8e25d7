"""The multi-process graph on wall-clock time (DESIGN.md section 5): each node its own process, over DDS.

:class:`MultiProcessGraph` writes the scenario's node parameters (:func:`.parameters.scenario_parameters`) to a
ROS 2 ``--params-file``, starts ``vision_sim_node``, ``pose_estimator_node``, ``pbvs_controller_node``
(and ``bag_recorder_node`` when a bag is asked for), then ``robot_sim_node`` as separate processes with
``--ros-args --params-file``, and watches the topics from a monitor node of its own (a fresh Context in
this process). Stopping sends SIGINT to every process, as Ctrl-C would, and collects the exit codes.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import IO, Unpack

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from crs_common.environment import with_environment_prefix
from crs_common.ros import interfaces as itf

from .graph import GraphError
from .monitor import GraphMonitor
from .outcome import GraphRun, RunAccumulator, RunResult
from .parameters import (
    ScenarioOverrides,
    recorder_tf_parameters,
    scenario_parameters,
    scenario_with_overrides,
    write_params_file,
)
from .scenario import Scenario

#: Console script of each node (on PATH after ``pip install -e``; in ``lib/<pkg>/`` for ``ros2 run``).
EXECUTABLES = {
    "vision_sim": "vision_sim_node",
    "pose_estimator": "pose_estimator_node",
    "pbvs_controller": "pbvs_controller_node",
    "scene": "scene_node",
    "robot_sim": "robot_sim_node",
}


def executable(name: str) -> str:
    """The path of a console script: beside this Python interpreter (the venv), else on PATH."""
    local = Path(sys.executable).with_name(name)
    if local.exists():
        return str(local)
    from shutil import which

    found = which(name)
    if found is None:
        raise GraphError(f"executable {name!r}: expected it beside {sys.executable} or on PATH (pip install -e)")
    return found


def child_environment() -> dict[str, str]:
    """This process's environment, with the venv's prefix on AMENT_PREFIX_PATH (message definitions for bags)."""
    return dict(with_environment_prefix(os.environ.copy()))


class MultiProcessGraph(GraphRun):
    """The four executables (+ recorder) as processes, and a monitor in this process. Context manager."""

    def __init__(
        self,
        scenario: Scenario,
        *,
        bag_dir: str | Path | None = None,
        extra_args: dict[str, list[str]] | None = None,
        start_timeout: float = 120.0,
        bridge: tuple[str, int] | None = None,
        **overrides: Unpack[ScenarioOverrides],
    ) -> None:
        """``bridge``: (host, port) of a ``foxglove_bridge_node`` to start with the graph (None: none)."""
        self.scenario = scenario_with_overrides(scenario, **overrides)
        self.bag_dir = None if bag_dir is None else Path(bag_dir)
        self._tmp = tempfile.TemporaryDirectory(prefix="crs_graph_")
        params = scenario_parameters(self.scenario)
        params["bag_recorder"] = recorder_tf_parameters(self.scenario)
        if bridge is not None:
            params["foxglove_bridge"] = {"host": bridge[0], "port": int(bridge[1]),
                                         "hand_eye": params["scene"]["hand_eye"],
                                         "object_pose": params["scene"]["object_pose"]}
        self.params_file = write_params_file(params, Path(self._tmp.name) / "params.yaml")
        self.processes: dict[str, subprocess.Popen[bytes]] = {}
        self._logs: dict[str, IO[bytes]] = {}
        self.exit_codes: dict[str, int] = {}
        self.context = Context()
        rclpy.init(args=[], context=self.context)
        self.accumulator = RunAccumulator(self.scenario, start_ns=None)
        self.monitor = GraphMonitor(self.accumulator, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.monitor)
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._spinner = threading.Thread(target=self._spin, name="crs-monitor", daemon=True)
        self._spinner.start()
        self._wall_start = time.perf_counter()
        try:
            # Everything but the arm first; the arm once they are all in the ROS graph, so that the run starts
            # with every node listening (the recorder sees the first messages, the arm does not wait long).
            first = [n for n in EXECUTABLES if n != "robot_sim"]
            if self.bag_dir is not None:
                first.insert(0, "bag_recorder")
            if bridge is not None:
                first.insert(0, "foxglove_bridge")
            for name in first:
                self._start(name, (extra_args or {}).get(name, []))
            if not self.wait_for(lambda: set(first) <= set(self.monitor.get_node_names()), start_timeout):
                raise GraphError(f"nodes {first} not all up within {start_timeout} s:\n{self.logs()}")
            self._start("robot_sim", (extra_args or {}).get("robot_sim", []))
            if not self.wait_for(lambda: itf.JOINT_STATES.name in self.monitor.latest, start_timeout):
                raise GraphError(f"no /joint_states within {start_timeout} s of starting the processes:\n{self.logs()}")
        except BaseException:
            self.close()
            raise

    def _start(self, name: str, extra: list[str]) -> None:
        if name == "bag_recorder":
            cmd = [executable("bag_recorder_node"), "--ros-args", "--params-file", str(self.params_file),
                   "-p", f"output:={self.bag_dir}"]
        elif name == "foxglove_bridge":
            cmd = [executable("foxglove_bridge_node"), "--ros-args", "--params-file", str(self.params_file)]
        else:
            cmd = [executable(EXECUTABLES[name]), "--ros-args", "--params-file", str(self.params_file), *extra]
        log = open(Path(self._tmp.name) / f"{name}.log", "w+b")  # closed in close()
        self._logs[name] = log
        # A process group of its own: a Ctrl-C in the terminal reaches only this process, which then stops the
        # nodes in order (a second SIGINT from the terminal would make a node exit at once, unclean).
        self.processes[name] = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, env=child_environment(), process_group=0
        )

    def _spin(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                self.executor.spin_once(timeout_sec=0.05)

    def wait_for(self, condition: Callable[[], bool], timeout: float) -> bool:
        """Wait (wall clock) until ``condition()`` holds or a process dies; False on timeout or death."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                if condition():
                    return True
            if any(p.poll() is not None for p in self.processes.values()):
                return False
            self._stop.wait(0.05)
        return False

    def logs(self) -> str:
        """Everything the processes printed so far."""
        out = []
        for name, log in self._logs.items():
            log.flush()
            out.append(f"--- {name} ---\n{Path(log.name).read_text(errors='replace')}")
        return "\n".join(out)

    def run(
        self,
        duration: float | None = None,
        until_converged: bool = False,
        progress: Callable[[float, float, float, str], None] | None = None,
        progress_period: float = 0.5,
    ) -> RunResult:
        """Watch for ``duration`` s of wall time (default: the scenario's), or until the controller converged.

        ``progress(t_s, translation_error_m, rotation_error_rad, controller_status)`` every ``progress_period`` s.
        """
        limit = self.scenario.duration if duration is None else duration
        end = time.monotonic() + limit

        def done() -> bool:
            return until_converged and self.accumulator.status == "converged"

        while time.monotonic() < end:
            if self.wait_for(done, min(progress_period, max(0.0, end - time.monotonic()))):
                break
            if any(p.poll() is not None for p in self.processes.values()):
                break  # a process died: the result says what was reached; the logs say why
            if progress is not None:
                with self._lock:
                    acc = self.accumulator
                    t = acc.times[-1] if acc.times else 0.0
                    tr, rot = acc.latest_errors()
                    status = acc.status
                progress(t, tr, rot, status)
        return self.result()

    def result(self) -> RunResult:
        with self._lock:
            wall = time.perf_counter() - self._wall_start
            times = self.accumulator.times
            duration = times[-1] if times else 0.0
            res = self.accumulator.result(duration, wall, bag_dir=self.bag_dir)
        return replace(res, exit_codes=dict(self.exit_codes))

    def stop(self, timeout: float = 60.0) -> dict[str, int]:
        """SIGINT every process (robot first, so that the arm stops), wait, return the exit codes."""
        for name in reversed(list(self.processes)):
            proc = self.processes[name]
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout
        for name, proc in self.processes.items():
            try:
                self.exit_codes[name] = proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                self.exit_codes[name] = proc.wait()
        return dict(self.exit_codes)

    def close(self) -> None:
        """Stop the processes, the monitor and its context (idempotent)."""
        if any(p.poll() is None for p in self.processes.values()):
            self.stop()
        self._stop.set()
        if self._spinner.is_alive():
            self._spinner.join(5.0)
        if self.monitor is not None:
            self.executor.remove_node(self.monitor)
            self.monitor.destroy_node()
            self.monitor = None  # type: ignore[assignment]
            self.executor.shutdown()
            rclpy.try_shutdown(context=self.context)
        for log in self._logs.values():
            log.close()
        self._logs = {}
        self._tmp.cleanup()


def run_multiprocess(
    scenario: Scenario,
    *,
    bag_dir: str | Path | None = None,
    timeout: float | None = None,
    until_converged: bool = False,
    progress: Callable[[float, float, float, str], None] | None = None,
    **overrides: Unpack[ScenarioOverrides],
) -> RunResult:
    """Run ``scenario`` as separate processes on wall-clock time for ``timeout`` s (default: its duration).

    ``overrides``: ``estimator``, ``pixel_noise``, ``seed`` (:class:`.parameters.ScenarioOverrides`).
    Returns the :class:`RunResult` with ``exit_codes`` of every process after SIGINT (all 0 on a clean stop).
    """
    with MultiProcessGraph(scenario, bag_dir=bag_dir, **overrides) as g:
        g.run(timeout, until_converged=until_converged, progress=progress)
        g.stop()
        return g.result()
