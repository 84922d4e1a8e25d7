"""When a node publishes its ``/diagnostics`` status: every ``period_s`` seconds, and at once on a change.

Every node of the graph reports a status that has a *key* (the robot's command state, the number of
visible points, the controller's status, the estimator's level and message). :class:`DiagnosticsSchedule`
decides, per message stamp, whether the status is due: on the first call, when ``period_s`` seconds of stamp
time have passed since the last published status, when the key differs from the last published key, when
the stamp is before the last published one (time went back: a reset clock, a bag played again), or when
the caller says it must go out (``urgent``: a failure, which the estimator reports on every frame it
happens). This is ``diagnostic_updater``'s rule (a status about once a second, forced out at once on a
change), so a node does not build and send a DiagnosticArray per message. The period is passed on every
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

    def due(self, stamp_ns: int, key: KeyT, period_s: float, *, urgent: bool = False) -> bool:
        """True when the status is due (``period_s`` s of stamp time since the last one, or a stamp before the
        last one), ``key`` changed or ``urgent``; then ``stamp_ns`` and ``key`` are remembered as the last
        published status."""
        last = self.last_stamp_ns
        if not (urgent or last is None or key != self.last_key or stamp_ns < last
                or (stamp_ns - last) * 1e-9 >= period_s):  # fmt: skip
            return False
        self.last_stamp_ns = stamp_ns
        self.last_key = key
        return True
