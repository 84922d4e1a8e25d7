"""The ROS-free run outcome: a run that saw nothing still gives a result (a soak stopped early, a dead graph)."""

import math

from crs_pbvs.experiment.outcome import RunAccumulator
from crs_pbvs.experiment.scenario import scenario_from_dict


def test_a_run_without_any_message_gives_an_empty_unconverged_result() -> None:
    result = RunAccumulator(scenario_from_dict({})).result(sim_duration=2.0, wall_time=1.0)
    assert not result.converged and result.time_to_converge is None
    assert math.isnan(result.final_translation_error_m) and result.frames == 0
    assert result.status_time == {} and result.status_changes == ()


def test_status_time_adds_each_status_up_to_the_end_of_the_run() -> None:
    acc = RunAccumulator(scenario_from_dict({}))
    acc.status_changes = [(0.0, "no_estimate"), (0.5, "servoing"), (1.5, "converged"), (1.75, "servoing")]
    result = acc.result(sim_duration=3.0, wall_time=1.0)
    assert result.status_time == {"no_estimate": 0.5, "servoing": 1.0 + 1.25, "converged": 0.25}
