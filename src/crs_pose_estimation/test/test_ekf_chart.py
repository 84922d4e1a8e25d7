"""The EKF's local ZYX chart: no gimbal-lock failure, and chart changes that keep the state and its covariance.

The state's angles are the ZYX angles of ``R_camera_object R_ref^T``; the chart is re-centred onto the
estimate. Checked here: the chart-change Jacobian against finite differences of the exact map, tracking
at alpha = 89 and 91 deg (static and slowly rotating through the lock) to 1e-6, what callers see
(global ZYX state and covariance, the fixed-axes covariance of the message) against independent routes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from crs_common.metrics import pose_error
from crs_common.ros import conversions as rc
from crs_common.se3 import (
    euler_rate_matrix,
    euler_rate_matrix_inverse,
    euler_to_T,
    euler_zyx,
    make_T,
    rotation_zyx,
    rotvec_to_matrix,
)
from crs_pose_estimation import EstimationError, PoseEKF
from crs_pose_estimation.ekf import chart_change_jacobian
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
P_O = np.array(CUBE_POINTS)


def _random_angles(rng: np.random.Generator) -> np.ndarray:
    return np.array([rng.uniform(-3.0, 3.0), rng.uniform(-1.3, 1.3), rng.uniform(-3.0, 3.0)])


def test_euler_rate_matrix_inverse_is_the_inverse_and_blows_up_at_gimbal_lock() -> None:
    rng = np.random.default_rng(3)
    for _ in range(50):
        phi, alpha, _ = _random_angles(rng)
        assert np.abs(euler_rate_matrix_inverse(phi, alpha) @ euler_rate_matrix(phi, alpha) - np.eye(3)).max() < 1e-12
    assert np.array_equal(euler_rate_matrix_inverse(0.0, 0.0), euler_rate_matrix(0.0, 0.0))  # the permutation
    assert np.abs(euler_rate_matrix_inverse(0.4, math.radians(89.999))).max() > 1e4


def test_chart_change_jacobian_matches_finite_differences_of_the_exact_map() -> None:
    """theta_b(theta) = ZYX angles of R(theta) M (M = R_a R_b^T) and rate_b = d theta_b / dt along a path."""
    rng = np.random.default_rng(5)
    for _ in range(30):
        theta_a, rate_a = _random_angles(rng), rng.normal(0.0, 0.5, 3)
        M = rotvec_to_matrix(rng.normal(0.0, 1.0, 3))

        def theta_b(theta: np.ndarray, M: np.ndarray = M) -> np.ndarray:
            return np.array(euler_zyx(rotation_zyx(*theta) @ M))

        tb = theta_b(theta_a)
        if abs(math.cos(tb[1])) < 0.2:  # the target chart itself must be away from its lock
            continue
        rate_b, D, L = chart_change_jacobian(theta_a, rate_a, tb)
        h = 1e-6
        # the rate: the path theta_a + rate_a t seen in chart b
        assert np.allclose((theta_b(theta_a + h * rate_a) - theta_b(theta_a - h * rate_a)) / (2 * h), rate_b, atol=1e-7)
        D_fd = np.empty((3, 3))
        L_fd = np.empty((3, 3))
        for k in range(3):
            e = np.zeros(3)
            e[k] = h
            D_fd[:, k] = (theta_b(theta_a + e) - theta_b(theta_a - e)) / (2 * h)
            rp = chart_change_jacobian(theta_a + e, rate_a, theta_b(theta_a + e))[0]
            rm = chart_change_jacobian(theta_a - e, rate_a, theta_b(theta_a - e))[0]
            L_fd[:, k] = (rp - rm) / (2 * h)
        assert np.allclose(D, D_fd, atol=1e-7), (D, D_fd)
        assert np.allclose(L, L_fd, atol=1e-6), (L, L_fd)


def _attitude(alpha_deg: float) -> np.ndarray:
    return np.array([0.02, -0.015, 0.55, 0.4, math.radians(alpha_deg), -0.7])


@pytest.mark.parametrize("threshold", [0.0, 0.3])
@pytest.mark.parametrize("alpha_deg", [89.0, 91.0])
def test_static_pose_at_gimbal_lock_is_tracked_below_1e_6(alpha_deg: float, threshold: float) -> None:
    T = euler_to_T(_attitude(alpha_deg))
    start = make_T(rotvec_to_matrix(np.array([0.02, -0.03, 0.01])) @ T[:3, :3], T[:3, 3] + [0.01, 0.0, -0.01])
    f = PoseEKF(CAM, P_O, recentre_threshold=threshold)
    f.reset(start, 0.0)
    uv = image_features(CAM, T, P_O)
    for k in range(1, 121):
        T_est = f.update(uv, k / 30.0)
        assert not f.rejected
    dt, dr = pose_error(T_est, T)
    assert dt < 1e-6 and dr < 1e-6, (dt, dr)
    assert np.abs(f.state[1::2]).max() < 1e-6  # at rest


@pytest.mark.parametrize("threshold", [0.0, 0.3])
@pytest.mark.parametrize("axis", [(0.3, 1.0, 0.2), (1.0, 0.0, 0.0)], ids=["near-y", "x"])
@pytest.mark.parametrize("alpha_deg", [89.0, 91.0])
def test_slowly_rotating_pose_at_gimbal_lock_is_tracked_below_1e_6(
    alpha_deg: float, axis: tuple[float, float, float], threshold: float
) -> None:
    """A constant angular velocity of 0.01 rad/s about ``Rz(phi) axis``: "near-y" tilts alpha past the lock
    (0.3 deg from it), "x" turns about the camera x axis; in global ZYX angles phi and psi swing by 0.2 to
    2.8 rad over the run. (The filter with global ZYX angles in its state is off by 2e-5 to 6e-3 rad here.)"""
    p0 = _attitude(alpha_deg)
    T0 = euler_to_T(p0)
    a = rotation_zyx(p0[3], 0.0, 0.0) @ np.array(axis)
    w = 0.01 * a / np.linalg.norm(a)
    f = PoseEKF(CAM, P_O, recentre_threshold=threshold)
    f.reset(T0, 0.0)
    worst = 0.0
    phis = []
    for k in range(1, 241):
        t = k / 30.0
        T = make_T(rotvec_to_matrix(w * t) @ T0[:3, :3], T0[:3, 3])
        T_est = f.update(image_features(CAM, T, P_O), t)
        assert not f.rejected
        phis.append(euler_zyx(T[:3, :3])[0])
        if t > 4.0:
            worst = max(worst, *pose_error(T_est, T))
    assert worst < 1e-6, worst
    assert np.ptp(np.unwrap(phis)) > 0.2  # the global chart did swing
    # the filter's rates are the angular velocity: E(theta_c) dtheta_c = w
    x = f.chart_state
    assert np.allclose(euler_rate_matrix(x[6], x[8]) @ x[7::2], w, atol=3e-5)


def test_what_callers_see_keeps_its_meaning() -> None:
    """state / pose_covariance are over the global ZYX angles; the fixed-axes covariance is the message's."""
    rng = np.random.default_rng(17)
    for alpha_deg in (10.0, 60.0, 89.0, -89.5, 91.0):
        T = euler_to_T(_attitude(alpha_deg))
        f = PoseEKF(CAM, P_O, recentre_threshold=0.3)
        f.reset(T, 0.0)
        w = rng.normal(0.0, 0.05, 3)
        for k in range(1, 31):
            Tk = make_T(rotvec_to_matrix(w * k / 30.0) @ T[:3, :3], T[:3, 3])
            f.update(image_features(CAM, Tk, P_O, pixel_noise=0.5, rng=rng), k / 30.0)
        T_est = f.T_camera_object
        s = f.state
        assert np.allclose(s[6::2], euler_zyx(T_est[:3, :3]), atol=1e-12)
        assert np.allclose(s[0::2][:3], T_est[:3, 3])
        # the global Euler rates give the same angular velocity as the chart's
        c = f.chart_state
        w_chart = euler_rate_matrix(c[6], c[8]) @ c[7::2]
        assert np.allclose(euler_rate_matrix(s[6], s[8]) @ s[7::2], w_chart, atol=1e-12)
        # the message covariance: ros_conversions' route from the ZYX covariance equals the filter's own
        C_msg = rc.covariance_euler_zyx_to_fixed_axes(f.pose_covariance, T_est)
        C_fixed = f.pose_covariance_fixed_axes
        assert np.abs(C_msg - C_fixed).max() < 1e-8 * np.abs(C_fixed).max()
        assert np.allclose(f.covariance[np.ix_([0, 2, 4, 6, 8, 10], [0, 2, 4, 6, 8, 10])], f.pose_covariance)
        assert np.linalg.eigvalsh(C_fixed).min() > 0


