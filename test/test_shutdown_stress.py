"""Shutdown under load (issue 10): every executable, stopped by SIGINT or SIGTERM at random moments beside two
CPU-bound processes, exits 0 with no traceback and no error, and the recorder's bag is complete.

Each cycle starts the eight executables at once: the four nodes of the graph (default parameters, so
messages flow and timers, subscriptions and publishers are busy when the signal comes), the scene node and
the Foxglove bridge (its WebSocket server on a free port) on that graph, the recorder on it and the player
looping the reference bag on remapped topics. When all eight are in the ROS graph, each
gets SIGINT or SIGTERM at its own random moment 0-3 s later (seeded: ``CRS_STRESS_SEED``). Every process
of every cycle must exit 0, print no ``Traceback``/``Error``/``ERROR``/``exception``, and the bag must be
closed (its summary and metadata.yaml agree with an independent reader).

``CRS_STRESS_CYCLES`` cycles, default 6: 48 process stops, about 60-90 s beside the two busy loops on an
otherwise idle two-core machine (each start costs 1-2 CPU-s of imports, so the stops per CI second are
bounded by the machine, not by the test). A race that hits 1 % of stops is caught with probability
1 - 0.99**48 = 38 % per CI run; one that hits 5 %, 91 %. The issue's race hit 10 of 48 (21 %): caught in
cycle 0 when the test was run against the old code. ``make stress`` runs 100 cycles (800 stops: a 1 % race
is caught with 99.97 %). A signal during start-up is tested separately: it exits 0 or with 128 + the
signal number (130 / 143), never with a traceback.
"""

from __future__ import annotations

import os
import random
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import rclpy
import yaml
from rclpy.context import Context
from rclpy.node import Node
from rosbags.highlevel import AnyReader

from crs_pbvs.bag.metadata import load_metadata
from crs_pbvs.bag.recording import GRAPH_TOPIC_TYPES
from crs_pbvs.experiment.multiprocess import child_environment, executable

pytestmark = [pytest.mark.slow, pytest.mark.ros]

ROOT = Path(__file__).resolve().parents[1]
CYCLES = int(os.environ.get("CRS_STRESS_CYCLES", "6"))
SEED = int(os.environ.get("CRS_STRESS_SEED", "0"))
MAX_DELAY_S = 3.0  # the signal comes 0..3 s after the node is up
UP_TIMEOUT_S = 120.0  # six processes importing NumPy/SciPy/OpenCV/rclpy beside two busy loops on two cores
EXIT_TIMEOUT_S = 30.0
#: What an unclean exit prints (Python tracebacks, rclpy's RCLError/RuntimeError, rcutils' [ERROR] lines,
#: "The following exception was never retrieved" of rclpy's Task.__del__).
UNCLEAN = re.compile(r"Traceback|Error|ERROR|exception")

EXECUTABLES = (
    "robot_sim_node",
    "vision_sim_node",
    "pose_estimator_node",
    "pbvs_controller_node",
    "scene_node",
    "foxglove_bridge_node",
    "bag_recorder_node",
    "bag_player_node",
)


def wait_until(condition: Callable[[], bool], timeout_s: float, period_s: float = 0.02) -> bool:
    """Poll ``condition`` until it holds (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(period_s)  # polling the graph cache / a process, filled by other threads or processes
    return True


@pytest.fixture(scope="module")
def cpu_load() -> Iterator[list[subprocess.Popen[bytes]]]:
    """Two CPU-bound processes beside the test (this machine has two cores), killed at the end."""
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        yield busy
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def monitor() -> Iterator[Node]:
    """A node of this process (own Context) whose graph cache shows the executables' nodes."""
    context = Context()
    rclpy.init(args=[], context=context)
    node = Node("stress_monitor", context=context)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)


@dataclass
class Started:
    name: str  # executable
    node_name: str  # unique per cycle (so that a node of an earlier cycle still known to DDS cannot stand in)
    proc: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path

    def output(self) -> str:
        return (
            f"--- {self.name} ({self.node_name}) exit {self.proc.returncode}\n"
            f"stdout:\n{self.stdout.read_text(errors='replace')}\nstderr:\n{self.stderr.read_text(errors='replace')}"
        )

    def unclean_lines(self) -> list[str]:
        text = self.stdout.read_text(errors="replace") + self.stderr.read_text(errors="replace")
        return [line for line in text.splitlines() if UNCLEAN.search(line)]


def player_params(path: Path) -> Path:
    """Parameters of the player: loop the reference bag on /replay/... (the live graph keeps its topics)."""
    remap = [f"{topic}:=/replay{topic}" for topic in GRAPH_TOPIC_TYPES]
    params = {"/**": {"ros__parameters": {"bag": str(ROOT / "bags" / "reference"), "loop": True, "remap": remap}}}
    path.write_text(yaml.safe_dump(params))
    return path


def start(name: str, node_name: str, folder: Path, extra: list[str]) -> Started:
    out, err = folder / f"{node_name}.out", folder / f"{node_name}.err"
    cmd = [executable(name), "--ros-args", "-r", f"__node:={node_name}", *extra]
    with open(out, "wb") as o, open(err, "wb") as e:
        proc = subprocess.Popen(cmd, stdout=o, stderr=e, env=child_environment(), cwd=folder)
    return Started(name, node_name, proc, out, err)


