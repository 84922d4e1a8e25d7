"""When a node publishes its ``/diagnostics`` status: every ``period_s`` seconds, and at once on a change.

Every node of the graph reports a status that has a *key* (the robot's command state, the number of
visible points, the controller's status). :class:`DiagnosticsSchedule` decides, per message stamp, whether
the status is due: on the first call, when ``period_s`` seconds of stamp time have passed since the last
published status, or when the key differs from the last published key. Plain Python (no rclpy), so the
nodes and their tests share one rule.
"""

from __future__ import annotations

from typing import Generic, TypeVar

from crs_common.validation import CrsValueError

KeyT = TypeVar("KeyT")


class DiagnosticsSchedule(Generic[KeyT]):
    """Publish-when-due-or-changed: :meth:`due` says whether to publish the status for ``(stamp_ns, key)``."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.last_stamp_ns: int | None = None
        self.last_key: KeyT | None = None

    @property
    def period_s(self) -> float:
        """Period of the status, s (stamp time: simulated time under ``use_sim_time``)."""
        return self._period_s

    @period_s.setter
    def period_s(self, value: float) -> None:
        if not value > 0.0:
            raise CrsValueError(f"diagnostics period: expected a period > 0 s, got {value!r}")
        self._period_s = float(value)

    def due(self, stamp_ns: int, key: KeyT) -> bool:
        """True (and remember ``stamp_ns`` and ``key`` as published) when the status is due or ``key`` changed."""
        changed = self.last_stamp_ns is not None and key != self.last_key
        due = self.last_stamp_ns is None or (stamp_ns - self.last_stamp_ns) * 1e-9 >= self._period_s
        if not (due or changed):
            return False
        self.last_stamp_ns = stamp_ns
        self.last_key = key
        return True
