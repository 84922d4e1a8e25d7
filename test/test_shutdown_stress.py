"""Shutdown under load (issue 10): every executable, stopped by SIGINT or SIGTERM at random moments beside two
CPU-bound processes, exits 0 with no traceback and no error, and the recorder's bag is complete.

A group is the eight executables started at once on a DDS domain of its own: the four nodes of the graph
(default parameters, so messages flow and timers, subscriptions and publishers are busy when the signal
comes), the scene node and the Foxglove bridge (its WebSocket server on a free port) on that graph, the
recorder on it and the player looping the reference bag on remapped topics. ``CRS_STRESS_COPIES`` groups
(default 4, domains ``ROS_DOMAIN_ID`` + 0..3, or ``CRS_STRESS_DOMAINS``) run side by side, one of them
importing at a time (the others meanwhile wait for their signals and shut down); a finished group is
replaced by the next, ``CRS_STRESS_CYCLES`` groups per copy (default 10: 4 x 10 x 8 = 320 stops), as many
as ``CRS_STRESS_BUDGET_S`` (default 480 s) allows, at least one group per copy. Each process gets SIGINT or
SIGTERM (drawn per process from ``CRS_STRESS_SEED``) 0-2 s after its group's nodes were all in the ROS graph.
Every process of every group must exit 0 and print no ``Traceback``/``Error``/``ERROR``/``exception``, and
every bag must be closed (its summary and metadata.yaml agree with an independent reader).

A race that hits 1 % of stops is caught with probability 1 - 0.99**320 = 96 % by the 320 stops (the test
prints the figure it reached). The machine bounds the rate: a group costs about 15 CPU-s (8
interpreters importing NumPy/SciPy/OpenCV/rclpy, running until the last node is up, and exiting; 25-35 CPU-s
while the pose estimator imported ``scipy.stats``), so 320 stops need about 600 CPU-s; on this
shared machine at a load average of 20 the 480 s budget gave the figure stated in the README. The issue's
race hit 10 of 48 (21 %): caught in the first group against the old code. ``make stress`` runs 100 cycles
per copy without a budget. A signal during start-up is tested separately: it exits 0 or with 128 + the signal number
(130 / 143), or the process is killed by it before its first line, never with a traceback.
"""

from __future__ import annotations

import os
import random
import re
import signal
import statistics
import subprocess
import sys
import time
from collections import Counter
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
COPIES = int(os.environ.get("CRS_STRESS_COPIES", "4"))
CYCLES = int(os.environ.get("CRS_STRESS_CYCLES", "10"))  # groups per copy
SEED = int(os.environ.get("CRS_STRESS_SEED", "0"))
BUDGET_S = float(os.environ.get("CRS_STRESS_BUDGET_S", "480"))  # no group is started after this, s
MIN_STOPS = 32  # one group per copy: what even a machine under heavy load must reach within the budget
MAX_DELAY_S = 2.0  # the signal comes 0..2 s after the group's nodes are all in the ROS graph
UP_TIMEOUT_S = 180.0  # 32 processes importing NumPy/SciPy/OpenCV/rclpy beside two busy loops on two cores
EXIT_TIMEOUT_S = 90.0  # a hang, not a slow exit: at a load of 20 one exit took > 30 s (finalisation ~1.3 s alone)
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


def stress_domains(copies: int) -> list[int]:
    """The DDS domain of each copy: ``CRS_STRESS_DOMAINS`` (comma-separated, repeated over the copies if
    shorter; copies may share one), else ``copies`` domains from the test's own one up (down if that would
    pass 101, Fast DDS's last)."""
    listed = [int(d) for d in os.environ.get("CRS_STRESS_DOMAINS", "").split(",") if d.strip()]
    if listed:
        return [listed[k % len(listed)] for k in range(copies)]
    base = int(os.environ["ROS_DOMAIN_ID"])
    step = 1 if base + copies - 1 <= 101 else -1
    return [base + step * k for k in range(copies)]


@pytest.fixture(scope="module")
def monitors() -> Iterator[dict[int, Node]]:
    """Per stress domain, a node of this process (own Context) whose graph cache shows that domain's nodes."""
    nodes: dict[int, Node] = {}
    try:
        for domain in sorted(set(stress_domains(COPIES))):
            context = Context()
            rclpy.init(args=[], context=context, domain_id=domain)
            nodes[domain] = Node(f"stress_monitor_{domain}", context=context)
        yield nodes
    finally:
        for node in nodes.values():
            context = node.context
            node.destroy_node()
            rclpy.try_shutdown(context=context)


