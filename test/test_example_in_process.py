"""An in-process integration test, as a user writes one (the README shows this file verbatim)."""

import numpy as np

from crs_pbvs.experiment.graph import InProcessGraph
from crs_pbvs.experiment.scenario import load_scenario


def test_the_arm_servos_to_the_desired_view_with_the_ekf():
    scenario = load_scenario().replace(estimator="ekf", pixel_noise=0.5, seed=1, duration=16.0)
    with InProcessGraph(scenario) as graph:  # the four nodes on one context, simulated /clock
        result = graph.run()  # as fast as the machine allows, deterministic for the seed
    assert result.converged, result.status_changes
    assert result.final_translation_error_m < 0.002 and result.final_rotation_error_rad < np.radians(0.5)
