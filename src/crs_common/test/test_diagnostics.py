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


def test_an_urgent_status_goes_out_at_once_and_restarts_the_period():
    schedule = DiagnosticsSchedule[str]()
    assert schedule.due(0, "ok", 1.0)
    assert [schedule.due(t, "ok", 1.0, urgent=u) for t, u in ((1, False), (2, True), (3, True), (S, False))] == [
        False, True, True, False]  # fmt: skip
    assert schedule.last_stamp_ns == 3 and schedule.due(S + 3, "ok", 1.0)


def test_a_stamp_before_the_last_one_is_due_time_went_back():
    schedule = DiagnosticsSchedule[str]()
    assert schedule.due(5 * S, "a", 1.0) and not schedule.due(5 * S + 1, "a", 1.0)
    assert schedule.due(S, "a", 1.0)  # the clock was reset: publish at once, not after 4 s more
    assert not schedule.due(S + 1, "a", 1.0) and schedule.last_stamp_ns == S
