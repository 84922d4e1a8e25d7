"""The EKF's per-point innovation gate with gross outliers present: the outliers are left out, the inliers
kept, and the NIS of the updates stays chi-square consistent (mean = its degrees of freedom)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from crs_common.metrics import pose_error
from crs_pose_estimation import PoseEKF, make_estimator
from crs_pose_estimation.evaluation import random_smooth_trajectory
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.faults import FaultInjector, Faults
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
P_O = np.array(CUBE_POINTS)


def _run(outlier_probability: float, seed: int) -> dict[str, float]:
    rng = np.random.default_rng(seed)
    inj = FaultInjector(Faults(outlier_probability=outlier_probability, outlier_px=50.0), seed)
    nis, dof, err = [], [], []
    outliers = gated_outliers = inliers = gated_inliers = 0
    for _ in range(4):
        traj = random_smooth_trajectory(rng, CAM, duration=6.0)
        f = PoseEKF(CAM, P_O, pixel_sigma=1.0)
        f.reset(traj.T_camera_object[0], 0.0)
        for k in range(1, len(traj.stamps)):
            uv = image_features(CAM, traj.T_camera_object[k], P_O, pixel_noise=1.0, rng=rng)
            frame = inj.apply(uv)
            T = f.update(frame.image_points, float(traj.stamps[k]))
            if k < 30:  # burn-in from the reset's covariance
                continue
            used = f.point_mask
            outliers += int(frame.outliers.sum())
            gated_outliers += int((frame.outliers & ~used).sum())
            inliers += int((~frame.outliers).sum())
            gated_inliers += int((~frame.outliers & ~used).sum())
            if not f.rejected:
                nis.append(f.nis)
                dof.append(2 * f.n_points)
            err.append(pose_error(T, traj.T_camera_object[k]))
    e = np.asarray(err)
    return {
        "nis_ratio": float(np.sum(nis) / np.sum(dof)),
        "n_updates": float(len(nis)),
        "outliers_gated": gated_outliers / max(outliers, 1),
        "inliers_gated": gated_inliers / inliers,
        "outliers": float(outliers),
        "rms_t": float(np.sqrt(np.mean(e[:, 0] ** 2))),
        "rms_r": float(np.sqrt(np.mean(e[:, 1] ** 2))),
    }


def test_gated_ekf_nis_is_consistent_with_outliers_present() -> None:
    clean = _run(0.0, 21)
    dirty = _run(0.10, 21)  # 10 % of the points 50 px off (50 sigma)
    assert dirty["outliers"] > 300
    assert dirty["outliers_gated"] >= 0.99  # practically every outlier left out
    assert dirty["inliers_gated"] < 0.01  # and practically no good point
    # mean NIS per degree of freedom: 1 for a consistent filter; the sum of N chi-square(dof) draws has a
    # relative standard deviation sqrt(2 / sum(dof)), far below the 15 % allowed here
    for run in (clean, dirty):
        assert 0.85 < run["nis_ratio"] < 1.15, run
    # the outliers cost no more accuracy than losing the points they hit would
    assert dirty["rms_t"] < 1.5 * clean["rms_t"] and dirty["rms_r"] < 1.5 * clean["rms_r"], (clean, dirty)


def test_without_the_point_gate_outliers_reject_whole_frames_or_bias_the_filter() -> None:
    """The earlier whole-frame gate: a frame with one 50 px outlier is rejected outright (its 7 good points
    lost too), so the per-point gate is what keeps the updates. (Right after a reset the prior is too wide for
    either gate to single out a 50 px outlier: the frame NIS gate then rejects it.)"""
    rng = np.random.default_rng(4)
    traj = random_smooth_trajectory(rng, CAM, duration=3.0)
    rejected = {True: 0, False: 0}
    for point_gate in (True, False):
        inj = FaultInjector(Faults(outlier_probability=0.1, outlier_px=50.0), 4)
        f = PoseEKF(CAM, P_O, point_gate_probability=(1 - 1e-6) if point_gate else None)
        f.reset(traj.T_camera_object[0], 0.0)
        for k in range(1, len(traj.stamps)):
            frame = inj.apply(image_features(CAM, traj.T_camera_object[k], P_O))
            f.update(frame.image_points, float(traj.stamps[k]))
            rejected[point_gate] += f.rejected and k > 5  # after the first frames (a wide prior gates nothing)
    assert rejected[True] == 0 and rejected[False] > 10


def test_the_estimator_reinitialises_robustly_after_a_lock_out() -> None:
    """After a lock-out on a frame whose points include outliers, the re-initialisation (posit_ransac) leaves
    them out: the new start is the true pose, not a pose pulled by the outliers."""
    rng = np.random.default_rng(9)
    traj = random_smooth_trajectory(rng, CAM, duration=2.0)
    est = make_estimator("ekf", CAM, P_O, max_consecutive_rejections=2)
    for k in range(20):
        est.estimate(image_features(CAM, traj.T_camera_object[k], P_O), float(traj.stamps[k]))
    jumped = traj.T_camera_object[20].copy()
    jumped[:3, 3] += [0.05, -0.03, 0.04]  # the object moved: every point disagrees with the prediction
    out = None
    for k in range(20, 23):
        uv = image_features(CAM, jumped, P_O)
        uv[[2, 5]] += [[45.0, -30.0], [-40.0, 35.0]]  # and two points are outliers
        out = est.estimate(uv, float(traj.stamps[k]))
        if "re-initialised" in out.message:
            break
    assert out is not None and "re-initialised from posit_ransac" in out.message and "6 of 8 points" in out.message
    assert out.inliers is not None and out.inliers.tolist() == [j not in (2, 5) for j in range(8)]
    assert max(pose_error(out.T_camera_object, jumped)) < 1e-9
    assert chi2.ppf(1 - 1e-6, 2) > 27  # the per-point gate: -2 ln(1e-6) = 27.6


def test_the_gates_are_scipy_stats_chi_square_quantiles() -> None:
    """The frame gate is computed without importing scipy.stats (its import costs every process that starts
    the pose estimator ~1.5 CPU-s): the same quantile as ``scipy.stats.chi2.ppf``, for every frame size."""
    for probability in (0.5, 0.99, 0.9999, 1 - 1e-6):
        f = PoseEKF(CAM, P_O, gate_probability=probability)
        for dof in range(2, 17, 2):  # 2 per visible point, min_points..8
            assert f._gate(dof) == pytest.approx(chi2.ppf(probability, dof), rel=1e-12)
    assert PoseEKF(CAM, P_O, gate_probability=None)._gate(16) == np.inf