@pytest.mark.parametrize("alpha_deg", [30.0, 89.0])
def test_reset_covariance_in_either_convention_round_trips(alpha_deg: float) -> None:
    rng = np.random.default_rng(int(alpha_deg))
    T = euler_to_T(_attitude(alpha_deg))
    A = rng.normal(size=(6, 6))
    C = A @ A.T * 1e-4 + 1e-6 * np.eye(6)
    f = PoseEKF(CAM, P_O)
    f.reset(T, 1.0, C, covariance_rotation="fixed_axes")
    assert np.allclose(f.pose_covariance_fixed_axes, C, rtol=1e-12, atol=1e-18)
    assert np.allclose(f.chart_state[0::2][3:], 0.0) and np.allclose(f.R_ref, T[:3, :3], atol=1e-12)
    f.reset(T, 1.0, C)  # over the global ZYX angles
    assert np.allclose(f.pose_covariance, C, rtol=1e-8, atol=1e-14)
    with pytest.raises(EstimationError, match="covariance_rotation"):
        f.reset(T, 1.0, C, covariance_rotation="quaternion")


def test_chart_is_recentred_and_stays_small() -> None:
    """A steady rotation of 0.5 rad/s for 4 s (2 rad): the chart's angles never exceed the threshold by much."""
    T0 = euler_to_T(_attitude(45.0))
    w = np.array([0.2, -0.4, 0.2])
    f = PoseEKF(CAM, P_O, recentre_threshold=0.3)
    f.reset(T0, 0.0)
    for k in range(1, 121):
        T = make_T(rotvec_to_matrix(w * k / 30.0) @ T0[:3, :3], T0[:3, 3])
        T_est = f.update(image_features(CAM, T, P_O), k / 30.0)
        assert np.abs(f.chart_state[6::2]).max() <= 0.3
    assert f.recentres >= 4
    assert pose_error(T_est, T)[1] < 3e-3  # the lag of a constant-rate model on a fast rotation


