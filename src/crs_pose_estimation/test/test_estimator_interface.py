"""The one estimator interface, the Cramér-Rao bound, and outlier flagging."""

from __future__ import annotations

import math
import re

import cv2
import numpy as np
import pytest

import crs_pose_estimation as pe
from crs_common.metrics import pose_error
from crs_common.se3 import rotvec_to_matrix
from crs_pose_estimation import (
    ESTIMATOR_NAMES,
    EstimationError,
    PoseEstimate,
    PoseEstimator,
    UnknownEstimatorError,
    cramer_rao_bound,
    make_estimator,
    posit_refined,
    rotation_rmse_bound,
    translation_rmse_bound,
)
from crs_pose_estimation.evaluation import random_pose
from crs_pose_estimation.geometry import pose_jacobian
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
P_O = np.array(CUBE_POINTS)


def test_names_and_exports() -> None:
    assert ESTIMATOR_NAMES == ("posit", "posit_refined", "epnp", "ekf", "posit_ransac")
    for name in ("posit", "posit_refined", "epnp", "PoseEKF", "cramer_rao_bound", "make_estimator", "PoseEstimate"):
        assert hasattr(pe, name)


def test_unknown_name_lists_the_known_ones() -> None:
    with pytest.raises(UnknownEstimatorError, match="posit_refined") as info:
        make_estimator("kalman", CAM)
    assert "kalman" in str(info.value)
    with pytest.raises(EstimationError, match="unexpected option"):
        make_estimator("posit", CAM, P_O, no_such_option=1)


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_every_estimator_follows_the_protocol(name: str) -> None:
    rng = np.random.default_rng(8)
    T = random_pose(rng, CAM, depth_range=(0.4, 0.8))
    est = make_estimator(name, CAM, P_O)
    assert isinstance(est, PoseEstimator) and est.name == name
    uv = image_features(CAM, T, P_O)
    out = est.estimate(uv, 12.5)
    assert isinstance(out, PoseEstimate) and out.stamp == 12.5 and out.estimator == name
    assert out.n_points == 8 and not out.flagged and out.reprojection_rms < 1e-4
    assert est.initialised
    dt, dr = pose_error(out.T_camera_object, T)
    assert dt < 1e-6 and dr < 1e-6
    if name == "ekf":
        assert "initialised from posit_ransac" in out.message
        assert out.covariance is not None and out.covariance.shape == (6, 6)
        second = est.estimate(uv, 12.6)
        assert second.nis is not None and second.covariance is not None
        est.reset()
        assert not est.initialised
        est.reset(T, 13.0)
        assert est.initialised
    else:
        assert out.covariance is None and out.nis is None
        est.reset()  # a no-op
        assert est.initialised


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_a_huge_outlier_is_flagged(name: str) -> None:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.3, 0.2, -0.4]))[0]
    T[:3, 3] = [0.02, -0.01, 0.6]
    est = make_estimator(name, CAM, P_O)
    uv = image_features(CAM, T, P_O)
    if name == "ekf":
        est.reset(T, 0.0)
    bad = uv.copy()
    bad[6] += [300.0, 200.0]
    out = est.estimate(bad, 0.1)
    if name in ("ekf", "posit_ransac"):  # robust: the outlier is left out (and said so), the pose is not suspect
        assert out.inliers is not None and out.inliers.tolist() == [j != 6 for j in range(8)]
        assert out.n_inliers == 7 and ("7 of 8" in out.message or "1 of 8 points gated out" in out.message)
        assert pose_error(out.T_camera_object, T)[0] < 1e-6
    else:
        assert out.flagged and out.message and out.inliers is None


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_bad_input_raises_this_package_errors(name: str) -> None:
    est = make_estimator(name, CAM, P_O)
    with pytest.raises(EstimationError):
        est.estimate(np.full((8, 2), np.nan), 0.0)
    with pytest.raises(EstimationError):
        est.estimate(np.zeros((5, 2)), 0.0)
    with pytest.raises(EstimationError, match="stamp"):
        est.estimate(np.zeros((8, 2)), math.inf)


