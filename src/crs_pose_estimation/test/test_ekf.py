"""The EKF of eqs. (15)-(23): analytic Jacobian vs finite differences, convergence, consistency, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from crs_common.metrics import pose_error
from crs_common.se3 import T_to_euler, euler_to_T, make_T, rotation_zyx
from crs_pose_estimation import EstimationError, NotEnoughPointsError, PoseEKF, TimestampError
from crs_pose_estimation.ekf import DEFAULT_POINT_GATE_PROBABILITY, STATE_NAMES
from crs_pose_estimation.evaluation import random_smooth_trajectory
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
P_O = np.array(CUBE_POINTS)


def test_state_order_is_eq15() -> None:
    assert STATE_NAMES == ("x", "dx", "y", "dy", "z", "dz", "phi", "dphi", "alpha", "dalpha", "psi", "dpsi")
    f = PoseEKF(CAM, P_O)
    T = euler_to_T([0.01, -0.02, 0.5, 0.3, -0.2, 0.1])
    f.reset(T, 0.0)
    assert np.allclose(f.state[0::2], [0.01, -0.02, 0.5, 0.3, -0.2, 0.1])
    assert np.allclose(f.state[1::2], 0.0)
    assert f.covariance.shape == (12, 12)


def test_closed_form_rotation_matches_the_paper_euler_convention() -> None:
    rng = np.random.default_rng(1)
    for _ in range(20):
        w = np.concatenate(
            [rng.normal(0, 0.1, 3), rng.uniform(-3, 3, 1), rng.uniform(-1.5, 1.5, 1), rng.uniform(-3, 3, 1)]
        )
        assert np.allclose(rotation_zyx(*w[3:]), euler_to_T(w)[:3, :3], atol=1e-14)


def test_measurement_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(7)
    f = PoseEKF(CAM, P_O)
    for _ in range(25):
        pose = np.array(
            [
                *rng.uniform(-0.1, 0.1, 2),
                rng.uniform(0.35, 1.0),
                rng.uniform(-3, 3),
                rng.uniform(-1.2, 1.2),
                rng.uniform(-3, 3),
            ]
        )
        visible = rng.random(8) < 0.7
        visible[:3] = True
        g, J = f.measurement_jacobian(pose, visible)
        assert J.shape == (2 * visible.sum(), 6)
        J_fd = np.empty_like(J)
        for k in range(6):
            h = 1e-6
            e = np.zeros(6)
            e[k] = h
            J_fd[:, k] = (
                f.measurement_jacobian(pose + e, visible)[0] - f.measurement_jacobian(pose - e, visible)[0]
            ) / (2 * h)
        assert np.allclose(J, J_fd, rtol=1e-6, atol=1e-4 * np.abs(J).max())
        # and G itself is the camera's perspective projection
        T = make_T(rotation_zyx(*pose[3:]), pose[:3])
        assert np.allclose(g, CAM.project(P_O[visible] @ T[:3, :3].T + T[:3, 3]).ravel(), atol=1e-9)


def test_static_pose_exact_features_converges_below_1e_6() -> None:
    rng = np.random.default_rng(2)
    for _ in range(5):
        T = euler_to_T([*rng.uniform(-0.1, 0.1, 2), rng.uniform(0.35, 0.9), *rng.uniform(-1.0, 1.0, 3)])
        start = T_to_euler(T) + np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.03, 3)])
        f = PoseEKF(CAM, P_O)
        f.reset(euler_to_T(start), 0.0)
        uv = image_features(CAM, T, P_O)
        for k in range(1, 121):
            T_est = f.update(uv, k / 30.0)
        dt, dr = pose_error(T_est, T)
        assert dt < 1e-6 and dr < 1e-6, (dt, dr)


def test_constant_velocity_exact_features_converges_below_1e_6() -> None:
    """The model's own motion (constant rates of the chart's angles, no re-centring): it must lock on exactly."""
    start = np.array([0.0, 0.0, 0.6, 0.2, 0.1, -0.3])
    R0 = rotation_zyx(*start[3:])
    rates = np.array([0.01, -0.005, 0.02, 0.05, -0.03, 0.04])
    f = PoseEKF(CAM, P_O, recentre_threshold=1.0)
    f.reset(euler_to_T(start), 0.0)
    T = np.eye(4)
    for k in range(1, 181):
        stamp = k / 30.0
        T = make_T(rotation_zyx(*(rates[3:] * stamp)) @ R0, start[:3] + rates[:3] * stamp)
        T_est = f.update(image_features(CAM, T, P_O), stamp)
    dt, dr = pose_error(T_est, T)
    assert dt < 1e-6 and dr < 1e-6, (dt, dr)
    assert f.recentres == 0 and np.allclose(f.chart_state[1::2], rates, atol=1e-5)
    assert np.allclose(f.chart_state[0::2], np.concatenate([T[:3, 3], rates[3:] * 6.0]), atol=1e-6)


def test_noisy_smooth_trajectory_beats_single_frame_and_nis_is_consistent() -> None:
    from crs_pose_estimation import posit

    rng = np.random.default_rng(4)
    sigma = 1.0
    e_ekf, e_posit, nis = [], [], []
    for _ in range(3):
        traj = random_smooth_trajectory(rng, CAM)
        f = PoseEKF(CAM, P_O, pixel_sigma=sigma)
        f.reset(traj.T_camera_object[0], 0.0)
        for stamp, T in zip(traj.stamps[1:], traj.T_camera_object[1:], strict=True):
            uv = image_features(CAM, T, P_O, pixel_noise=sigma, rng=rng)
            T_est = f.update(uv, float(stamp))
            if stamp > 1.0:
                e_ekf.append(pose_error(T_est, T)[0])
                e_posit.append(pose_error(posit(P_O, uv, CAM), T)[0])
                nis.append(f.nis)
                assert not f.rejected
    rmse = lambda e: math.sqrt(np.mean(np.square(e)))  # noqa: E731
    assert rmse(e_ekf) < 0.8 * rmse(e_posit)
    # consistent: the mean NIS within 10 % of the measurement dimension (16), and the tail as chi2(16)
    assert 0.9 * 16 < np.mean(nis) < 1.1 * 16, np.mean(nis)
    assert np.mean(np.asarray(nis) > chi2.ppf(0.99, 16)) < 0.03


def test_covariance_stays_symmetric_positive_definite() -> None:
    rng = np.random.default_rng(9)
    traj = random_smooth_trajectory(rng, CAM)
    f = PoseEKF(CAM, P_O)
    f.reset(traj.T_camera_object[0], 0.0)
    for k, (stamp, T) in enumerate(zip(traj.stamps[1:], traj.T_camera_object[1:], strict=True)):
        uv = image_features(CAM, T, P_O, pixel_noise=1.0, rng=rng)
        uv[rng.random(8) < 0.3] = np.nan  # any subset of >= 3 points, chosen per frame
        if np.isnan(uv[:, 0]).sum() > 5:
            continue
        f.update(uv, float(stamp))
        C = f.covariance
        assert np.array_equal(C, C.T)
        assert np.linalg.eigvalsh(C).min() > 0, k


def test_variable_dt_and_bad_stamps() -> None:
    T = euler_to_T([0.0, 0.0, 0.5, 0.1, 0.2, 0.3])
    uv = image_features(CAM, T, P_O)
    f = PoseEKF(CAM, P_O)
    f.reset(T, 1.0)
    f.update(uv, 1.01)
    f.update(uv, 1.2)  # a dropped frame: larger dt is fine
    before = f.state.copy()
    with pytest.raises(TimestampError, match="dt = 0"):
        f.update(uv, 1.2)
    with pytest.raises(TimestampError, match="dt = -"):
        f.update(uv, 1.1)
    with pytest.raises(TimestampError, match="finite stamp"):
        f.update(uv, math.nan)
    assert np.array_equal(f.state, before)  # a refused update leaves the filter alone


def test_angle_wrapping_across_pi() -> None:
    """phi moves through +pi: the state stays in [-pi, pi) and the pose is tracked."""
    f = PoseEKF(CAM, P_O)
    start = np.array([0.0, 0.0, 0.6, math.pi - 0.05, 0.1, 0.2])
    rates = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    f.reset(euler_to_T(start), 0.0)
    for k in range(1, 61):
        T = euler_to_T(start + rates * k / 30.0)
        T_est = f.update(image_features(CAM, T, P_O), k / 30.0)
        assert -math.pi <= f.state[6] < math.pi
    dt, dr = pose_error(T_est, T)
    assert dt < 1e-6 and dr < 1e-6
    assert f.state[6] < 0  # wrapped past pi


def test_fewer_than_three_points_and_uninitialised() -> None:
    T = euler_to_T([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    uv = image_features(CAM, T, P_O)
    f = PoseEKF(CAM, P_O)
    assert not f.initialised
    with pytest.raises(EstimationError, match="initialised"):
        f.update(uv, 0.1)
    f.reset(T, 0.0)
    uv[2:] = np.nan
    with pytest.raises(NotEnoughPointsError, match="at least 3 usable image points, got 2"):
        f.update(uv, 0.1)
    f.reset()
    assert not f.initialised


def test_three_points_are_enough_for_an_update() -> None:
    T = euler_to_T([0.02, 0.0, 0.5, 0.1, 0.0, 0.0])
    f = PoseEKF(CAM, P_O)
    f.reset(T, 0.0)
    uv = image_features(CAM, T, P_O)
    uv[3:] = np.nan
    f.update(uv, 0.05)
    assert f.n_points == 3 and f.innovation.shape == (6,)


def test_huge_outlier_is_gated_not_absorbed() -> None:
    """The per-point gate leaves the outlier out and updates with the 7 others; with the point gate off the
    whole frame is rejected by the frame's NIS gate (the earlier behaviour)."""
    T = euler_to_T([0.0, 0.01, 0.6, 0.2, 0.1, 0.0])
    uv = image_features(CAM, T, P_O)
    bad = uv.copy()
    bad[5] += [250.0, -180.0]
    for point_gate in (DEFAULT_POINT_GATE_PROBABILITY, None):
        f = PoseEKF(CAM, P_O, point_gate_probability=point_gate)
        f.reset(T, 0.0)
        for k in range(1, 31):
            f.update(uv, k / 30.0)
        T_est = f.update(bad, 31 / 30.0)
        if point_gate is None:
            assert f.rejected and f.nis > 1000 and f.point_mask.all()
        else:
            assert not f.rejected and f.gated_points == 1 and f.n_points == 7
            assert f.point_mask.tolist() == [j != 5 for j in range(8)] and f.innovation.shape == (14,)
            assert f.nis < 50  # the NIS over the 7 points used is that of a good update
        assert pose_error(T_est, T)[0] < 1e-5
        f.update(uv, 32 / 30.0)
        assert not f.rejected and f.gated_points == 0


def test_paper_tuning_is_available_and_documented() -> None:
    f = PoseEKF.with_paper_tuning(CAM, P_O)
    assert f.pixel_sigma == pytest.approx(math.sqrt(1000.0)) and f.discrete_process_noise == 0.01
    assert "r = 1000, q = 0.01" in (PoseEKF.__module__ and __import__("crs_pose_estimation.ekf").ekf.__doc__)


def test_bad_options_are_refused() -> None:
    with pytest.raises(EstimationError, match="pixel_sigma"):
        PoseEKF(CAM, P_O, pixel_sigma=0.0)
    with pytest.raises(EstimationError, match="gate_probability"):
        PoseEKF(CAM, P_O, gate_probability=1.5)
    with pytest.raises(EstimationError, match="initial_rate_sigma"):
        PoseEKF(CAM, P_O, initial_rate_sigma=[1, 2])
