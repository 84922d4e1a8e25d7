"""The scenario's ``faults:`` block, where each fault goes in the node graph, and the ROS-free loop under
faults: latency (the law uses the image stamp; stable up to the latency README claims), calibration errors
(biased fixed point for the intrinsics, unbiased for the hand-eye transform), dropped frames, outliers."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
import yaml

from crs_pbvs.control import ControlStatus
from crs_pbvs.experiment.closed_loop import ClosedLoopRun, run_closed_loop
from crs_pbvs.experiment.parameters import scenario_parameters
from crs_pbvs.experiment.scenario import ScenarioError, load_scenario, scenario_from_dict
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.faults import FAULT_NAMES, Faults
from crs_vision_sim.object_model import CUBE_POINTS


def test_the_faults_block_parses_validates_and_round_trips(tmp_path) -> None:  # type: ignore[no-untyped-def]
    s = load_scenario()
    assert s.faults == Faults()  # all off by default
    path = tmp_path / "s.yaml"
    path.write_text(
        "faults:\n  outlier_probability: 0.05\n  latency: 0.1\n  hand_eye_error: [0.001, 0, 0, 0, 0, 0.01]\n"
    )
    f = load_scenario(path).faults
    assert (f.outlier_probability, f.latency, f.outlier_px, f.hand_eye_error[5]) == (0.05, 0.1, 50.0, 0.01)
    again = yaml.safe_load(load_scenario(path).to_yaml())  # what the bag's custom_data "scenario" holds
    assert list(again["faults"]) == list(FAULT_NAMES) and again["faults"]["latency"] == 0.1
    assert scenario_from_dict(again) == load_scenario(path)
    with pytest.raises(ScenarioError, match=r"faults: unknown field\(s\) outliers; valid fields: outlier_probability"):
        scenario_from_dict({"faults": {"outliers": 0.1}})
    with pytest.raises(ScenarioError, match=r"faults.drop_probability: expected a value in \[0, 1\], got 2"):
        scenario_from_dict({"faults": {"drop_probability": 2}})


def test_each_fault_goes_to_the_node_that_models_it() -> None:
    he_error = [0.002, 0.0, -0.001, 0.0, 0.01, 0.0]
    s = load_scenario().replace(faults={"latency": 0.05, "focal_error": 0.01, "hand_eye_error": he_error},
                                hand_eye=[0.0, 0.0, 0.03, 0.0, 0.0, 0.0])  # fmt: skip
    p = scenario_parameters(s)
    assert p["vision_sim"]["latency"] == 0.05 and p["vision_sim"]["focal_error"] == 0.01
    assert "hand_eye_error" not in p["vision_sim"]
    assert p["robot_sim"]["hand_eye"] == [0.0, 0.0, 0.03, 0.0, 0.0, 0.0]  # the arm carries the true camera
    np.testing.assert_allclose(np.subtract(p["pbvs_controller"]["hand_eye"], p["robot_sim"]["hand_eye"]), he_error)


@pytest.mark.parametrize("latency", [0.1, 0.2])
def test_a_late_estimate_is_used_by_its_image_stamp_and_the_loop_stays_stable(latency: float) -> None:
    """With latency L the first estimate (image of t = 0) reaches the law at the first tick after L; the
    servo still converges (gain 1/s here: gain * L <= 0.2 << pi/2)."""
    s = load_scenario().replace(faults={"latency": latency}, gain=1.0, duration=12.0)
    run = run_closed_loop(s, estimator="exact", estimate_timeout=0.25)
    tr = run.trajectory
    first = int(np.flatnonzero(np.isfinite(tr.error[:, 0]))[0])
    assert tr.t[first] == pytest.approx(latency + 0.01)  # available strictly after t_img + L, on the 100 Hz grid
    assert all(st is ControlStatus.NO_ESTIMATE for st in tr.status[:first])
    r = run.result
    assert r.converged and r.true_time_to_converge is not None
    assert r.final_translation_error < 5e-4 and r.final_rotation_error < math.radians(0.5)
    assert "no_estimate" not in {k for k, v in r.status_counts.items() if v > first}  # never stale after start


@pytest.mark.slow
def test_a_latency_of_one_second_is_still_stable_with_a_longer_timeout() -> None:
    """The claim of the README: gain 0.5/s, latency up to 1 s (gain * L = 0.5 < pi/2), given an
    estimate_timeout above the latency; the delay costs overshoot, not stability."""
    s = load_scenario().replace(faults={"latency": 1.0}, duration=30.0)
    r = run_closed_loop(s, estimator="exact", estimate_timeout=1.5).result
    assert r.converged and r.final_translation_error < 5e-4


def test_a_latency_beyond_the_timeout_stops_the_arm() -> None:
    s = load_scenario().replace(faults={"latency": 0.3}, duration=2.0)
    run = run_closed_loop(s, estimator="exact", estimate_timeout=0.25)
    assert set(run.trajectory.status) == {ControlStatus.NO_ESTIMATE}
    assert np.all(run.trajectory.qdot_command == 0.0)


@pytest.mark.slow
def test_calibration_errors_bias_the_final_pose_by_what_readme_states() -> None:
    """From the default start (the fast tests below start at or near the goal): noise-free, POSIT, 2 % focal
    error moves the final camera mainly in depth by about 2 % of the 0.35 m goal distance; 5 px of
    principal-point error tilts it by about sqrt(2) 5/600 rad; a large hand-eye error (5 mm, 0.02 rad per
    axis) changes the path but not the fixed point (the true error is measured with the true hand-eye
    transform, the law's with the configured one)."""
    base = load_scenario().replace(gain=1.0, duration=12.0)
    focal = run_closed_loop(base.replace(faults={"focal_error": 0.02})).result
    assert 4e-3 < focal.final_translation_error < 8e-3 and focal.final_rotation_error < math.radians(0.5)
    pp = run_closed_loop(base.replace(faults={"principal_point_error": 5.0})).result
    assert math.radians(0.3) < pp.final_rotation_error < math.radians(1.0)
    he = run_closed_loop(base.replace(faults={"hand_eye_error": [0.005, -0.005, 0.005, 0.02, -0.02, 0.02]})).result
    assert he.converged and he.final_translation_error < 1e-3 and he.final_rotation_error < math.radians(0.5)


@pytest.mark.slow
def test_the_ekf_bridges_dropped_frames_and_posit_ransac_outliers() -> None:
    base = load_scenario().replace(gain=1.0, duration=12.0, pixel_noise=1.0)
    drop = run_closed_loop(base.replace(estimator="ekf", faults={"drop_probability": 0.3})).result
    assert drop.dropped_frames > 60 and drop.true_time_to_converge is not None
    out = run_closed_loop(base.replace(estimator="posit_ransac", faults={"outlier_probability": 0.05})).result
    assert out.outlier_points > 60 and out.true_time_to_converge is not None
    plain = run_closed_loop(base.replace(estimator="posit", faults={"outlier_probability": 0.05})).result
    assert plain.true_time_to_converge is None and plain.final_translation_error > 5e-4  # plain POSIT does not


# -- calibration errors: where the servo settles, against first-order optics (noise-free POSIT, gain 1/s) -------
#
# The estimator sees the true camera's image through the camera it is told about (K'), so the loop settles
# where the estimate through K' equals the goal. To first order: a focal length f (1 + eps) reads the object
# (1 + eps) times farther, so the true camera settles closer by Z_d eps / (1 + eps) along its optical axis
# (its image is the goal image magnified by 1 + eps about the principal point); a principal point moved by
# (d, d) px reads every ray turned by d / f about the image's y and x axes, so the camera settles turned by
# sqrt(2) d / f about an axis in the image plane. A hand-eye error only enters the law's Jacobian (the
# error e = 0 exactly when the estimate is the goal, whatever T_tool0_camera the law is told), so the fixed
# point is the goal itself: no bias, against the naive "off by the hand-eye error" (2 mm here).


def _settle(faults: dict[str, object], *, duration: float = 8.0, offset: float = 0.0) -> ClosedLoopRun:
    base = load_scenario().replace(gain=1.0, duration=duration, faults=faults)
    q0 = np.add(base.desired_joint_positions, offset * np.array([1.0, -1.0, 1.0, -1.0, 1.0]))
    return run_closed_loop(base.replace(initial_joint_positions=q0.tolist()))


def _image(T_camera_object: np.ndarray) -> np.ndarray:
    """The cube's image through the true camera, projected by OpenCV (an independent projection)."""
    rvec, _ = cv2.Rodrigues(T_camera_object[:3, :3])
    uv, _ = cv2.projectPoints(CUBE_POINTS, rvec, T_camera_object[:3, 3], PinholeCamera().K, None)
    return uv.reshape(-1, 2)


@pytest.mark.parametrize("eps", [0.02, -0.02])
def test_a_focal_error_settles_the_camera_closer_by_z_eps_over_1_plus_eps(eps: float) -> None:
    run = _settle({"focal_error": eps})
    z_d = float((run.T_cameradesired_object[:3, :3] @ CUBE_POINTS.mean(axis=0) + run.T_cameradesired_object[:3, 3])[2])
    predicted = z_d * eps / (1.0 + eps)  # 6.9 mm closer at +2 %, 7.2 mm farther at -2 % (z_d = 0.351 m)
    e = run.trajectory.true_error[-1]
    assert e[2] == pytest.approx(predicted, rel=0.05)  # + : the tool (= camera) origin ahead of the goal's
    assert abs(e[2]) > 0.99 * np.linalg.norm(e[:3])  # along the optical axis (the tool frame is the camera's)
    assert np.linalg.norm(e[3:]) < math.radians(0.05)
    c = PinholeCamera().K[:2, 2]
    goal, final = _image(run.T_cameradesired_object), _image(run.trajectory.T_camera_object_true[-1])
    magnification = np.linalg.norm(final - c, axis=1).mean() / np.linalg.norm(goal - c, axis=1).mean()
    assert magnification == pytest.approx(1.0 + eps, abs=0.002)


def test_a_principal_point_error_settles_the_camera_turned_by_sqrt2_d_over_f() -> None:
    d = 5.0
    run = _settle({"principal_point_error": d})
    e = run.trajectory.true_error[-1]
    predicted = math.sqrt(2.0) * d / PinholeCamera().fx  # 0.0118 rad = 0.68 deg
    assert np.linalg.norm(e[3:]) == pytest.approx(predicted, rel=0.1)
    assert abs(e[5]) < 0.05 * np.linalg.norm(e[3:])  # about an axis in the image plane
    assert abs(e[3]) == pytest.approx(abs(e[4]), rel=0.1)  # d along u and along v: the two tilts alike
    # turned, not moved: a lateral move would have to be z_d * sqrt(2) d / f = 4.1 mm to shift the image alike
    assert np.linalg.norm(e[:3]) < 1e-3
    # the true image settles shifted by about +(d, d) px from the goal image (it reads as the goal through K'):
    # this fixes the side the error is applied to (on the simulated camera the shift would be -(d, d))
    shift = (_image(run.trajectory.T_camera_object_true[-1]) - _image(run.T_cameradesired_object)).mean(axis=0)
    assert np.all((0.8 * d < shift) & (shift < 1.5 * d)), shift


def test_a_hand_eye_error_leaves_the_fixed_point_at_the_goal() -> None:
    he = [0.002, 0.0, 0.0, math.radians(0.5), 0.0, 0.0]  # 2 mm and 0.5 deg, configured minus true
    at_goal = _settle({"hand_eye_error": he}, duration=2.0)
    assert np.abs(at_goal.trajectory.true_error).max() < 1e-9  # started at the goal, the arm never moves
    assert np.abs(at_goal.trajectory.qdot_command).max() < 1e-9
    near = _settle({"hand_eye_error": he}, offset=0.1)
    clean = _settle({}, offset=0.1)
    assert near.result.final_translation_error > 0  # it did move (from about 20 mm away)
    # decays like the calibrated loop's (6 um after 8 s from 20 mm) instead of stopping 2 mm off
    assert near.result.final_translation_error < 2.0 * clean.result.final_translation_error + 1e-6 < 1e-4
    assert near.result.final_rotation_error < 2.0 * clean.result.final_rotation_error + 1e-6