@dataclass
class Started:
    name: str  # executable
    node_name: str  # unique per group (so that a node of an earlier group still known to DDS cannot stand in)
    proc: subprocess.Popen[bytes]
    stdout: Path
    stderr: Path
    up_at: float | None = None  # monotonic s when its node appeared in the ROS graph
    signal_at: float | None = None  # up_at + its random delay
    sig: signal.Signals = signal.SIGINT
    signalled_at: float | None = None
    checked: bool = False  # exit code and output checked
    exit_s: float = 0.0  # from the signal to the exit being seen, s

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


def start(name: str, node_name: str, folder: Path, extra: list[str], domain: int | None = None) -> Started:
    out, err = folder / f"{node_name}.out", folder / f"{node_name}.err"
    cmd = [executable(name), "--ros-args", "-r", f"__node:={node_name}", *extra]
    env = child_environment()
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    with open(out, "wb") as o, open(err, "wb") as e:
        proc = subprocess.Popen(cmd, stdout=o, stderr=e, env=env, cwd=folder)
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


@dataclass
class Group:
    """The eight executables of one copy's cycle, on the copy's domain."""

    copy: int
    cycle: int
    domain: int
    folder: Path
    started: list[Started]
    t_start: float

    @property
    def label(self) -> str:
        return f"copy {self.copy} (domain {self.domain}), cycle {self.cycle}"

    @property
    def bag(self) -> Path:
        return self.folder / "bag"


def start_group(copy: int, cycle: int, domain: int, root: Path, params: Path) -> Group:
    folder = root / f"copy{copy}_cycle{cycle:03d}"
    folder.mkdir()
    started = []
    for name in EXECUTABLES:
        extra: list[str] = []
        if name == "bag_recorder_node":
            extra = ["-p", f"output:={folder / 'bag'}", "-p", "flush_interval:=0.2"]
        elif name == "bag_player_node":
            extra = ["--params-file", str(params)]
        elif name == "foxglove_bridge_node":
            extra = ["-p", "port:=0"]
        node_name = f"stress_{name.removesuffix('_node')}_{os.getpid()}_{copy}_{cycle}"
        started.append(start(name, node_name, folder, extra, domain))
    return Group(copy, cycle, domain, folder, started, time.monotonic())


def advance(group: Group, monitor: Node, now: float) -> bool:
    """One look at a group: note nodes that came up, send the signals that are due, check exits.

    Returns True when every process has exited cleanly; fails the test on anything unclean."""
    names: set[str] | None = None
    for s in group.started:
        if s.up_at is None:
            if s.proc.poll() is not None:
                pytest.fail(f"{group.label}: {s.name} exited before its node was up:\n{s.output()}")
            if names is None:
                names = set(monitor.get_node_names())
            if s.node_name in names:
                s.up_at = now
            elif now - group.t_start > UP_TIMEOUT_S:
                pytest.fail(f"{group.label}: {s.name} not in the ROS graph within {UP_TIMEOUT_S} s")
        elif s.signal_at is None:
            # The moments are drawn once the whole group is up, so that messages flow when the signals come.
            if all(o.up_at is not None for o in group.started):
                rng = random.Random(f"{SEED}/{group.copy}/{group.cycle}/{s.name}")  # per process: reproducible draws
                s.sig, s.signal_at = rng.choice([signal.SIGINT, signal.SIGTERM]), now + rng.uniform(0.0, MAX_DELAY_S)
        elif s.signalled_at is None:
            if s.proc.poll() is not None:
                pytest.fail(f"{group.label}: {s.name} exited before its signal:\n{s.output()}")
            if s.signal_at is not None and now >= s.signal_at:
                s.proc.send_signal(s.sig)
                s.signalled_at = now
        elif s.proc.poll() is None:
            if now - s.signalled_at > EXIT_TIMEOUT_S:
                pytest.fail(f"{group.label}: {s.name} still running {EXIT_TIMEOUT_S} s after {s.sig.name}")
        elif not s.checked:
            assert s.proc.returncode == 0, f"{group.label}, {s.sig.name}:\n{s.output()}"
            assert not s.unclean_lines(), f"{group.label}, {s.sig.name}:\n{s.output()}"
            s.checked, s.exit_s = True, now - s.signalled_at
    return all(s.checked for s in group.started)


