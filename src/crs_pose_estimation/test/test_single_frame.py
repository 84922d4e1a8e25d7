"""POSIT, refined POSIT and EPnP against OpenCV on seeded random poses, and their input checks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from crs_common.metrics import pose_error
from crs_common.se3 import make_T
from crs_common.validation import CrsValueError
from crs_pose_estimation import (
    BehindCameraError,
    ConvergenceError,
    DegenerateConfigurationError,
    EstimationError,
    NotEnoughPointsError,
    epnp,
    epnp_solve,
    posit,
    posit_refined,
    posit_refined_solve,
    posit_solve,
    refine_pose,
)
from crs_pose_estimation.evaluation import random_pose
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
P_O = np.array(CUBE_POINTS)
ESTIMATORS = {"posit": posit, "posit_refined": posit_refined, "epnp": epnp}


def cv_project(T: np.ndarray, P: np.ndarray = P_O) -> np.ndarray:
    """Independent projection: cv2.projectPoints with the camera's K, no distortion."""
    rvec, _ = cv2.Rodrigues(T[:3, :3])
    uv, _ = cv2.projectPoints(P, rvec, T[:3, 3], CAM.K, None)
    return uv.reshape(-1, 2)


def cv_solve(uv: np.ndarray, flag: int = cv2.SOLVEPNP_SQPNP) -> np.ndarray:
    ok, rvec, tvec = cv2.solvePnP(P_O, uv, CAM.K, None, flags=flag)
    assert ok
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return T


@pytest.fixture(scope="module")
def poses() -> list[np.ndarray]:
    rng = np.random.default_rng(20261213)
    return [random_pose(rng, CAM) for _ in range(40)]


@pytest.mark.parametrize("name", ESTIMATORS)
def test_exact_features_recover_the_pose(name: str, poses: list[np.ndarray]) -> None:
    for T in poses:
        T_est = ESTIMATORS[name](P_O, cv_project(T), CAM)
        dt, dr = pose_error(T_est, T)
        assert dt < 1e-6 and dr < 1e-6, (name, dt, dr)
        assert np.allclose(T_est[:3, :3].T @ T_est[:3, :3], np.eye(3), atol=1e-12)
        assert np.linalg.det(T_est[:3, :3]) == pytest.approx(1.0, abs=1e-12)


def test_posit_reports_iterations_and_reprojection(poses: list[np.ndarray]) -> None:
    for T in poses[:10]:
        res = posit_solve(P_O, cv_project(T), CAM)
        assert res.converged and res.iterations >= 2 and res.eps_change < 1e-9
        assert res.n_points == 8 and res.reprojection_rms < 1e-5


def test_posit_plain_and_accelerated_iterations_reach_the_same_fixed_point(poses: list[np.ndarray]) -> None:
    rng = np.random.default_rng(3)
    for T in poses[:15]:
        uv = cv_project(T) + rng.normal(0, 1.0, (8, 2))
        a = posit_solve(P_O, uv, CAM, accelerate=True)
        b = posit_solve(P_O, uv, CAM, accelerate=False)
        assert np.abs(a.T_camera_object - b.T_camera_object).max() < 1e-6
        assert a.iterations <= b.iterations


def test_posit_first_iteration_is_the_scaled_orthographic_solution() -> None:
    """With one iteration (eps = 0), POSIT must fit SOP images (eq. (3)) exactly."""
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.array([0.3, -0.2, 0.4]))[0]
    T[:3, 3] = [0.03, -0.02, 0.7]
    uv = CAM.project_sop(P_O @ T[:3, :3].T + T[:3, 3], reference_depth=T[2, 3])
    res = posit_solve(P_O, uv, CAM, max_iterations=1, raise_on_failure=False)
    dt, dr = pose_error(res.T_camera_object, T)
    assert res.iterations == 1 and dt < 1e-9 and dr < 1e-9