def test_bad_recentre_threshold_is_refused() -> None:
    for bad in (-0.1, 1.5, math.nan):
        with pytest.raises(EstimationError, match="recentre_threshold"):
            PoseEKF(CAM, P_O, recentre_threshold=bad)


@pytest.mark.parametrize("alpha", [0.7, 1.5, math.pi / 2])
def test_the_estimates_fixed_axes_covariance_is_the_messages_and_exists_at_gimbal_lock(alpha: float) -> None:
    from crs_pose_estimation import make_estimator

    T = euler_to_T([0.01, 0.0, 0.5, 0.4, alpha, -0.3])
    est = make_estimator("ekf", CAM, P_O)
    for k in range(5):
        out = est.estimate(image_features(CAM, T, P_O), k / 30.0)
        assert out.covariance is not None and out.covariance_fixed_axes is not None
        C = out.covariance_fixed_axes
        assert np.array_equal(C, C.T) and np.linalg.eigvalsh(C).min() > 0
        if alpha < 1.0:  # away from the lock both routes agree
            C_msg = rc.covariance_euler_zyx_to_fixed_axes(out.covariance, out.T_camera_object)
            assert np.abs(C_msg - C).max() < 1e-10 * np.abs(C).max()
    assert make_estimator("posit", CAM, P_O).estimate(image_features(CAM, T, P_O), 0.0).covariance_fixed_axes is None
