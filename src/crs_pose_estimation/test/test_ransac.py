"""posit_ransac against its definition and against cv2.solvePnPRansac on the same inputs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from crs_common.metrics import pose_error
from crs_pose_estimation import NotEnoughPointsError, make_estimator
from crs_pose_estimation.evaluation import random_pose
from crs_pose_estimation.ransac import NotEnoughInliersError, posit_ransac_solve
from crs_pose_estimation.refine import posit_refined_solve
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
P_O = np.array(CUBE_POINTS)


def _with_outliers(
    uv: np.ndarray, k: int, rng: np.random.Generator, size: float = 50.0
) -> tuple[np.ndarray, np.ndarray]:
    bad = rng.choice(len(uv), size=k, replace=False)
    out = uv.copy()
    angle = rng.uniform(0, 2 * np.pi, k)
    out[bad] += size * np.column_stack([np.cos(angle), np.sin(angle)])
    mask = np.ones(len(uv), dtype=bool)
    mask[bad] = False
    return out, mask


@pytest.mark.parametrize("k", [0, 1, 2, 3])  # up to 3 of 8 (37.5 %) gross outliers
def test_noise_free_images_with_outliers_give_the_exact_pose_and_the_true_inliers(k: int) -> None:
    rng = np.random.default_rng(100 + k)
    for _ in range(30):
        T = random_pose(rng, CAM)
        uv, truth = _with_outliers(image_features(CAM, T, P_O), k, rng)
        r = posit_ransac_solve(P_O, uv, CAM)
        assert r.inliers.tolist() == truth.tolist() and r.n_inliers == 8 - k
        dt, dr = pose_error(r.T_camera_object, T)
        assert dt < 1e-9 and dr < 1e-9 and r.reprojection_rms < 1e-6


def test_with_30_percent_outliers_within_2x_of_its_outlier_free_accuracy() -> None:
    """1 px noise, 0.3 outlier probability per point (capped at 3 of 8 so that a pose exists): the RMS error
    over 200 poses is within 2x that of the same noisy images without outliers."""
    rng = np.random.default_rng(7)
    clean, robust = [], []
    for _ in range(200):
        T = random_pose(rng, CAM)
        uv = image_features(CAM, T, P_O, pixel_noise=1.0, rng=rng)
        k = min(3, int(rng.binomial(8, 0.3)))
        bad, _ = _with_outliers(uv, k, rng)
        clean.append(pose_error(posit_ransac_solve(P_O, uv, CAM).T_camera_object, T))
        robust.append(pose_error(posit_ransac_solve(P_O, bad, CAM).T_camera_object, T))
    rms_clean = np.sqrt(np.mean(np.square(clean), axis=0))
    rms_robust = np.sqrt(np.mean(np.square(robust), axis=0))
    assert np.all(rms_robust <= 2.0 * rms_clean), (rms_robust, rms_clean)
    # and the outlier-free estimate is the maximum-likelihood one (refined POSIT on all points)
    T = random_pose(rng, CAM)
    uv = image_features(CAM, T, P_O, pixel_noise=1.0, rng=rng)
    np.testing.assert_allclose(
        posit_ransac_solve(P_O, uv, CAM).T_camera_object, posit_refined_solve(P_O, uv, CAM).T_camera_object, atol=1e-9
    )


def test_agrees_with_opencv_solvepnpransac_on_the_same_inputs() -> None:
    rng = np.random.default_rng(3)
    K = CAM.K
    agree = 0
    for _ in range(60):
        T = random_pose(rng, CAM)
        uv = image_features(CAM, T, P_O, pixel_noise=0.5, rng=rng)
        bad, truth = _with_outliers(uv, int(rng.integers(1, 3)), rng, size=60.0)
        r = posit_ransac_solve(P_O, bad, CAM, threshold_px=8.0)
        ok, rvec, tvec, idx = cv2.solvePnPRansac(
            P_O, bad, K, None, reprojectionError=8.0, confidence=0.999, iterationsCount=200,
            flags=cv2.SOLVEPNP_EPNP,
        )  # fmt: skip
        assert ok
        cv_inliers = np.zeros(8, dtype=bool)
        cv_inliers[idx.ravel()] = True
        # OpenCV refines its consensus with a plain solve; refine its pose on its inliers for a like comparison
        T_cv = np.eye(4)
        T_cv[:3, :3], T_cv[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        rvec2, tvec2 = cv2.solvePnPRefineLM(P_O[cv_inliers], bad[cv_inliers], K, None, rvec, tvec)
        T_cv[:3, :3], T_cv[:3, 3] = cv2.Rodrigues(rvec2)[0], tvec2.ravel()
        if np.array_equal(cv_inliers, r.inliers):
            agree += 1
            dt, dr = pose_error(r.T_camera_object, T_cv)
            assert dt < 1e-5 and dr < 1e-5  # the same maximum-likelihood pose (OpenCV's LM stops earlier)
        assert r.inliers.tolist() == truth.tolist()  # ours always finds the true consensus here
    assert agree >= 55  # OpenCV's randomised consensus finds the same set in (nearly) every case


def test_says_it_cannot_rather_than_fit_outliers() -> None:
    rng = np.random.default_rng(0)
    T = random_pose(rng, CAM)
    uv = image_features(CAM, T, P_O)
    garbage = uv + rng.uniform(-300, 300, size=uv.shape)  # every point wrong, differently
    with pytest.raises(NotEnoughInliersError, match="posit_ransac: expected at least 4 inliers"):
        posit_ransac_solve(P_O, garbage, CAM)
    few = uv.copy()
    few[:5] = np.nan
    with pytest.raises(NotEnoughPointsError, match="expected at least 4 usable image points, got 3"):
        posit_ransac_solve(P_O, few, CAM)


def test_the_estimator_reports_its_inliers_and_is_reproducible() -> None:
    rng = np.random.default_rng(5)
    T = random_pose(rng, CAM)
    uv, truth = _with_outliers(image_features(CAM, T, P_O, pixel_noise=1.0, rng=rng), 2, rng)
    est = make_estimator("posit_ransac", CAM, P_O)
    a, b = est.estimate(uv, 1.0), est.estimate(uv, 2.0)
    assert a.inliers is not None and a.inliers.tolist() == truth.tolist() and a.n_inliers == 6
    assert np.array_equal(a.T_camera_object, b.T_camera_object)
    assert "6 of 8 points agree" in a.message and not a.flagged
    # a clean image takes a single hypothesis (every point agrees with the first minimal set)
    r = posit_ransac_solve(P_O, image_features(CAM, T, P_O), CAM)
    assert r.hypotheses <= 3 and r.n_inliers == 8