def test_crlb_matches_the_monte_carlo_covariance_of_the_ml_estimate() -> None:
    """The bound is the covariance of the (asymptotically efficient) ML estimator at small noise."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.4, -0.3, 0.2]))[0]
    T[:3, 3] = [0.03, 0.02, 0.5]
    sigma = 0.3
    C = cramer_rao_bound(T, P_O, CAM, sigma)
    assert C.shape == (6, 6) and np.allclose(C, C.T) and np.linalg.eigvalsh(C).min() > 0
    rng = np.random.default_rng(21)
    d = []
    for _ in range(400):
        T_est = posit_refined(P_O, image_features(CAM, T, P_O, pixel_noise=sigma, rng=rng), CAM)
        dw = cv2.Rodrigues(T_est[:3, :3] @ T[:3, :3].T)[0].ravel()
        d.append(np.concatenate([T_est[:3, 3] - T[:3, 3], dw]))
    emp = np.cov(np.array(d).T)
    assert np.allclose(np.sqrt(np.diag(emp)), np.sqrt(np.diag(C)), rtol=0.15)
    assert translation_rmse_bound(C) == pytest.approx(math.sqrt(np.trace(C[:3, :3])))
    assert rotation_rmse_bound(C) == pytest.approx(math.sqrt(np.trace(C[3:, 3:])))


def test_crlb_scales_with_sigma_squared_and_refuses_bad_input() -> None:
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.6]
    C1 = cramer_rao_bound(T, P_O, CAM, 1.0)
    assert np.allclose(cramer_rao_bound(T, P_O, CAM, 2.0), 4.0 * C1)
    with pytest.raises(EstimationError, match="sigma_px"):
        cramer_rao_bound(T, P_O, CAM, 0.0)
    with pytest.raises(EstimationError):
        cramer_rao_bound(T, P_O, CAM, 1.0, visible=np.array([True, True] + [False] * 6))


def test_pose_jacobian_matches_finite_differences_of_the_camera_projection() -> None:
    rng = np.random.default_rng(31)
    for _ in range(10):
        T = random_pose(rng, CAM)
        P_c = P_O @ T[:3, :3].T + T[:3, 3]
        J = pose_jacobian(P_c, CAM, t=T[:3, 3])
        h = 1e-7
        for k in range(6):
            d = np.zeros(6)
            d[k] = h
            R_p, R_m = rotvec_to_matrix(d[3:]) @ T[:3, :3], rotvec_to_matrix(-d[3:]) @ T[:3, :3]
            up = CAM.project(P_O @ R_p.T + T[:3, 3] + d[:3]).ravel()
            um = CAM.project(P_O @ R_m.T + T[:3, 3] - d[:3]).ravel()
            assert np.allclose(J[:, k], (up - um) / (2 * h), rtol=1e-5, atol=1e-3)


@pytest.mark.parametrize("name", ESTIMATOR_NAMES)
def test_estimate_pose_is_estimate_in_two_steps(name: str) -> None:
    # the pose of estimate_pose is estimate's, to the bit, and so is the estimate its function returns (POSIT's
    # reprojection RMS computed there, after the pose), over noisy images with hidden points and outliers (flagged
    # or not); every failure is raised by the first step, as by estimate
    rng = np.random.default_rng(12)
    one, two = make_estimator(name, CAM, P_O), make_estimator(name, CAM, P_O)
    flagged = failed = 0
    for k in range(60):
        T = random_pose(rng, CAM, depth_range=(0.4, 0.9))
        uv = image_features(CAM, T, P_O, pixel_noise=0.5, rng=rng)
        if k % 3 == 1:
            uv[rng.integers(8)] += rng.normal(scale=40.0, size=2)  # an outlier: flagged where not gated out
        if k % 4 == 2:
            uv[rng.choice(8, size=2, replace=False)] = np.nan  # hidden points
        stamp = 0.1 * k
        if name == "ekf":  # initialised from this image (posit_ransac, then the covariance) in both
            one.reset()
            two.reset()
        try:
            ref = one.estimate(uv, stamp)
        except EstimationError as exc:  # e.g. POSIT not converging on an outlier: the same error from step one
            with pytest.raises(type(exc), match=re.escape(str(exc))):
                two.estimate_pose(uv, stamp)
            failed += 1
            continue
        T_camera_object, finish = two.estimate_pose(uv, stamp)
        np.testing.assert_array_equal(T_camera_object, ref.T_camera_object)
        got = finish()
        np.testing.assert_array_equal(got.T_camera_object, ref.T_camera_object)
        assert (got.stamp, got.estimator, got.n_points, got.iterations, got.reprojection_rms, got.flagged) == (
            ref.stamp, ref.estimator, ref.n_points, ref.iterations, ref.reprojection_rms, ref.flagged)  # fmt: skip
        assert got.message == ref.message and got.n_inliers == ref.n_inliers
        flagged += ref.flagged
    if name in ("posit", "posit_refined", "epnp"):
        assert flagged > 0  # the flag was compared both ways
    assert failed < 20
    for bad in (np.full((8, 2), np.nan), np.zeros((5, 2))):
        with pytest.raises(EstimationError) as expected:
            one.estimate(bad, 0.0)
        with pytest.raises(type(expected.value), match=re.escape(str(expected.value))):
            two.estimate_pose(bad, 0.0)
    with pytest.raises(EstimationError, match="stamp"):
        two.estimate_pose(image_features(CAM, random_pose(rng, CAM), P_O), math.inf)
