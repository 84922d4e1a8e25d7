#!/usr/bin/env python3
"""Soak (issue 10): memory and file descriptors stay flat, no message is lost, nothing warns.

Two parts, run one after the other (``make soak`` runs both with the defaults):

- ``inprocess``: the in-process graph with its bag for ``--sim-duration`` s of simulated time (default
  3600) in a child process (``soak.py inprocess-child``), so that its rcutils log lines (written by C to
  stderr) can be read. The run-result history the graph keeps for figures (one entry per camera frame,
  growing by design) is reset every simulated minute; what is measured is the nodes, the executor and the
  bag writer. Messages: the bag's per-topic counts (metadata.yaml and rosbags, an independent reader)
  against the graph's published counts.
- ``multiprocess``: the four executables, the scene node and the recorder as processes for
  ``--wall-duration`` s of wall time (default 600); the recorder starts first, the arm (which every other
  node follows) last. The nodes are stopped first (SIGINT, robot first), the recorder last, so that every
  published message can reach the bag. Messages: the bag's per-topic counts against the line every node
  logs at shutdown, "published {...}, before the last subscription matched {...}": a volatile reader gets
  nothing its writer sent before DDS discovery matched the two (``ros2 bag record`` alike), so what must
  be in the bag is every message sent after its publisher's last subscription matched, exactly counted by
  the publisher (``crs_common.ros.node.CountedPublisher``); fewer is a loss, more a foreign publisher.

Each process's resident memory (VmRSS of /proc/<pid>/status) and open descriptors (/proc/<pid>/fd) are
sampled every ``--period`` s; growth = last sample - the sample at the end of the warm-up (the first
``--warmup`` fraction of the part), must stay under 5 MB; descriptors must not grow. Any ``[WARN]`` or
``[ERROR]`` log line fails the soak. Prints the figures; exit code 1 if a bound is broken.

    make soak                                   # 1 h simulated + 10 min wall, the default scenario
    .venv/bin/python scripts/soak.py --sim-duration 600 --wall-duration 120 --camera-rate 10 --control-rate 20
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

GROWTH_LIMIT_MB = 5.0
LOG_PROBLEM = re.compile(r"\[(WARN|ERROR|FATAL)\]|Traceback")


@dataclass
class Samples:
    """RSS (MB) and descriptor counts of one process over time (wall s since the part started)."""

    t: list[float] = field(default_factory=list)
    rss_mb: list[float] = field(default_factory=list)
    fds: list[int] = field(default_factory=list)

    def add(self, t: float, pid: int) -> None:
        try:
            status = Path(f"/proc/{pid}/status").read_text()
            fds = len(os.listdir(f"/proc/{pid}/fd"))
        except (FileNotFoundError, ProcessLookupError):
            return  # exited between two samples
        rss_kb = int(re.search(r"^VmRSS:\s+(\d+)", status, re.M).group(1))  # type: ignore[union-attr]
        self.t.append(t)
        self.rss_mb.append(rss_kb / 1024.0)
        self.fds.append(fds)

    def figures(self, warmup: float) -> dict[str, float]:
        """Figures after the warm-up: RSS at its end, last, growth, peak; descriptors likewise."""
        if len(self.t) < 3:
            raise RuntimeError(f"only {len(self.t)} samples: the part ended too soon")
        end = self.t[-1] * warmup
        k = next(i for i, t in enumerate(self.t) if t >= end)
        k = min(k, len(self.t) - 2)
        # The least-squares slope after the warm-up: a steady creep shows there even when the growth is small.
        slope = statistics.linear_regression(self.t[k:], self.rss_mb[k:]).slope if len(self.t) - k >= 2 else 0.0
        return {
            "rss_slope_mb_per_h": slope * 3600.0,
            "rss_warm_mb": self.rss_mb[k],
            "rss_last_mb": self.rss_mb[-1],
            "rss_growth_mb": self.rss_mb[-1] - self.rss_mb[k],
            "rss_peak_after_warmup_mb": max(self.rss_mb[k:]),
            "fds_warm": self.fds[k],
            "fds_last": self.fds[-1],
            "fds_max_after_warmup": max(self.fds[k:]),
            "samples": len(self.t),
        }


def log_problems(text: str) -> list[str]:
    return [line for line in text.splitlines() if LOG_PROBLEM.search(line)]


def bag_counts(bag: Path) -> tuple[Counter[str], Counter[str]]:
    """Per-topic message counts of a closed bag: from metadata.yaml and from rosbags (independent reader)."""
    from rosbags.highlevel import AnyReader

    from crs_pbvs.bag.metadata import load_metadata

    md = load_metadata(bag)
    meta = Counter({t.name: t.message_count for t in md.topics})
    with AnyReader([bag]) as reader:
        independent: Counter[str] = Counter()
        for connection in reader.connections:
            independent[connection.topic] += connection.msgcount
    return meta, independent


# -- in-process part -------------------------------------------------------------------------------------


def inprocess_child(args: argparse.Namespace) -> int:
    """Run the in-process graph with a bag; print progress lines and a final JSON line of counts."""
    from crs_pbvs.experiment.graph import InProcessGraph
    from crs_pbvs.experiment.outcome import RunAccumulator
    from crs_pbvs.experiment.scenario import load_scenario

    scenario = load_scenario(None)
    scenario = scenario.replace(
        duration=args.sim_duration,
        camera_rate=args.camera_rate or scenario.camera_rate,
        control_rate=args.control_rate or scenario.control_rate,
    )
    with InProcessGraph(scenario, bag_dir=Path(args.bag)) as graph:
        while graph.now < args.sim_duration - 1e-9:
            graph.run(duration=min(60.0, args.sim_duration - graph.now))
            graph.accumulator = graph.monitor.accumulator = RunAccumulator(graph.scenario)  # history for figures
            print(f"t_sim {graph.now:.1f}", flush=True)
        # the graph's own counters (its result() needs the run history, which the soak resets)
        published = {t: int(n) for t, n in graph._published().items() if t in graph.topics}
    print("RESULT " + json.dumps({"published": published}), flush=True)
    return 0


def run_inprocess(args: argparse.Namespace, work: Path) -> tuple[dict[str, object], list[str]]:
    bag = work / "inprocess_bag"
    log = work / "inprocess.log"
    cmd = [sys.executable, __file__, "inprocess-child", "--bag", str(bag), "--sim-duration", str(args.sim_duration)]
    if args.camera_rate:
        cmd += ["--camera-rate", str(args.camera_rate)]
    if args.control_rate:
        cmd += ["--control-rate", str(args.control_rate)]
    samples = Samples()
    t0 = time.monotonic()
    out = work / "inprocess.out"
    with open(log, "wb") as err, open(out, "wb") as stdout:
        proc = subprocess.Popen(cmd, stdout=stdout, stderr=err)
        next_sample = t0
        while proc.poll() is None:
            now = time.monotonic()
            done = out.read_text().splitlines()
            finished = any(line.startswith("t_sim ") and float(line.split()[1]) >= args.sim_duration - 1e-6
                           for line in done[-2:])
            if not finished:  # the graph is closing: what it frees there is not the run's figure
                samples.add(now - t0, proc.pid)
            memory = f"RSS {samples.rss_mb[-1]:.1f} MB, {samples.fds[-1]} fds" if samples.t else ""
            print(f"  inprocess: wall {now - t0:.0f} s, {done[-1] if done else 'starting'}, {memory}", flush=True)
            next_sample += args.period
            try:
                proc.wait(timeout=max(0.0, next_sample - time.monotonic()))  # the next sample, or the end
            except subprocess.TimeoutExpired:
                pass
    lines = out.read_text().splitlines()
    problems = []
    if proc.returncode != 0:
        problems.append(f"in-process child exited {proc.returncode}")
    logs = log.read_text(errors="replace")
    problems += [f"in-process log: {line}" for line in log_problems(logs)]
    result = next((json.loads(line[7:]) for line in lines if line.startswith("RESULT ")), {"published": {}})
    published = Counter(result["published"])
    meta, independent = bag_counts(bag)
    lost = {t: published[t] - meta[t] for t in published if published[t] != meta[t]}
    if lost:
        problems.append(f"in-process bag: published - recorded per topic: {lost}")
    if meta != independent:
        problems.append(f"in-process bag: metadata.yaml {dict(meta)} != rosbags {dict(independent)}")
    figures = samples.figures(args.warmup)
    figures.update(
        wall_s=round(time.monotonic() - t0, 1),
        sim_s=args.sim_duration,
        published=sum(published.values()),
        recorded=sum(meta.values()),
    )
    return figures, problems


# -- multi-process part ----------------------------------------------------------------------------------


#: The line every GraphNode logs at shutdown (``crs_common.ros.node.run_node``).
PUBLISHED_LINE = re.compile(r"published (\{[^}]*\}), before the last subscription matched (\{[^}]*\})")


def run_multiprocess(args: argparse.Namespace, work: Path) -> tuple[dict[str, dict[str, object]], list[str]]:
    import ast

    from crs_pbvs.experiment.multiprocess import MultiProcessGraph
    from crs_pbvs.experiment.scenario import load_scenario

    bag = work / "multiprocess_bag"
    problems: list[str] = []
    samples: dict[str, Samples] = {}
    published: Counter[str] = Counter()
    extra = {"robot_sim": ["-p", f"command_timeout:={args.command_timeout}"]}
    # MultiProcessGraph starts the recorder first, the arm (which everything follows) last.
    with MultiProcessGraph(load_scenario(None), bag_dir=bag, extra_args=extra) as graph:
        t0 = time.monotonic()  # every process is up
        samples = {name: Samples() for name in graph.processes}
        end = t0 + args.wall_duration
        while time.monotonic() < end:
            now = time.monotonic()
            for name, proc in graph.processes.items():
                samples[name].add(now - t0, proc.pid)
            dead = {n: p.returncode for n, p in graph.processes.items() if p.poll() is not None}
            if dead:
                problems.append(f"multi-process: died during the soak: {dead}")
                break
            memory = ", ".join(f"{n} {s.rss_mb[-1]:.1f} MB {s.fds[-1]} fds" for n, s in samples.items() if s.t)
            print(f"  multiprocess: wall {now - t0:.0f} s: {memory}", flush=True)
            graph.wait_for(lambda: False, min(args.period, max(0.0, end - time.monotonic())))
        # Nodes first (robot first, so the arm stops), each waited for; the recorder last.
        order = [n for n in ("robot_sim", "pbvs_controller", "pose_estimator", "vision_sim", "scene")
                 if n in graph.processes]
        for name in [*order, "bag_recorder"]:
            proc = graph.processes[name]
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=60)
            if code != 0:
                problems.append(f"multi-process: {name} exited {code}")
        logs = graph.logs()
    problems += [f"multi-process log: {line}" for line in log_problems(logs)]
    before: Counter[str] = Counter()
    for match in PUBLISHED_LINE.finditer(logs):
        published.update(ast.literal_eval(match.group(1)))
        before.update(ast.literal_eval(match.group(2)))
    meta, independent = bag_counts(bag)
    # /tf is not published by any node: the recorder writes it into the bag from /joint_states (tf:=true).
    from crs_pbvs.scene.tf import TF_TOPIC

    recorded_topics = set(meta) - {TF_TOPIC}
    # A volatile subscription gets nothing its writer sent before the two had matched (DDS discovery; `ros2
    # bag record` alike); each publisher counts what it sent before its last subscription matched. Lost =
    # a message sent after that and not in the bag.
    lost = {t: published[t] - before[t] - meta[t] for t in recorded_topics if published[t] - before[t] > meta[t]}
    surplus = {t: meta[t] - published[t] for t in recorded_topics if meta[t] > published[t]}
    if lost:
        problems.append(f"multi-process bag: messages sent after the recorder matched and not recorded: {lost}")
    if surplus:
        problems.append(f"multi-process bag: more recorded than published (a foreign publisher?): {surplus}")
    if meta != independent:
        problems.append(f"multi-process bag: metadata.yaml {dict(meta)} != rosbags {dict(independent)}")
    figures: dict[str, dict[str, object]] = {}
    for name, s in samples.items():
        figures[name] = dict(s.figures(args.warmup))
    figures["bag"] = {
        "published": sum(published[t] for t in recorded_topics),
        "before_matched": sum(before[t] for t in recorded_topics),
        "missing": {t: published[t] - meta[t] for t in recorded_topics if published[t] != meta[t]},
        "before_per_topic": {t: before[t] for t in recorded_topics if before[t]},
        "recorded": sum(meta[t] for t in recorded_topics),
        "derived": meta[TF_TOPIC],
    }
    return figures, problems


def check_bounds(name: str, f: dict[str, object]) -> list[str]:
    out = []
    growth = float(f["rss_growth_mb"])  # type: ignore[arg-type]
    if growth >= GROWTH_LIMIT_MB:
        out.append(f"{name}: RSS grew {growth:.2f} MB after warm-up (limit {GROWTH_LIMIT_MB} MB)")
    if int(f["fds_last"]) > int(f["fds_warm"]):  # type: ignore[call-overload]
        out.append(f"{name}: open descriptors grew {f['fds_warm']} -> {f['fds_last']}")
    return out


def row(name: str, f: dict[str, object]) -> str:
    return (
        f"{name:<16} RSS {float(f['rss_warm_mb']):7.1f} -> {float(f['rss_last_mb']):7.1f} MB "  # type: ignore[arg-type]
        f"(growth {float(f['rss_growth_mb']):+6.2f} MB, peak {float(f['rss_peak_after_warmup_mb']):7.1f}, "  # type: ignore[arg-type]
        f"trend {float(f['rss_slope_mb_per_h']):+.2f} MB/h wall)"  # type: ignore[arg-type]
        f"   fds {f['fds_warm']} -> {f['fds_last']} (max {f['fds_max_after_warmup']})   {f['samples']} samples"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parts = ["all", "inprocess", "multiprocess", "inprocess-child"]
    parser.add_argument("part", nargs="?", default="all", choices=parts)
    parser.add_argument("--sim-duration", type=float, default=3600.0, help="in-process part, s of simulated time")
    parser.add_argument("--wall-duration", type=float, default=600.0, help="multi-process part, s of wall time")
    parser.add_argument("--camera-rate", type=float, default=0.0, help="in-process camera rate, Hz (0: scenario's)")
    parser.add_argument("--control-rate", type=float, default=0.0, help="in-process control rate, Hz (0: scenario's)")
    parser.add_argument("--command-timeout", type=float, default=0.5,
                        help="multi-process robot_sim command_timeout, s (robot_sim's default is 0.1; on a shared "
                        "machine at a load of 10-20 the controller process can be descheduled for longer, and then "
                        "the arm stops and warns, as it should)")
    parser.add_argument("--period", type=float, default=5.0, help="sampling period, wall s")
    parser.add_argument("--warmup", type=float, default=0.2, help="fraction of each part that is warm-up")
    parser.add_argument("--bag", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.part == "inprocess-child":
        return inprocess_child(args)
    from crs_common.environment import ensure_environment_prefix

    ensure_environment_prefix()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    problems: list[str] = []
    lines: list[str] = []
    with tempfile.TemporaryDirectory(prefix="crs_soak_") as tmp:
        work = Path(tmp)
        if args.part in ("all", "inprocess"):
            rates = f"camera {args.camera_rate or 'scenario'} Hz, control {args.control_rate or 'scenario'} Hz"
            print(f"in-process graph + bag, {args.sim_duration:g} s simulated ({rates})", flush=True)
            f, p = run_inprocess(args, work)
            problems += p + check_bounds("in-process", f)
            lines.append(f"in-process: {f['sim_s']:g} s simulated in {f['wall_s']:g} s wall, "
                         f"{f['published']} messages published, {f['recorded']} in the bag")
            lines.append("  " + row("graph process", f))
        if args.part in ("all", "multiprocess"):
            print(f"multi-process graph + recorder, {args.wall_duration:g} s wall", flush=True)
            figs, p = run_multiprocess(args, work)
            problems += p
            bag = figs.pop("bag")
            lines.append(f"multi-process: {args.wall_duration:g} s wall, {bag['published']} messages published on "
                         f"recorded topics, {bag['before_matched']} of them before the publisher had matched its "
                         f"last subscription ({bag['before_per_topic'] or 'none'}), {bag['recorded']} of them in the "
                         f"bag "
                         f"(published - recorded per topic: {bag['missing'] or 'none'}), "
                         f"+ {bag['derived']} /tf written by the recorder")
            for name, f in figs.items():
                problems += check_bounds(name, f)
                lines.append("  " + row(name, f))
    print("\n".join(lines))
    if problems:
        print("SOAK FAILED:\n  " + "\n  ".join(problems))
        return 1
    print(f"soak passed: RSS growth under {GROWTH_LIMIT_MB} MB, no descriptor growth, no message lost, no warning")
    return 0


if __name__ == "__main__":
    sys.exit(main())
