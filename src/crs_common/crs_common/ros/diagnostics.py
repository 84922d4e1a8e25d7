"""When a node publishes its ``/diagnostics`` status: every ``period_s`` seconds, and at once on a change.

Every node of the graph reports a status that has a *key* (the robot's command state, the number of
visible points, the controller's status). :class:`DiagnosticsSchedule` decides, per message stamp, whether
the status is due: on the first call, when ``period_s`` seconds of stamp time have passed since the last
published status, or when the key differs from the last published key. The period is passed on every
call, so a node's validated ``diagnostics_period`` parameter takes effect at once when it changes.
Plain Python (no rclpy), so the nodes and their tests share one rule.
"""

from __future__ import annotations

from typing import Generic, TypeVar

KeyT = TypeVar("KeyT")


class DiagnosticsSchedule(Generic[KeyT]):
    """Publish-when-due-or-changed: :meth:`due` says whether to publish the status for ``(stamp_ns, key)``."""

    def __init__(self) -> None:
        self.last_stamp_ns: int | None = None
        self.last_key: KeyT | None = None

    def due(self, stamp_ns: int, key: KeyT, period_s: float) -> bool:
        """True when the status is due (``period_s`` s of stamp time since the last one) or ``key`` changed;
        then ``stamp_ns`` and ``key`` are remembered as the last published status."""
        changed = self.last_stamp_ns is not None and key != self.last_key
        due = self.last_stamp_ns is None or (stamp_ns - self.last_stamp_ns) * 1e-9 >= period_s
        if not (due or changed):
            return False
        self.last_stamp_ns = stamp_ns
        self.last_key = key
        return True
