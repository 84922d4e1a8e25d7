"""The publish-when-due-or-changed rule of every node's /diagnostics."""

from crs_common.ros.diagnostics import DiagnosticsSchedule

S = 1_000_000_000


def test_first_status_then_every_period_and_at_once_on_a_change():
    schedule = DiagnosticsSchedule[str]()
    calls = [(0, "a"), (S // 2, "a"), (S - 1, "a"), (S, "a"), (S + 1, "b"), (S + 2, "b"), (2 * S + 1, "b")]
    published = [t for t, key in calls if schedule.due(t, key, 1.0)]
    assert published == [0, S, S + 1, 2 * S + 1]
    assert schedule.last_key == "b" and schedule.last_stamp_ns == 2 * S + 1


def test_a_change_back_and_forth_between_two_due_times_is_published_each_time():
    schedule = DiagnosticsSchedule[int]()
    assert [schedule.due(k, v, 10.0) for k, v in enumerate([8, 8, 7, 8, 8])] == [True, False, True, True, False]


def test_a_shorter_period_takes_effect_on_the_next_call():
    schedule = DiagnosticsSchedule[str]()
    assert schedule.due(0, "a", 10.0)
    assert not schedule.due(S, "a", 10.0)
    assert schedule.due(S, "a", 0.5)
