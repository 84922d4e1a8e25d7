"""The publish-when-due-or-changed rule of every node's /diagnostics."""

import pytest

from crs_common.ros.diagnostics import DiagnosticsSchedule
from crs_common.validation import CrsValueError

S = 1_000_000_000


def test_first_status_then_every_period_and_at_once_on_a_change():
    schedule = DiagnosticsSchedule[str](1.0)
    published = [
        t
        for t, key in [(0, "a"), (S // 2, "a"), (S - 1, "a"), (S, "a"), (S + 1, "b"), (S + 2, "b"), (2 * S + 1, "b")]
        if schedule.due(t, key)
    ]
    assert published == [0, S, S + 1, 2 * S + 1]
    assert schedule.last_key == "b" and schedule.last_stamp_ns == 2 * S + 1


def test_a_change_back_and_forth_between_two_due_times_is_published_each_time():
    schedule = DiagnosticsSchedule[int](10.0)
    assert [schedule.due(k, v) for k, v in enumerate([8, 8, 7, 8, 8])] == [True, False, True, True, False]


@pytest.mark.parametrize("period", [0.0, -1.0, float("nan")])
def test_a_period_that_is_not_positive_is_rejected(period):
    with pytest.raises(CrsValueError, match="expected a period > 0 s"):
        DiagnosticsSchedule[str](period)
