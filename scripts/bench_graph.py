#!/usr/bin/env python3
"""The in-process graph against its floor (issue 12): one run, interleaved rounds, wall-time ratios.

    .venv/bin/python scripts/bench_graph.py [--duration 20] [--rounds 5] [--out out/graph_benchmark.md]

Five cases on the default scenario (``--duration`` s of simulated time), run in turn in each round so that
every case sees the same machine load (the two graphs in the other order every second round); the best round of
each counts (each round's own ratios are printed and tabled too):

- ``loop``: the ROS-free ``run_closed_loop`` (the algorithms alone);
- ``graph``: ``InProcessGraph(scenario).run()`` (the four nodes + the monitor on simulated time);
- ``graph+bag``: the same with ``bag_dir`` (the bag recorder fed by the monitor);
- ``floor``: bare rclpy on one ``Context`` with an ``EventsExecutor``: one node publishes, on every data topic
  of the graph, messages of the same type and size (the graph's last message of that topic) as many times as
  one graph run published them, to as many subscriptions per topic as the graph has, with no-op callbacks;
  published tick by tick (one message per topic that still has some to send, then spun until every
  subscription got it), as the graph delivers them, with one ``spin_once`` per delivery;
- ``floor-batched``: the same traffic, each tick's deliveries spun in one ``spin_until_future_complete`` that the
  callback completing them ends, as the graph spins its message chains (fewer returns to Python per delivery):
  reported beside the ratio, not a target.

Targets: graph <= 1.3 x (floor + loop); graph+bag <= 1.1 x graph. Graph construction (DDS discovery and
matching) is timed separately and not in the ratio. Prints a Markdown table and writes it to ``--out``;
``--check`` exits 1 when a ratio is over its target. Nothing here is a test.

    AMENT_PREFIX_PATH=$PWD/.venv ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python scripts/bench_graph.py
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile
from rclpy.task import Future

from crs_common.ros.interfaces import GRAPH_TOPICS, TOPICS
from crs_common.ros.node import qos_profile
from crs_pbvs.experiment.closed_loop import run_closed_loop
from crs_pbvs.experiment.graph import InProcessGraph
from crs_pbvs.experiment.scenario import Scenario, load_scenario

CASES = ("loop", "graph", "graph+bag", "floor", "floor-batched")


def run_graph(scenario: Scenario, bag_root: Path | None, index: int) -> tuple[float, float, dict[str, Any]]:
    """(build wall s, run wall s, traffic) of one in-process graph run; traffic = what the floor replays."""
    t0 = time.perf_counter()
    bag_dir = None if bag_root is None else bag_root / f"run_{index}"
    with InProcessGraph(scenario, bag_dir=bag_dir) as graph:
        t1 = time.perf_counter()
        result = graph.run()
        t2 = time.perf_counter()
        subs: Counter[str] = Counter()
        for node in graph.nodes.values():
            for sub in node.subscriptions:
                if sub.topic_name in GRAPH_TOPICS:
                    subs[sub.topic_name] += 1
        traffic = {
            "counts": dict(result.message_counts),
            "subscriptions": dict(subs),
            "messages": dict(graph.monitor.latest),
        }
    return t1 - t0, t2 - t1, traffic


def run_floor(traffic: dict[str, Any], timeout: float = 120.0, *, batched: bool = False) -> tuple[float, int]:
    """(wall s of the publishing and delivery, deliveries) of the bare-rclpy floor for one graph run's traffic.

    ``batched``: each tick's deliveries in one ``spin_until_future_complete``, ended by the no-op callback that
    completes them (as the graph spins its message chains), instead of one ``spin_once`` per delivery."""
    counts: dict[str, int] = {t: n for t, n in traffic["counts"].items() if n > 0 and t in traffic["messages"]}
    subs: dict[str, int] = traffic["subscriptions"]
    context = Context()
    rclpy.init(args=[], context=context)
    try:
        node = rclpy.create_node("graph_floor", context=context)
        executor = EventsExecutor(context=context)
        executor.add_node(node)
        received: Counter[str] = Counter()
        owed = [0]  # deliveries of this tick not yet received
        done: list[Future] = [Future()]
        publishers = {}
        for topic in counts:
            entry = TOPICS.get(topic)
            qos = qos_profile(entry) if entry is not None else QoSProfile(depth=10)
            msg_type = type(traffic["messages"][topic])
            publishers[topic] = node.create_publisher(msg_type, topic, qos)
            for _ in range(subs.get(topic, 1)):

                def on_message(_msg: Any, topic: str = topic) -> None:
                    received[topic] += 1
                    owed[0] -= 1
                    if owed[0] == 0:
                        done[0].set_result(None)

                node.create_subscription(msg_type, topic, on_message, qos)
        deadline = time.monotonic() + timeout
        while any(pub.get_subscription_count() < subs.get(t, 1) for t, pub in publishers.items()):
            executor.spin_once(timeout_sec=0.01)
            if time.monotonic() > deadline:
                raise RuntimeError("floor: publishers not matched")
        expected: Counter[str] = Counter()
        t0 = time.perf_counter()
        for k in range(max(counts.values())):
            done[0] = Future()
            for topic, n in counts.items():
                if k < n:
                    owed[0] += subs.get(topic, 1)
                    publishers[topic].publish(traffic["messages"][topic])
                    expected[topic] += subs.get(topic, 1)
            while any(received[t] < expected[t] for t in expected):
                if batched:
                    executor.spin_until_future_complete(done[0], timeout_sec=0.01)
                else:
                    executor.spin_once(timeout_sec=0.01)
                if time.monotonic() > deadline:
                    raise RuntimeError(f"floor: deliveries missing: {dict(expected - received)}")
        wall = time.perf_counter() - t0
        executor.shutdown()
        node.destroy_node()
        return wall, sum(expected.values())
    finally:
        rclpy.try_shutdown(context=context)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=20.0, help="simulated s per run")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--check", action="store_true", help="exit 1 when a ratio is over its target")
    ap.add_argument("--out", type=Path, default=Path("out/graph_benchmark.md"))
    args = ap.parse_args(argv)
    scenario = load_scenario().replace(duration=args.duration)
    best = dict.fromkeys(CASES, math.inf)
    build = dict.fromkeys(("graph", "graph+bag"), math.inf)
    deliveries = 0
    counts: dict[str, int] = {}
    worst = dict.fromkeys(CASES, 0.0)
    rounds: list[dict[str, float]] = []
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as tmp:
        for r in range(args.rounds):
            wall: dict[str, float] = {}
            cpu: dict[str, float] = {}
            c0, t0 = time.process_time(), time.perf_counter()
            run_closed_loop(scenario)
            wall["loop"], cpu["loop"] = time.perf_counter() - t0, time.process_time() - c0
            # the two graphs in turn, in the other order every second round (a run after another graph run tends to
            # be slower or faster than the first: the order is not to favour either)
            for case in ("graph", "graph+bag") if r % 2 == 0 else ("graph+bag", "graph"):
                c0 = time.process_time()
                b, wall[case], graph_traffic = run_graph(scenario, Path(tmp) if case == "graph+bag" else None, r)
                cpu[case] = time.process_time() - c0
                build[case] = min(build[case], b)
                if case == "graph":
                    traffic = graph_traffic
            c0 = time.process_time()
            wall["floor"], deliveries = run_floor(traffic)
            cpu["floor"] = time.process_time() - c0
            c0 = time.process_time()
            wall["floor-batched"], _ = run_floor(traffic, batched=True)
            cpu["floor-batched"] = time.process_time() - c0
            counts = traffic["counts"]
            for c in CASES:
                best[c], worst[c] = min(best[c], wall[c]), max(worst[c], wall[c])
            # this round's wall times (and the process CPU time, construction included for the graphs: a wall
            # time well above it on a quiet machine is time spent waiting)
            print(f"round {r + 1}/{args.rounds} (load {os.getloadavg()[0]:.1f}): "
                  + ", ".join(f"{c} {wall[c]:.3f} s (cpu {cpu[c]:.3f})" for c in CASES)
                  + "; this round's ratios: "
                  f"graph / (floor + loop) {wall['graph'] / (wall['floor'] + wall['loop']):.2f}, "
                  f"graph / (floor-batched + loop) {wall['graph'] / (wall['floor-batched'] + wall['loop']):.2f}, "
                  f"graph+bag / graph {wall['graph+bag'] / wall['graph']:.2f}", file=sys.stderr)
            rounds.append(dict(wall))
    floor_loop = best["floor"] + best["loop"]
    ratio_graph = best["graph"] / floor_loop
    ratio_batched = best["graph"] / (best["floor-batched"] + best["loop"])
    ratio_bag = best["graph+bag"] / best["graph"]
    per_round = {
        "graph / (floor + loop)": [w["graph"] / (w["floor"] + w["loop"]) for w in rounds],
        "graph / (floor-batched + loop)": [w["graph"] / (w["floor-batched"] + w["loop"]) for w in rounds],
        "graph+bag / graph": [w["graph+bag"] / w["graph"] for w in rounds],
    }
    lines = [
        f"## In-process graph vs its floor ({args.duration:g} s simulated, best of {args.rounds} interleaved rounds)",
        "",
        f"Per run: {sum(counts.values())} messages published on {len(counts)} topics, {deliveries} deliveries.",
        "",
        "| case | wall s (best) | wall s (worst) | real-time factor (best) |",
        "|---|---|---|---|",
    ]
    for case in CASES:
        lines.append(f"| {case} | {best[case]:.3f} | {worst[case]:.3f} | {args.duration / best[case]:.1f} |")
    lines += [
        f"| graph construction (discovery, not in the ratios) | {build['graph']:.3f} | | |",
        "",
        "| ratio | measured | target |",
        "|---|---|---|",
        f"| graph / (floor + loop) | {ratio_graph:.2f} | <= 1.3 {'ok' if ratio_graph <= 1.3 else 'OVER'} |",
        f"| graph+bag / graph | {ratio_bag:.2f} | <= 1.1 {'ok' if ratio_bag <= 1.1 else 'OVER'} |",
        f"| graph / (floor-batched + loop), the floor spun as the graph spins (not a target) | {ratio_batched:.2f} | |",
        "",
        "Each round's own ratios (its cases ran one after another, so each round is a same-load comparison):",
        "",
        "| ratio | " + " | ".join(f"round {i + 1}" for i in range(len(rounds))) + " |",
        "|---|" + "---|" * len(rounds),
        *(f"| {name} | " + " | ".join(f"{v:.2f}" for v in values) + " |" for name, values in per_round.items()),
        "",
    ]
    text = "\n".join(lines)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    over = ratio_graph > 1.3 or ratio_bag > 1.1
    return 1 if over and args.check else 0


if __name__ == "__main__":
    raise SystemExit(main())