def test_every_executable_exits_cleanly_on_signals_under_load(
    tmp_path: Path, cpu_load: list[subprocess.Popen[bytes]], monitors: dict[int, Node]
) -> None:
    params = player_params(tmp_path / "player.yaml")
    domains = stress_domains(COPIES)
    stops = 0
    recorded = 0
    signals: dict[str, int] = {"SIGINT": 0, "SIGTERM": 0}
    exits: list[float] = []
    t0 = time.monotonic()
    groups: dict[int, Group | None] = {copy: None for copy in range(COPIES)}
    next_cycle = dict.fromkeys(range(COPIES), 0)
    try:
        while any(g is not None for g in groups.values()) or any(c < CYCLES for c in next_cycle.values()):
            # One group imports at a time (32 processes starting at once only thrash two cores); the others
            # meanwhile wait for their signals, shut down and have their bags checked.
            starting = any(s.up_at is None for g in groups.values() if g is not None for s in g.started)
            for copy, group in groups.items():
                if group is None:
                    if next_cycle[copy] < CYCLES and not starting and time.monotonic() - t0 < BUDGET_S:
                        groups[copy] = start_group(copy, next_cycle[copy], domains[copy], tmp_path, params)
                        next_cycle[copy] += 1
                        starting = True
                    elif time.monotonic() - t0 >= BUDGET_S:
                        next_cycle[copy] = CYCLES  # the budget is spent: no more groups
                    continue
                if advance(group, monitors[group.domain], time.monotonic()):
                    recorded += check_bag(group.bag)
                    stops += len(group.started)
                    for s in group.started:
                        signals[s.sig.name] += 1
                        exits.append(s.exit_s)
                    groups[copy] = None
            assert all(p.poll() is None for p in cpu_load), "a busy process died: the load was not there"
            time.sleep(0.01)  # polling the processes and the graph caches (filled by rmw's threads)
    finally:
        for group in groups.values():
            if group is not None:
                stop_all(group.started)
    elapsed = time.monotonic() - t0
    caught = 1.0 - 0.99**stops
    print(f"{stops} clean stops ({signals}) of {COPIES * CYCLES * len(EXECUTABLES)} planned in {elapsed:.0f} s "
          f"(budget {BUDGET_S:g} s), {recorded} messages recorded; a 1 % race would have been caught with "
          f"probability {caught:.0%}; exit after the signal: median {statistics.median(exits or [0]):.1f} s, "
          f"max {max(exits or [0]):.1f} s")
    assert stops >= min(MIN_STOPS, COPIES * CYCLES * len(EXECUTABLES)), f"only {stops} stops within {BUDGET_S} s"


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


def test_a_signal_right_after_spawn_is_silent(tmp_path: Path, cpu_load: list[subprocess.Popen[bytes]]) -> None:
    """Signalled 0-300 ms after the spawn, inside the interpreter's own start-up (``site``, the .pth files, the
    bootstrapper's re-exec): killed by the signal before the console script's first line, 128 + signal after
    it, 0 once ``run_node`` has taken over; never a traceback or Python's "Fatal Python error"."""
    rng = random.Random(SEED + 2)
    outcomes: Counter[int] = Counter()
    for i in range(24):
        name = EXECUTABLES[i % len(EXECUTABLES)]
        sig = (signal.SIGINT, signal.SIGTERM)[i % 2]
        extra = ["-p", f"output:={tmp_path / f'early_bag{i}'}"] if name == "bag_recorder_node" else []
        env = child_environment()
        if i % 4 >= 2:  # as from a fresh shell: the ros_wheels_bootstrapper .pth re-executes the interpreter
            env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
        out, err = tmp_path / f"early{i}.out", tmp_path / f"early{i}.err"
        with open(out, "wb") as o, open(err, "wb") as e:
            proc = subprocess.Popen([executable(name), "--ros-args", *extra], stdout=o, stderr=e, env=env)
        try:
            time.sleep(rng.uniform(0.0, 0.3))  # the random moment itself
            proc.send_signal(sig)
            code = proc.wait(timeout=EXIT_TIMEOUT_S)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        text = out.read_text(errors="replace") + err.read_text(errors="replace")
        assert code in (0, -sig, 128 + sig), f"{name}, {sig.name}: exit {code}\n{text}"
        assert "Traceback" not in text and "Fatal Python error" not in text, f"{name}, {sig.name}:\n{text}"
        outcomes[code] += 1
    print(f"exit codes of 24 early signals: {dict(outcomes)}")
