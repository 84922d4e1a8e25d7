#!/usr/bin/env python3
"""Recording overhead: the in-process graph's speed with and without the bag recorder, in one run.

Runs the default scenario for ``--duration`` s of simulated time, ``--repeat`` times, interleaved so that
every mode sees the same machine load, in three modes:

- ``baseline``: no recorder;
- ``recorder``: ``BagRecorderNode`` with one raw subscription per topic, as a recorder in another process
  would record (each recorded message is one more DDS delivery and one more executor event, which the
  graph's tick bookkeeping pays for as well);
- ``tap``: what ``InProcessGraph(bag_dir=...)`` does: ``BagRecorderNode(subscribe=False, hold_taps=True)`` fed by
  the graph monitor's existing raw callbacks (``monitor.set_recorder``), each tick's messages written in one batch
  when the tick is settled: same bytes, same log times, no extra reader or event.

It prints the median wall time of each, the real-time factors and the overhead
``(wall_mode - wall_baseline) / wall_baseline`` (target: below 10 %), the same ratio of the process's CPU
time (less sensitive to other load on the machine), and checks that each bag holds exactly the messages
the graph published. Exit code 1 if the ``--check`` mode is over the limit.

    AMENT_PREFIX_PATH=$PWD/.venv ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python scripts/bench_recorder.py
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from rclpy.parameter import Parameter

from crs_common.ros.interfaces import GRAPH_TOPICS
from crs_pbvs.bag.metadata import load_metadata
from crs_pbvs.bag.recorder_node import BagRecorderNode
from crs_pbvs.experiment.graph import InProcessGraph
from crs_pbvs.experiment.scenario import load_scenario

MODES = ("baseline", "recorder", "tap")


def graph_class(mode: str, compression: str, fsync: bool) -> type[InProcessGraph]:
    """The in-process graph with the recorder of ``mode`` (chunk compression and fsync set)."""

    class Graph(InProcessGraph):
        def _make_recorder(self, bag_dir: Path, sim_time: Parameter) -> Any:
            overrides = [
                sim_time,
                Parameter("output", value=str(bag_dir)),
                Parameter("topics", value=list(GRAPH_TOPICS)),
                Parameter("custom_data", value=[f"scenario={self.scenario.to_yaml()}"]),
                Parameter("compression", value=compression),
                Parameter("fsync", value=fsync),
            ]
            tap = mode == "tap"
            recorder = BagRecorderNode(context=self.context, parameter_overrides=overrides, subscribe=not tap,
                                       hold_taps=tap)
            if tap:  # what InProcessGraph itself does: the monitor hands every message over, written once a tick
                self.monitor.set_recorder(recorder)
            return recorder

    return Graph


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds per run")
    parser.add_argument("--repeat", type=int, default=5, help="runs of every mode")
    parser.add_argument("--compression", choices=["none", "zstd"], default="none")
    parser.add_argument("--scenario", default=None, help="scenario YAML (default: the default scenario)")
    parser.add_argument("--limit", type=float, default=0.10, help="largest acceptable overhead (fraction)")
    parser.add_argument("--no-fsync", action="store_true", help="do not fsync each chunk (default: fsync)")
    parser.add_argument("--check", choices=["recorder", "tap"], default="tap", help="mode held to the limit")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    walls: dict[str, list[float]] = {mode: [] for mode in MODES}
    cpus: dict[str, list[float]] = {mode: [] for mode in MODES}
    closes: dict[str, list[float]] = {mode: [] for mode in MODES}
    messages = 0
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.repeat):
            for mode in MODES:
                bag = None if mode == "baseline" else Path(tmp) / f"{mode}{i}"
                graph = graph_class(mode, args.compression, not args.no_fsync)(scenario, bag_dir=bag)
                try:
                    cpu0 = time.process_time()
                    result = graph.run(duration=args.duration)
                    cpus[mode].append(time.process_time() - cpu0)
                finally:
                    t0 = time.perf_counter()
                    graph.close()
                    closes[mode].append(time.perf_counter() - t0)
                walls[mode].append(result.wall_time)
                if bag is not None:
                    md = load_metadata(bag)
                    recorded = {t.name: t.message_count for t in md.topics}
                    if recorded != result.message_counts:
                        print(
                            f"MISMATCH ({mode}): bag {recorded} != published {result.message_counts}", file=sys.stderr
                        )
                        return 2
                    messages = md.message_count
    median = {mode: statistics.median(w) for mode, w in walls.items()}
    cpu = {mode: statistics.median(c) for mode, c in cpus.items()}
    base = median["baseline"]
    print(
        f"in-process graph, {args.duration:g} s simulated, median of {args.repeat} interleaved runs, "
        f"chunk compression {args.compression}, fsync {'off' if args.no_fsync else 'on'}; "
        f"{messages} messages recorded per run"
    )
    overheads = {}
    for mode in MODES:
        overheads[mode] = (median[mode] - base) / base
        cpu_overhead = (cpu[mode] - cpu["baseline"]) / cpu["baseline"]
        extra = "" if mode == "baseline" else (
            f"   overhead {overheads[mode] * 100:5.1f} % ({(median[mode] - base) / messages * 1e6:5.1f} us/message)"
            f"   CPU time overhead {cpu_overhead * 100:5.1f} %   close {statistics.median(closes[mode]) * 1e3:.0f} ms"
        )  # fmt: skip
        print(f"  {mode:9s} wall {median[mode]:7.3f} s   real-time factor {args.duration / median[mode]:6.2f}{extra}")
    ok = overheads[args.check] < args.limit
    verdict = "PASS" if ok else "FAIL"
    print(f"  {args.check} overhead {overheads[args.check] * 100:.1f} % (limit {args.limit * 100:.0f} %): {verdict}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