def test_noisy_refined_posit_matches_opencv_maximum_likelihood(poses: list[np.ndarray]) -> None:
    """Refined POSIT minimises the reprojection error: its cost is never above OpenCV's LM result."""
    rng = np.random.default_rng(11)
    for T in poses:
        uv = cv_project(T) + rng.normal(0, 1.0, (8, 2))
        ours = posit_refined_solve(P_O, uv, CAM)
        T_cv = cv_solve(uv, cv2.SOLVEPNP_SQPNP)
        ok, rvec, tvec = cv2.solvePnP(
            P_O, uv, CAM.K, None, cv2.Rodrigues(T_cv[:3, :3])[0], T_cv[:3, 3].copy(), True, cv2.SOLVEPNP_ITERATIVE
        )
        assert ok
        uv_cv = cv2.projectPoints(P_O, rvec, tvec, CAM.K, None)[0].reshape(-1, 2)
        rms_cv = float(np.sqrt(np.mean(np.sum((uv_cv - uv) ** 2, axis=1))))
        assert ours.reprojection_rms <= rms_cv + 1e-9
        T_ref = np.eye(4)
        T_ref[:3, :3], T_ref[:3, 3] = cv2.Rodrigues(rvec)[0], tvec.ravel()
        dt, dr = pose_error(ours.T_camera_object, T_ref)
        assert dt < 1e-4 and dr < 1e-4  # OpenCV's LM stops on its own (looser) criteria


def test_noisy_posit_and_epnp_stay_close_to_opencv(poses: list[np.ndarray]) -> None:
    rng = np.random.default_rng(12)
    for T in poses:
        uv = cv_project(T) + rng.normal(0, 0.5, (8, 2))
        T_ref = cv_solve(uv)
        for fn in (posit, epnp):
            dt, dr = pose_error(fn(P_O, uv, CAM), T_ref)
            assert dt < 0.03 * T[2, 3] and dr < np.radians(3.0)


def test_nan_rows_are_skipped_and_subsets_work(poses: list[np.ndarray]) -> None:
    rng = np.random.default_rng(5)
    for T in poses[:10]:
        uv = cv_project(T)
        hidden = rng.choice(8, size=3, replace=False)  # 5 of the cube's 8 vertices stay: not coplanar
        uv[hidden] = np.nan
        for name, fn in ESTIMATORS.items():
            dt, dr = pose_error(fn(P_O, uv, CAM), T)
            assert dt < 1e-6 and dr < 1e-6, name


def test_errors_are_value_errors_of_this_package() -> None:
    assert issubclass(EstimationError, CrsValueError) and issubclass(EstimationError, ValueError)
    for cls in (NotEnoughPointsError, DegenerateConfigurationError, ConvergenceError, BehindCameraError):
        assert issubclass(cls, EstimationError)


@pytest.mark.parametrize("name", ESTIMATORS)
def test_fewer_than_four_points_is_refused_with_the_counts(name: str, poses: list[np.ndarray]) -> None:
    uv = cv_project(poses[0])
    uv[3:] = np.nan
    with pytest.raises(NotEnoughPointsError, match="expected at least 4 usable image points, got 3"):
        ESTIMATORS[name](P_O, uv, CAM)


@pytest.mark.parametrize("name", ESTIMATORS)
def test_malformed_input_is_refused(name: str, poses: list[np.ndarray]) -> None:
    fn = ESTIMATORS[name]
    uv = cv_project(poses[0])
    with pytest.raises(EstimationError, match=r"expected shape \(8, 2\)"):
        fn(P_O, uv[:7], CAM)
    bad = uv.copy()
    bad[2, 0] = np.inf
    with pytest.raises(EstimationError, match="infinity in row"):
        fn(P_O, bad, CAM)
    bad = uv.copy()
    bad[4, 1] = np.nan
    with pytest.raises(EstimationError, match="one NaN coordinate in row"):
        fn(P_O, bad, CAM)
    with pytest.raises(EstimationError, match="object points"):
        fn(np.full((8, 3), np.nan), uv, CAM)
    with pytest.raises(EstimationError):
        fn(P_O, "not pixels", CAM)


