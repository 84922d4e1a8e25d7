#!/usr/bin/env python3
"""Executor choice by measurement: EventsExecutor against SingleThreadedExecutor on the in-process graph.

Runs the default scenario for ``--duration`` s of simulated time with each executor, ``--repeat`` times,
interleaved (so that both see the same machine load), and prints the median wall time, the real-time
factor, and the speed-up of EventsExecutor over the SingleThreadedExecutor baseline measured in the same
run. It also checks that both executors published the same number of messages on every topic (the test
``test/test_graph.py::test_same_seed_gives_bit_identical_messages`` checks the messages are bit-identical).

    AMENT_PREFIX_PATH=$PWD/.venv ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python scripts/bench_executor.py
"""

from __future__ import annotations

import argparse
import statistics
import sys

from crs_pbvs.experiment.graph import EXECUTORS, InProcessGraph
from crs_pbvs.experiment.scenario import load_scenario


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    parser.add_argument("--repeat", type=int, default=3, help="runs per executor")
    parser.add_argument("--scenario", default=None, help="scenario YAML (default: the default scenario)")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    walls: dict[str, list[float]] = {kind: [] for kind in EXECUTORS}
    counts: dict[str, dict[str, int]] = {}
    for _ in range(args.repeat):
        for kind in EXECUTORS:
            with InProcessGraph(scenario, executor=kind) as graph:
                result = graph.run(duration=args.duration)
            walls[kind].append(result.wall_time)
            counts[kind] = result.message_counts
    if counts["events"] != counts["single_threaded"]:
        print(f"MISMATCH: message counts differ between executors: {counts}", file=sys.stderr)
        return 1
    median = {kind: statistics.median(w) for kind, w in walls.items()}
    print(f"in-process graph, {args.duration:g} s simulated, median of {args.repeat} runs")
    for kind in EXECUTORS:
        print(f"  {kind:16s} wall {median[kind]:7.3f} s   real-time factor {args.duration / median[kind]:6.2f}")
    speedup = median["single_threaded"] / median["events"]
    print(f"  EventsExecutor speed-up over SingleThreadedExecutor (baseline): {speedup:.2f}x")
    print(f"  messages per run: {sum(counts['events'].values())} (same on both executors)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