def stop_all(started: list[Started]) -> None:
    for s in started:
        if s.proc.poll() is None:
            s.proc.kill()
            s.proc.wait()


def check_bag(bag: Path) -> int:
    """The recorder's bag is finalised: metadata.yaml, the MCAP summary and rosbags agree; returns its count."""
    md = load_metadata(bag)
    with AnyReader([bag]) as reader:
        counted = sum(1 for _ in reader.messages())
        summary = sum(c.msgcount for c in reader.connections)
    assert md.message_count == counted == summary, (bag, md.message_count, counted, summary)
    return counted


def test_every_executable_exits_cleanly_on_signals_under_load(
    tmp_path: Path, cpu_load: list[subprocess.Popen[bytes]], monitor: Node
) -> None:
    rng = random.Random(SEED)
    params = player_params(tmp_path / "player.yaml")
    stops = 0
    recorded = 0
    for cycle in range(CYCLES):
        folder = tmp_path / f"cycle{cycle:03d}"
        folder.mkdir()
        bag = folder / "bag"
        started: list[Started] = []
        try:
            for name in EXECUTABLES:
                extra: list[str] = []
                if name == "bag_recorder_node":
                    extra = ["-p", f"output:={bag}", "-p", "flush_interval:=0.2"]
                elif name == "bag_player_node":
                    extra = ["--params-file", str(params)]
                elif name == "foxglove_bridge_node":
                    extra = ["-p", "port:=0"]
                node_name = f"stress_{name.removesuffix('_node')}_{os.getpid()}_{cycle}"
                started.append(start(name, node_name, folder, extra))

            def up(started: list[Started] = started) -> bool:
                names = set(monitor.get_node_names())
                return all(s.node_name in names for s in started) or any(s.proc.poll() is not None for s in started)

            assert wait_until(up, UP_TIMEOUT_S), f"cycle {cycle}: not all up in {UP_TIMEOUT_S} s"
            early = [s for s in started if s.proc.poll() is not None]
            assert not early, "\n".join(s.output() for s in early)
            t_up = time.monotonic()
            schedule = sorted(
                ((rng.uniform(0.0, MAX_DELAY_S), rng.choice([signal.SIGINT, signal.SIGTERM]), s) for s in started),
                key=lambda item: item[0],
            )
            for delay, sig, s in schedule:
                time.sleep(max(0.0, t_up + delay - time.monotonic()))  # the random moment itself, not a wait
                s.proc.send_signal(sig)
            for _, sig, s in schedule:
                try:
                    s.proc.wait(timeout=EXIT_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    pytest.fail(f"cycle {cycle}: {s.name} still running {EXIT_TIMEOUT_S} s after {sig.name}")
                assert s.proc.returncode == 0, f"cycle {cycle}, {sig.name}:\n{s.output()}"
                assert not s.unclean_lines(), f"cycle {cycle}, {sig.name}:\n{s.output()}"
                stops += 1
            recorded += check_bag(bag)
            assert all(p.poll() is None for p in cpu_load), "a busy process died: the load was not there"
        finally:
            stop_all(started)
    assert stops == CYCLES * len(EXECUTABLES)
    print(f"{stops} clean stops in {CYCLES} cycles, {recorded} messages recorded")


def caught_signals(pid: int) -> int:
    """The process's caught-signal mask (``SigCgt`` of /proc/<pid>/status); 0 if it has exited."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return int(line.split()[1], 16)
    except (FileNotFoundError, ProcessLookupError):
        pass
    return 0


def test_a_signal_during_start_up_exits_cleanly(tmp_path: Path, cpu_load: list[subprocess.Popen[bytes]]) -> None:
    """Signalled while importing or loading parameters: exit 0 or 128 + signal, no traceback.

    The signal is sent once the console script has installed its start-up handlers (SIGTERM is caught:
    before that, the Python interpreter itself is still starting), at a random moment of the next 2 s.
    """
    rng = random.Random(SEED + 1)
    for round_ in range(2):
        started = []
        for name in EXECUTABLES:
            extra = ["-p", f"output:={tmp_path / f'bag{round_}'}"] if name == "bag_recorder_node" else []
            if name == "bag_player_node":
                extra = ["-p", f"bag:={ROOT / 'bags' / 'reference'}", "-p", "loop:=true"]
            if name == "foxglove_bridge_node":
                extra = ["-p", "port:=0"]
            started.append(start(name, f"startup_{name.removesuffix('_node')}_{round_}", tmp_path, extra))
        try:
            outcomes = []
            for s in started:
                assert wait_until(lambda s=s: caught_signals(s.proc.pid) & (1 << (signal.SIGTERM - 1)) != 0, 60.0)
                sig = rng.choice([signal.SIGINT, signal.SIGTERM])
                time.sleep(rng.uniform(0.0, 2.0))  # the random moment itself
                s.proc.send_signal(sig)
                outcomes.append((s, sig))
            for s, sig in outcomes:
                code = s.proc.wait(timeout=EXIT_TIMEOUT_S)
                assert code in (0, 128 + sig), f"{sig.name}:\n{s.output()}"
                assert "Traceback" not in s.output(), s.output()
        finally:
            stop_all(started)
