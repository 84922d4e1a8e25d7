#!/usr/bin/env python3
"""Live-view overhead with nobody connected: the in-process graph's speed with and without a Foxglove bridge.

Runs the default scenario for ``--duration`` s of simulated time, ``--repeat`` times, interleaved so that
every mode sees the same machine load, in three modes:

- ``baseline``: the graph alone;
- ``tap``: what ``crs-pbvs run --live`` does in-process: a ``FoxgloveBridge`` (SDK server + relay) fed by
  the graph monitor's raw callbacks through ``BridgeTap``;
- ``node``: ``foxglove_bridge_node`` as another process subscribed over DDS to every topic (what
  ``--realtime --live`` runs): the graph's publishers deliver every message to one more reader.

It prints the median wall time and process CPU time of each mode and the overhead
``(median_mode - median_baseline) / median_baseline`` (target: below 10 %); exit code 1 if ``--check``'s
mode is over the limit in ``--metric`` (CPU time by default: on a shared machine wall time swings by tens of
per cent between identical runs). Nobody connects, so no message is logged to the SDK (``has_sinks`` is false).

    AMENT_PREFIX_PATH=$PWD/.venv ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python scripts/bench_bridge.py
"""

from __future__ import annotations

import argparse
import re
import signal
import statistics
import subprocess
import sys
import time

from crs_pbvs.bag.recording import GRAPH_TOPIC_TYPES
from crs_pbvs.experiment.graph import InProcessGraph
from crs_pbvs.experiment.multiprocess import child_environment, executable
from crs_pbvs.experiment.scenario import load_scenario
from crs_pbvs.live.bridge import BridgeTap, FoxgloveBridge

MODES = ("baseline", "tap", "node")


def start_bridge_node() -> subprocess.Popen[bytes]:
    proc = subprocess.Popen([executable("foxglove_bridge_node"), "--ros-args", "-p", "port:=0"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=child_environment())
    assert proc.stdout is not None
    deadline = time.monotonic() + 60
    for raw in proc.stdout:
        if re.search(rb"foxglove bridge: ws://", raw):
            return proc
        if time.monotonic() > deadline:
            break
    proc.kill()
    raise SystemExit("foxglove_bridge_node printed no URL within 60 s")


def run_once(mode: str, duration: float) -> tuple[float, float, int]:
    """(wall s, CPU s of this process, messages) of one run of ``duration`` s simulated time."""
    scenario = load_scenario(None)
    bridge = None
    with InProcessGraph(scenario) as graph:
        if mode == "tap":
            bridge = FoxgloveBridge(port=0)
            topics = {t: GRAPH_TOPIC_TYPES[t] for t in graph.topics}
            graph.add_tap(BridgeTap(bridge, topics, scenario.T_tool0_camera, scenario.T_base_object,
                                    lambda: graph.now_ns))
        wall0, cpu0 = time.perf_counter(), time.process_time()
        result = graph.run(duration)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    if bridge is not None:
        bridge.close()
    return wall, cpu, sum(result.message_counts.values())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=3.0, help="simulated seconds per run")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--check", choices=MODES[1:], default="tap", help="the mode held to --limit")
    parser.add_argument("--limit", type=float, default=0.10, help="largest overhead allowed (0.10 = 10 %%)")
    parser.add_argument("--metric", choices=("cpu", "wall"), default="cpu",
                        help="the ratio held to --limit: this process's CPU time (default; robust to other load on "
                             "a shared machine) or wall time")
    args = parser.parse_args()
    walls: dict[str, list[float]] = {m: [] for m in MODES}
    cpus: dict[str, list[float]] = {m: [] for m in MODES}
    node = None
    try:
        for _ in range(args.repeat):
            for mode in MODES:
                if mode == "node":
                    node = start_bridge_node()
                wall, cpu, count = run_once(mode, args.duration)
                if node is not None:
                    node.send_signal(signal.SIGINT)
                    node.wait(30)
                    node = None
                walls[mode].append(wall)
                cpus[mode].append(cpu)
                print(f"{mode:>8}: {wall:6.2f} s wall, {cpu:6.2f} s CPU, {count} messages", flush=True)
    finally:
        if node is not None:
            node.kill()
            node.wait()
    base_wall, base_cpu = statistics.median(walls["baseline"]), statistics.median(cpus["baseline"])
    print(f"\n{'mode':>8} {'wall p50':>9} {'overhead':>9} {'CPU p50':>9} {'overhead':>9}")
    overheads = {}
    for mode in MODES:
        w, c = statistics.median(walls[mode]), statistics.median(cpus[mode])
        overheads[mode] = (w - base_wall) / base_wall if args.metric == "wall" else (c - base_cpu) / base_cpu
        print(f"{mode:>8} {w:8.2f}s {100 * overheads[mode]:8.1f}% {c:8.2f}s {100 * (c - base_cpu) / base_cpu:8.1f}%")
    ok = overheads[args.check] <= args.limit
    print(f"\n{args.check}: {100 * overheads[args.check]:.1f} % {args.metric} overhead vs the same-run baseline "
          f"({'within' if ok else 'OVER'} the {100 * args.limit:.0f} % limit)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
