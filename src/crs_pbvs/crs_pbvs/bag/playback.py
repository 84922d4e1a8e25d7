"""Replay timing and topic selection, without rclpy: when each recorded message is due, and where it goes.

A message logged at ``t`` (ns) is due at wall-clock time ``w0 + (t - t_start) / rate`` (s), where
``t_start = bag start + start_offset`` and ``w0`` is the wall-clock time playback (or the current loop)
began; ``rate = inf`` plays as fast as possible. Messages logged before ``t_start`` are skipped.
``/clock`` (when published) carries the bag time ``t_start + (w - w0) * rate`` at ``clock_rate`` Hz and
the log time of each message just before it, so nodes on ``use_sim_time`` follow the bag.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from crs_pbvs.bag.errors import PlaybackError


@dataclass(frozen=True)
class PlaybackOptions:
    """How to replay: rate factor, start offset (s of bag time), topic filter, remapping, loop, /clock."""

    rate: float = 1.0
    start_offset_s: float = 0.0
    topics: tuple[str, ...] | None = None
    remap: Mapping[str, str] = field(default_factory=dict)
    loop: bool = False
    publish_clock: bool = False
    clock_rate_hz: float = 100.0
    wait_for_subscribers: int = 0
    wait_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        if not isinstance(self.rate, int | float) or isinstance(self.rate, bool) or not self.rate > 0:
            raise PlaybackError(f"rate: expected a factor > 0 (inf: as fast as possible), got {self.rate!r}")
        if not math.isfinite(self.start_offset_s) or self.start_offset_s < 0:
            raise PlaybackError(f"start_offset: expected a finite number of seconds >= 0, got {self.start_offset_s!r}")
        if not math.isfinite(self.clock_rate_hz) or self.clock_rate_hz <= 0:
            raise PlaybackError(f"clock_rate: expected a finite rate > 0 Hz, got {self.clock_rate_hz!r}")
        if self.wait_for_subscribers < 0 or not self.wait_timeout_s > 0:
            raise PlaybackError(
                f"wait_for_subscribers: expected a count >= 0 and a timeout > 0 s, got "
                f"{self.wait_for_subscribers!r}, {self.wait_timeout_s!r}"
            )
        for src, dst in self.remap.items():
            if not (isinstance(src, str) and isinstance(dst, str) and src.startswith("/") and dst.startswith("/")):
                raise PlaybackError(f"remap: expected absolute topic names '/from' -> '/to', got {src!r} -> {dst!r}")
        if self.topics is not None:
            object.__setattr__(self, "topics", tuple(self.topics))

    def start_ns(self, bag_start_ns: int) -> int:
        """Bag time (ns) at which playback starts."""
        return bag_start_ns + round(self.start_offset_s * 1e9)

    def due_s(self, log_ns: int, start_ns: int, wall0_s: float) -> float:
        """Wall-clock time (s, same clock as ``wall0_s``) at which the message logged at ``log_ns`` is due."""
        if math.isinf(self.rate):
            return wall0_s
        return wall0_s + (log_ns - start_ns) * 1e-9 / self.rate

    def bag_time_ns(self, wall_s: float, start_ns: int, wall0_s: float) -> int:
        """Bag time (ns) corresponding to wall-clock time ``wall_s``."""
        return start_ns + round((wall_s - wall0_s) * self.rate * 1e9)

    def target(self, topic: str) -> str:
        """The topic a recorded topic is published on."""
        return self.remap.get(topic, topic)


def parse_remap(items: Sequence[str]) -> dict[str, str]:
    """``["/from:=/to", ...]`` (or ``=``) -> ``{"/from": "/to"}``."""
    out = {}
    for item in items:
        sep = ":=" if ":=" in item else "="
        if sep not in item:
            raise PlaybackError(f"remap: expected '/from:=/to', got {item!r}")
        src, dst = (s.strip() for s in item.split(sep, 1))
        out[src] = dst
    return out


def choose_topics(
    bag_topics: Mapping[str, str], options: PlaybackOptions, installed: Mapping[str, bool], source: str
) -> tuple[dict[str, str], dict[str, list[str]]]:
    """Topics to play (name -> type) and the skipped types (type -> topics) that are not installed.

    A requested topic that the bag does not hold is an error naming the bag and its topics.
    """
    wanted = set(bag_topics) if options.topics is None else set(options.topics)
    if unknown := wanted - set(bag_topics):
        raise PlaybackError(f"{source}: topics not in the bag: {sorted(unknown)}; it has {sorted(bag_topics)}")
    play: dict[str, str] = {}
    skipped: dict[str, list[str]] = {}
    for name in sorted(wanted):
        type_name = bag_topics[name]
        if installed.get(type_name, False):
            play[name] = type_name
        else:
            skipped.setdefault(type_name, []).append(name)
    targets = [options.target(t) for t in play]
    if len(set(targets)) != len(targets):
        raise PlaybackError(f"remap: two topics would be published on one name: {sorted(targets)}")
    return play, skipped
