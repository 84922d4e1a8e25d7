"""No permanent gate lock-out: the EKF estimator re-initialises from posit_ransac when its filter is lost,
says so, counts it, and still just rejects a single outlier frame (or a burst of them). An "outlier frame"
here is one in which every point is wrong (a single wrong point is gated out on its own: test_ekf_gating)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from crs_common.metrics import pose_error
from crs_common.se3 import euler_to_T, make_T, rotvec_to_matrix
from crs_pose_estimation import EstimationError, make_estimator
from crs_pose_estimation.estimator import DEFAULT_MAX_CONSECUTIVE_REJECTIONS, EkfEstimator
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
P_O = np.array(CUBE_POINTS)
T0 = euler_to_T([0.01, -0.02, 0.55, 0.3, 0.4, -0.2])
W = np.array([0.006, -0.008, 0.003])  # rad/s (slow: the constant-rate model of the chart lags as |w|^2)
V = np.array([0.004, 0.0, -0.006])  # m/s


def truth(t: float, jump: np.ndarray | None = None) -> np.ndarray:
    """A slow constant-velocity motion; ``jump`` (6,) = [dt (m); rotation vector (rad)] moves the object."""
    R = rotvec_to_matrix(W * t) @ T0[:3, :3]
    p = T0[:3, 3] + V * t
    if jump is not None:
        R = rotvec_to_matrix(jump[3:]) @ R
        p = p + jump[:3]
    return make_T(R, p)


#: a different gross displacement of every point (px): no pose fits any 4 of them
FRAME_OUTLIER = np.array(
    [[220.0, -160.0], [-190.0, 140.0], [170.0, 210.0], [-230.0, -150.0],
     [150.0, -240.0], [-160.0, 230.0], [240.0, 130.0], [-140.0, -220.0]]
)  # fmt: skip


def outlier(uv: np.ndarray) -> np.ndarray:
    return uv + FRAME_OUTLIER


def start(n: int = 30) -> tuple[EkfEstimator, int]:
    est = make_estimator("ekf", CAM, P_O)
    assert isinstance(est, EkfEstimator)
    for k in range(n):
        out = est.estimate(image_features(CAM, truth(k / 30.0), P_O), k / 30.0)
        assert not out.flagged or k == 0
    return est, n


def test_a_single_outlier_frame_is_rejected_not_a_reset() -> None:
    est, k = start()
    out = est.estimate(outlier(image_features(CAM, truth(k / 30.0), P_O)), k / 30.0)
    assert out.flagged and "update rejected" in out.message and "(1 in a row)" in out.message
    assert est.reinitialisations == 0 and est.filter.consecutive_rejections == 1
    out = est.estimate(image_features(CAM, truth((k + 1) / 30.0), P_O), (k + 1) / 30.0)
    assert not out.flagged and est.filter.consecutive_rejections == 0 and est.reinitialisations == 0


def test_a_burst_of_outlier_frames_is_ridden_out_by_prediction() -> None:
    """12 outlier frames: rejected, no re-initialisation from them (their single-frame solve does not fit);
    the prediction is still good afterwards, so the filter just carries on."""
    est, k0 = start()
    for k in range(k0, k0 + 12):
        out = est.estimate(outlier(image_features(CAM, truth(k / 30.0), P_O)), k / 30.0)
        assert out.flagged and "update rejected" in out.message
        if k - k0 + 1 >= DEFAULT_MAX_CONSECUTIVE_REJECTIONS:
            assert "re-initialisation failed: posit_ransac: expected at least 4 inliers" in out.message
    assert est.reinitialisations == 0
    k = k0 + 12
    out = est.estimate(image_features(CAM, truth(k / 30.0), P_O), k / 30.0)
    assert not out.flagged and est.reinitialisations == 0


def test_recovery_after_a_burst_of_outliers_that_hid_a_jump() -> None:
    """During a burst of outlier frames the object is moved (4 cm, 17 deg): every clean frame after it is
    gated out until max_consecutive_rejections in a row, then the filter re-initialises from posit_ransac,
    says so, counts it, and tracks the truth again to 1e-6."""
    jump = np.array([0.04, -0.02, 0.03, 0.2, -0.2, 0.1])
    est, k0 = start()
    for k in range(k0, k0 + 8):
        est.estimate(outlier(image_features(CAM, truth(k / 30.0, jump), P_O)), k / 30.0)
    assert est.reinitialisations == 0
    messages = []
    k = k0 + 8
    while est.reinitialisations == 0 and k < k0 + 30:
        out = est.estimate(image_features(CAM, truth(k / 30.0, jump), P_O), k / 30.0)
        messages.append(out.message)
        k += 1
    assert est.reinitialisations == 1
    # the first clean frame already exceeds the limit (the burst's rejections count): re-initialised at once
    assert len(messages) == 1
    assert out.flagged and "re-initialised from posit_ransac" in out.message and "gate lock-out" in out.message
    assert pose_error(out.T_camera_object, truth((k - 1) / 30.0, jump))[0] < 1e-9
    for k2 in range(k, k + 150):
        out = est.estimate(image_features(CAM, truth(k2 / 30.0, jump), P_O), k2 / 30.0)
        assert not out.flagged
    dt, dr = pose_error(out.T_camera_object, truth(k2 / 30.0, jump))
    assert dt < 1e-6 and dr < 1e-6, (dt, dr)
    assert est.reinitialisations == 1


def test_a_jump_on_clean_frames_re_initialises_after_the_configured_count() -> None:
    jump = np.array([0.0, 0.03, 0.0, 0.0, 0.3, 0.0])
    est = make_estimator("ekf", CAM, P_O, max_consecutive_rejections=3)
    assert isinstance(est, EkfEstimator)
    for k in range(20):
        est.estimate(image_features(CAM, truth(k / 30.0), P_O), k / 30.0)
    flags = []
    for k in range(20, 24):
        out = est.estimate(image_features(CAM, truth(k / 30.0, jump), P_O), k / 30.0)
        flags.append((est.filter.rejected, est.reinitialisations))
    assert flags == [(True, 0), (True, 0), (False, 1), (False, 1)]  # the third: re-initialised, not rejected
    assert not out.flagged


def test_a_prediction_behind_the_camera_re_initialises() -> None:
    est = make_estimator("ekf", CAM, P_O)
    assert isinstance(est, EkfEstimator)
    est.reset(euler_to_T([0.0, 0.0, -0.5, 0.0, 0.0, 0.0]), 0.0)  # a lost filter: the object behind the camera
    T = truth(0.1)
    out = est.estimate(image_features(CAM, T, P_O), 0.1)
    assert out.flagged and "prediction behind the camera" in out.message and est.reinitialisations == 1
    assert pose_error(out.T_camera_object, T)[0] < 1e-9


def test_max_consecutive_rejections_is_validated() -> None:
    for bad in (1, 0, 2.5, True):
        with pytest.raises(EstimationError, match="max_consecutive_rejections"):
            make_estimator("ekf", CAM, P_O, max_consecutive_rejections=bad)


def test_the_reinitialised_covariance_is_the_fisher_bound_at_gimbal_lock() -> None:
    """The (re-)initial covariance comes from the Fisher information about the camera axes: finite and
    positive definite even at alpha = 90 deg, where a ZYX-angle covariance would be singular."""
    T = euler_to_T([0.0, 0.01, 0.5, 0.3, math.pi / 2, -0.4])
    est = make_estimator("ekf", CAM, P_O)
    assert isinstance(est, EkfEstimator)
    est.estimate(image_features(CAM, T, P_O), 0.0)
    C = est.filter.pose_covariance_fixed_axes
    assert np.isfinite(C).all() and np.linalg.eigvalsh(C).min() > 0
    out = est.estimate(image_features(CAM, T, P_O), 1 / 30.0)
    assert not out.flagged and pose_error(out.T_camera_object, T)[1] < 1e-9


def test_the_estimate_counts_the_usable_points_and_fits_the_points_used() -> None:
    """n_points is the frame's usable (non-NaN) points and the rms the reprojection over the points the update used,
    recomputed here by OpenCV's projection: for a full frame, a frame with hidden points and one with an outlier."""
    import cv2

    est, n = start()
    gross = image_features(CAM, truth(n / 30.0), P_O)
    gross[5] += [40.0, -35.0]  # one gross point: gated out, the other 7 used
    hidden = image_features(CAM, truth((n + 1) / 30.0), P_O)
    hidden[[1, 6]] = np.nan
    full = image_features(CAM, truth((n + 2) / 30.0), P_O)
    for k, (uv, usable, used) in enumerate(((gross, 8, 7), (hidden, 6, 6), (full, 8, 8)), start=n):
        out = est.estimate(uv, k / 30.0)
        assert out.n_points == usable and int(np.count_nonzero(out.inliers)) == used
        rvec, _ = cv2.Rodrigues(out.T_camera_object[:3, :3])
        K = CAM.K
        proj, _ = cv2.projectPoints(P_O[out.inliers], rvec, out.T_camera_object[:3, 3], K, None)
        res = proj.reshape(-1, 2) - uv[out.inliers]
        assert out.reprojection_rms == pytest.approx(math.sqrt(np.mean(np.sum(res**2, axis=1))), rel=1e-9)