def test_coplanar_points_are_refused_by_posit_but_not_epnp() -> None:
    T = np.eye(4)
    T[:3, 3] = [0.02, 0.01, 0.6]
    T[:3, :3] = cv2.Rodrigues(np.array([0.2, 0.3, 0.1]))[0]
    uv = cv_project(T)
    uv[4:] = np.nan  # the four vertices of the z = -0.05 face: coplanar
    with pytest.raises(DegenerateConfigurationError, match="non-coplanar"):
        posit(P_O, uv, CAM)
    with pytest.raises(DegenerateConfigurationError):
        posit_refined(P_O, uv, CAM)
    dt, dr = pose_error(epnp(P_O, uv, CAM), T)  # EPnP handles planar targets
    assert dt < 1e-6 and dr < 1e-6


def test_collinear_points_are_refused_by_epnp() -> None:
    P = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]])
    uv = CAM.project(P + np.array([0.0, 0.0, 0.5]))
    with pytest.raises(DegenerateConfigurationError, match="one line"):
        epnp(P, uv, CAM)
    # the check is remembered for the last good object only: a good model between two calls changes nothing
    T = make_T(np.eye(3), [0.0, 0.0, 0.6])
    assert pose_error(epnp(P_O, CAM.project(P_O @ T[:3, :3].T + T[:3, 3]), CAM), T)[0] < 1e-6
    with pytest.raises(DegenerateConfigurationError, match="one line"):
        epnp(P, uv, CAM)


def test_epnp_rms_is_the_reprojection_by_opencv() -> None:
    rng = np.random.default_rng(8)
    for _ in range(20):
        T = random_pose(rng, CAM)
        uv = image_features(CAM, T, P_O, pixel_noise=2.0, rng=rng)
        r = epnp_solve(P_O, uv, CAM)
        rvec, _ = cv2.Rodrigues(r.T_camera_object[:3, :3])
        proj, _ = cv2.projectPoints(P_O, rvec, r.T_camera_object[:3, 3], CAM.K, None)
        res = proj.reshape(-1, 2) - uv
        assert r.reprojection_rms == pytest.approx(math.sqrt(np.mean(np.sum(res**2, axis=1))), rel=1e-9)
        assert r.n_points == 8


def test_mirrored_scene_never_yields_a_pose_behind_the_camera() -> None:
    """Images of a point-reflected scene: a solver finds a pose in front of the camera or raises."""
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.6]
    P_c = P_O @ T[:3, :3].T + T[:3, 3]
    mirrored = P_c * np.array([-1.0, -1.0, 1.0])  # same pixels as the points at -z, reflected through the origin
    uv = CAM.project(mirrored)
    # the pose that explains uv with P_c behind: solvers must either find the true in-front pose or refuse
    for fn in ESTIMATORS.values():
        try:
            T_est = fn(P_O, uv, CAM)
        except (BehindCameraError, DegenerateConfigurationError, ConvergenceError):
            continue
        assert ((P_O @ T_est[:3, :3].T + T_est[:3, 3])[:, 2] > 0).all()


def test_refinement_from_a_pose_behind_the_camera_is_refused(poses: list[np.ndarray]) -> None:
    T_bad = poses[0].copy()
    T_bad[2, 3] = -T_bad[2, 3]
    with pytest.raises(BehindCameraError):
        refine_pose(P_O, cv_project(poses[0]), CAM, T_bad)


def test_posit_non_convergence_is_reported(poses: list[np.ndarray]) -> None:
    T = poses[0]
    with pytest.raises(ConvergenceError, match="within 2 iterations"):
        posit(P_O, cv_project(T), CAM, max_iterations=2, tolerance=1e-15)
    res = posit_solve(P_O, cv_project(T), CAM, max_iterations=2, tolerance=1e-15, raise_on_failure=False)
    assert not res.converged and res.iterations == 2
