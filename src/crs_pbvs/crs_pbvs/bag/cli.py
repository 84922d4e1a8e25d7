"""Command line of the bag tools: ``python -m crs_pbvs.bag.cli info|repair|play|reestimate ...``.

``crs-pbvs info|repair|replay|reestimate ...`` dispatches here (``main(argv, prog="crs-pbvs")``). Every
``BagError`` (a truncated, corrupt or non-bag file, a bad option) is printed as one line
``<prog>: error: <file>: <what is wrong>`` on stderr with exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from crs_pbvs.bag.errors import BagError


def _parser(prog: str) -> argparse.ArgumentParser:
    from crs_pbvs.experiment.reestimate import DEFAULT_NAMESPACE

    parser = argparse.ArgumentParser(prog=prog, description="Inspect, repair, replay and re-estimate bags.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="what `ros2 bag info` prints")
    p.add_argument("bag", help="bag folder or .mcap file")
    p = sub.add_parser("repair", help="recover every complete chunk after a crash; rebuild metadata.yaml")
    p.add_argument("bag", help="bag folder (or .mcap file)")
    p = sub.add_parser("play", aliases=["replay"], help="publish the bag's messages with their timing")
    p.add_argument("bag")
    p.add_argument("--rate", type=float, default=1.0, help="rate factor; inf: as fast as possible")
    p.add_argument("--start-offset", type=float, default=0.0, help="start this many s into the bag")
    p.add_argument("--topics", nargs="+", default=None, help="only these topics")
    p.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO", help="topic remappings")
    p.add_argument("--loop", action="store_true", help="play again and again until Ctrl-C")
    p.add_argument("--clock", type=float, nargs="?", const=100.0, default=None, metavar="HZ", help="publish /clock")
    p.add_argument("--wait-for-subscribers", type=int, default=0, metavar="N", help="wait for N readers per topic")
    p = sub.add_parser("reestimate", help="run estimators over the recorded features, write a new bag")
    p.add_argument("bag_in")
    p.add_argument("bag_out")
    p.add_argument("--estimators", nargs="+", default=["posit", "ekf"], help="estimator names")
    p.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="topic namespace of the estimates ('' replaces)")
    p.add_argument("--compression", choices=["none", "zstd"], default="none")
    return parser


def _play(args: argparse.Namespace) -> int:
    """Play a bag; Ctrl-C / SIGTERM stop it between two messages (the shutdown path of ``run_node``)."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from crs_common.ros.node import install_shutdown_handlers
    from crs_pbvs.bag.playback import PlaybackOptions, parse_remap
    from crs_pbvs.bag.player import BagPlayer

    options = PlaybackOptions(
        rate=math.inf if args.rate == math.inf else args.rate,
        start_offset_s=args.start_offset,
        topics=None if args.topics is None else tuple(args.topics),
        remap=parse_remap(args.remap),
        loop=args.loop,
        publish_clock=args.clock is not None,
        clock_rate_hz=args.clock or 100.0,
        wait_for_subscribers=args.wait_for_subscribers,
    )
    request = install_shutdown_handlers()
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    try:
        with BagPlayer(args.bag, options) as player:  # closed (publishers, node, bag) before the context
            request.on_request(player.stop)
            try:
                report = player.play()
            finally:
                request.remove(player.stop)
    finally:
        rclpy.try_shutdown()
    print(f"{'stopped after' if report.stopped else 'played'} {report.message_count} messages "
          f"in {report.wall_time_s:.3f} s")
    for type_name, topics in sorted(report.skipped_types.items()):
        print(f"skipped (type {type_name} not installed): {', '.join(topics)}")
    return 0


def main(argv: Sequence[str] | None = None, prog: str = "python -m crs_pbvs.bag.cli") -> int:
    """Run one bag command; returns the exit code (0 success, 2 a bag error)."""
    args = _parser(prog).parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        if args.command == "info":
            from crs_pbvs.bag.info import bag_info, format_bag_info

            print(format_bag_info(bag_info(args.bag)), end="")
        elif args.command == "repair":
            from crs_pbvs.bag.repair import repair_bag

            report = repair_bag(args.bag)
            print(report.summary())
            print(f"metadata: {report.metadata_path or 'not written (bare .mcap)'}; {report.message_count} messages")
        elif args.command in ("play", "replay"):
            return _play(args)
        elif args.command == "reestimate":
            from crs_pbvs.experiment.reestimate import reestimate_bag

            summary = reestimate_bag(
                args.bag_in, args.bag_out, args.estimators, args.namespace, compression=args.compression
            )
            print(f"{summary.frames} frames of {summary.bag_in} -> {summary.bag_out}")
            print(summary.table())
    except BagError as exc:
        print(f"{prog.split()[0]}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
