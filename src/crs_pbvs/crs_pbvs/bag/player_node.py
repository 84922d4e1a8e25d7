"""bag_player node: ``bag_player_node --ros-args -p bag:=bags/run1 -p rate:=2.0 -p clock:=true`` (adapter).

Parameters (read once, at start): ``bag`` (folder or .mcap), ``rate`` (factor, > 0), ``start_offset``
(s of bag time), ``topics`` (empty: all), ``remap`` (``/from:=/to`` strings), ``loop``, ``clock``
(publish ``/clock``), ``clock_rate`` (Hz), ``wait_for_subscribers`` (readers each publisher waits for).
Exit code 0 when the bag has been played (or on SIGINT/SIGTERM: the player stops between two messages,
then the publishers, the node and the context go, in that order; ``run_node``), 2 when it cannot be
played: the reason (a bad or missing bag, a bad option) is logged as one line, without a traceback.
"""

from __future__ import annotations

import sys
from typing import Any

from crs_common.ros.node import GraphNode, ParamSpec, ShutdownRequest, run_node
from crs_common.validation import CrsValueError
from crs_pbvs.bag.errors import BagError
from crs_pbvs.bag.playback import PlaybackOptions, parse_remap
from crs_pbvs.bag.player import BagPlayer

PARAMETERS = (
    ParamSpec("bag", "", "bag folder or .mcap file to play", read_only=True),
    ParamSpec("rate", 1.0, "playback rate factor (2.0: twice as fast)", 1e-3, 1e6, read_only=True),
    ParamSpec("start_offset", 0.0, "start this many seconds into the bag, s", 0.0, 1e9, read_only=True),
    ParamSpec("topics", [""], "topics to play (empty: every topic of the bag)", read_only=True),
    ParamSpec("remap", [""], "'/from:=/to' topic remappings", read_only=True),
    ParamSpec("loop", False, "play the bag again and again until stopped", read_only=True),
    ParamSpec("clock", False, "publish /clock with the bag time (for nodes on use_sim_time)", read_only=True),
    ParamSpec("clock_rate", 100.0, "rate of /clock messages between bag messages, Hz", 0.1, 1e4, read_only=True),
    ParamSpec("wait_for_subscribers", 0, "before playing, wait for this many readers per topic", 0, 1000, True),
)


class BagPlayerNode(GraphNode):
    """Holds the player parameters; ``player`` publishes on this node."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("bag_player", PARAMETERS, **kwargs)
        v = self.parameter_values()
        if not v["bag"]:
            raise BagError("bag: expected the path of a bag folder or .mcap file, got ''")
        topics = [t for t in v["topics"] if t]
        self.options = PlaybackOptions(
            rate=float(v["rate"]),
            start_offset_s=float(v["start_offset"]),
            topics=tuple(topics) if topics else None,
            remap=parse_remap([r for r in v["remap"] if r]),
            loop=bool(v["loop"]),
            publish_clock=bool(v["clock"]),
            clock_rate_hz=float(v["clock_rate"]),
            wait_for_subscribers=int(v["wait_for_subscribers"]),
        )
        self.player = BagPlayer(v["bag"], self.options, node=self)

    def destroy_node(self) -> None:
        """Destroy the player's publishers and close the bag, then the node."""
        try:
            self.player.close()
        finally:
            super().destroy_node()


def _play(node: BagPlayerNode, request: ShutdownRequest) -> int:
    """Play the bag; SIGINT/SIGTERM stop it between two messages."""
    logger = node.get_logger()
    request.on_request(node.player.stop)
    try:
        report = node.player.play()
    except CrsValueError as exc:
        logger.error(f"cannot play: {exc}")
        return 2
    finally:
        request.remove(node.player.stop)
    logger.info(
        f"{'stopped after' if report.stopped else 'played'} {report.message_count} messages of {report.bag} "
        f"in {report.wall_time_s:.3f} s"
        + (f"; skipped types not installed: {sorted(report.skipped_types)}" if report.skipped_types else "")
    )
    return 0


def main(args: list[str] | None = None) -> int:
    """Play the bag once (or until SIGINT/SIGTERM with ``loop``); see the module docstring for exit codes."""
    return run_node(BagPlayerNode, args, run=_play, logger_name="bag_player")


if __name__ == "__main__":
    sys.exit(main())
