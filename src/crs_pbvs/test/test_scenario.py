"""Scenario files: defaults, validation with named fields, derived transforms."""

import numpy as np
import pytest
import yaml

from crs_common.se3 import euler_to_T, inverse
from crs_pbvs.experiment.scenario import (
    DEFAULT_SCENARIO_PATH,
    Scenario,
    ScenarioError,
    load_scenario,
    scenario_from_dict,
)
from crs_robot_sim.kinematics import condition_number, forward_kinematics
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS, transform_points


def test_an_empty_file_is_the_default_scenario(tmp_path):
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    assert load_scenario(empty) == load_scenario(None) == load_scenario(DEFAULT_SCENARIO_PATH)


def test_default_scenario_is_the_design_example_and_keeps_its_properties():
    s = load_scenario()
    assert s.initial_joint_positions == (0.24, 0.20, 1.47, -0.16, 0.54)
    assert s.desired_joint_positions == (0.04, 0.68, 1.77, -0.05, 0.43)
    assert s.estimator == "posit" and s.gain == 0.5 and s.duration == 20.0
    cam = PinholeCamera()
    for q, distance in ((s.initial_joint_positions, 0.52), (s.desired_joint_positions, 0.351)):
        T_camera_object = inverse(forward_kinematics(q) @ euler_to_T(s.hand_eye)) @ euler_to_T(s.object_pose)
        np.testing.assert_allclose(s.T_camera_object_at(q), T_camera_object)
        assert cam.visible(transform_points(T_camera_object, CUBE_POINTS)).all()
        assert np.linalg.norm(T_camera_object[:3, 3]) == pytest.approx(distance, abs=0.005)
        assert condition_number(q) < 15


def test_yaml_round_trip(tmp_path):
    s = load_scenario().replace(estimator="ekf", pixel_noise=1.0, seed=3)
    path = tmp_path / "s.yaml"
    path.write_text(s.to_yaml())
    assert load_scenario(path) == s
    assert yaml.safe_load(s.to_yaml())["estimator"] == "ekf"


@pytest.mark.parametrize(
    ("fields", "match"),
    [
        ({"gian": 0.5}, "unknown field.*gian"),
        ({"gain": 0.0}, r"gain: expected a value > 0"),
        ({"gain": "fast"}, "gain: expected a finite number"),
        ({"pixel_noise": -1}, "pixel_noise"),
        ({"seed": 1.5}, "seed: expected an integer"),
        ({"estimator": "kalman"}, "estimator: expected one of posit, posit_refined, epnp, ekf, posit_ransac"),
        ({"projection_model": "fisheye"}, "projection_model"),
        ({"hand_eye": [0, 0, 0]}, "hand_eye: expected a list of 6 numbers"),
        ({"initial_joint_positions": [0.0, 1.0, 1.0, 0.0, 0.0]}, "initial_joint_positions: joint limits: shoulder"),
        ({"desired_joint_positions": [0, 0, 0, 0, 0]}, "desired_joint_positions: expected a configuration away"),
        ({"object_pose": [0.27, -0.01, 0.28, 0, 0, 0]}, "not visible"),
        ({"duration": float("nan")}, "duration: expected a finite number"),
    ],
)
def test_invalid_fields_are_named_in_the_error(fields, match):
    with pytest.raises(ScenarioError, match=match):
        scenario_from_dict(fields)


def test_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("gain: [1, 2\n")
    with pytest.raises(ScenarioError, match=r"bad\.yaml: not valid YAML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match=r"missing\.yaml: cannot read"):
        load_scenario(tmp_path / "missing.yaml")
    listed = tmp_path / "list.yaml"
    listed.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="expected a mapping"):
        load_scenario(listed)


def test_scenario_is_immutable():
    s = load_scenario()
    with pytest.raises(AttributeError):
        s.gain = 1.0  # type: ignore[misc]
    assert isinstance(s, Scenario)
