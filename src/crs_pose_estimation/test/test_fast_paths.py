"""The fast paths of POSIT and the EKF against plain, textbook references written out here (no shared shortcuts).

POSIT's loop runs on plain floats with cached per-model matrices and a stop test that only computes the
per-point maximum near the tolerance; the EKF builds its Jacobian in one product and solves with LAPACK
directly. These tests pin them to straightforward implementations of the same equations: the same
iterations and the same poses (to rounding), the same filter states, covariances and NIS.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from scipy.stats import chi2

from crs_common.se3 import euler_rate_matrix, euler_zyx, project_to_so3, rotation_zyx
from crs_pose_estimation import PoseEKF, posit, posit_solve
from crs_pose_estimation.ekf import DEFAULT_GATE_PROBABILITY, EQ15_FROM_INTERNAL
from crs_pose_estimation.errors import BehindCameraError
from crs_pose_estimation.evaluation import random_pose, random_smooth_trajectory
from crs_pose_estimation.geometry import orthonormal_rows, pose_jacobian
from crs_pose_estimation.posit import _object_model
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import image_features

CAM = PinholeCamera()
P_O = np.array(CUBE_POINTS)


# -- POSIT ----------------------------------------------------------------------------------------


def reference_posit(
    P: np.ndarray, uv: np.ndarray, tolerance: float = 1e-9, max_iterations: int = 200, accelerate: bool = True
) -> tuple[np.ndarray, int, float, bool]:
    """Eqs. (8)-(14) as written: two least-squares solves per iteration, numpy vectors, SVD projection.

    The acceleration is the documented Anderson mixing (type II, depth 2) of ``w = k / Z0``, its least squares
    by ``np.linalg.lstsq`` over the columns ``g - g_(n-1)``, ``g - g_(n-2)`` (only the first when the second is
    within 1e-10 of its span, as documented); returns ``(T_camera_object, iterations, eps_change, converged)``.
    """
    u0, v0 = CAM.principal_point
    x, y = (uv[:, 0] - u0) / CAM.fx, (uv[:, 1] - v0) / CAM.fy
    A = np.column_stack([P, np.ones(len(P))])
    w = np.zeros(3)
    history: list[tuple[np.ndarray, np.ndarray]] = []  # the last two (F, g), newest last
    for iteration in range(1, max_iterations + 1):
        eps = P @ w
        sol_i = np.linalg.lstsq(A, x * (1.0 + eps), rcond=None)[0]  # [I; x0], eq. (10)
        sol_j = np.linalg.lstsq(A, y * (1.0 + eps), rcond=None)[0]  # [J; y0], eq. (11)
        s1, s2 = np.linalg.norm(sol_i[:3]), np.linalg.norm(sol_j[:3])  # eq. (13)
        i, j = sol_i[:3] / s1, sol_j[:3] / s2
        k = np.cross(i, j)
        z0 = 2.0 / (s1 + s2)
        F = k / np.linalg.norm(k) / z0  # the w of the new eps: eps_j = P_j . k / Z0 (eq. (12))
        g = F - w
        change = float(np.abs(P @ g).max())
        done = change < tolerance
        if done or iteration == max_iterations:
            R = project_to_so3(np.vstack([i, j, np.cross(i, j)]))
            T = np.eye(4)
            T[:3, :3] = R
            T[:3, 3] = z0 * np.array([sol_i[3], sol_j[3], 1.0])  # eq. (9)
            return T, iteration, change, done
        w_next = F
        if accelerate and history:
            dG = np.column_stack([g - g_old for _, g_old in reversed(history)])  # g - g_(n-1), g - g_(n-2)
            dF = np.column_stack([F - F_old for F_old, _ in reversed(history)])
            if dG.shape[1] == 2:
                d, c = dG[:, 0], dG[:, 1]
                if np.linalg.norm(d) == 0 or np.linalg.norm(c - (c @ d) / (d @ d) * d) <= 1e-10 * np.linalg.norm(c):
                    dG, dF = dG[:, :1], dF[:, :1]  # the second column adds nothing: depth 1
            if np.linalg.norm(dG[:, 0]) > 0:
                gamma = np.linalg.lstsq(dG, g, rcond=None)[0]
                w_next = F - dF @ gamma
        history = [*history[-1:], (F, g)]
        w = w_next
    raise AssertionError("unreachable")


def noisy_images(n: int, seed: int, sigma: float, P: np.ndarray = P_O) -> list[np.ndarray]:
    """n images of P with every point in view, from random poses (uniform rotation, 0.3-1.0 m)."""
    rng = np.random.default_rng(seed)
    images: list[np.ndarray] = []
    while len(images) < n:
        uv = image_features(CAM, random_pose(rng, CAM), P, pixel_noise=sigma, rng=rng)
        if not np.isnan(uv).any():
            images.append(uv)
    return images


def assert_same_posit(
    P: np.ndarray, uv: np.ndarray, tolerance: float = 1e-9, max_iterations: int = 200, accelerate: bool = True
) -> int:
    """Fast POSIT vs :func:`reference_posit`; 1 when a stop decision tipped by one iteration, else 0."""
    fast = posit_solve(
        P, uv, CAM, tolerance=tolerance, max_iterations=max_iterations, accelerate=accelerate, raise_on_failure=False
    )
    visible = ~np.isnan(uv[:, 0])
    T_ref, its, change, converged = reference_posit(P[visible], uv[visible], tolerance, max_iterations, accelerate)
    assert fast.converged == converged and fast.n_points == int(visible.sum())
    if fast.iterations == its:
        assert np.abs(fast.T_camera_object - T_ref).max() < 1e-10
        assert fast.eps_change == pytest.approx(change, rel=1e-3, abs=2e-14)  # rounding floor of eps
        return 0
    # A stop decision that rounding tips the other way, one iteration apart: both poses pass the test.
    assert abs(fast.iterations - its) == 1 and converged
    assert np.abs(fast.T_camera_object - T_ref).max() < 1e-7
    return 1


@pytest.mark.parametrize("accelerate", [True, False])
@pytest.mark.parametrize("sigma", [0.0, 1.0, 3.0])
def test_posit_follows_the_textbook_iteration(accelerate: bool, sigma: float) -> None:
    rng = np.random.default_rng(int(sigma * 10) + accelerate)
    tipped = 0
    for k, uv in enumerate(noisy_images(40, 100 + int(sigma), sigma)):
        if k % 4 == 1:
            uv[rng.choice(8, size=3, replace=False)] = np.nan  # 5 of the 8 corners: not coplanar
        tipped += assert_same_posit(P_O, uv, accelerate=accelerate)
    assert tipped <= 2


def test_posit_fast_path_on_other_models_and_caps() -> None:
    """A non-cube model far from its origin (loose norm bounds), a second model with the same mask, an early cap."""
    rng = np.random.default_rng(8)
    far = rng.uniform(-0.03, 0.03, (6, 3)) + np.array([0.05, 0.0, 0.1])  # origin 0.11 m off the points
    small = P_O * 0.5
    for P in (far, small, P_O, far):  # alternate: each model keeps its own cached constants
        for uv in noisy_images(6, 7, 0.5, P):
            assert_same_posit(P, uv)
            assert_same_posit(P, uv, max_iterations=3)
            assert_same_posit(P, uv, tolerance=1e-13)


def test_posit_hot_path_equals_the_validated_path() -> None:
    """Float64 arrays of a cached model skip the checks; lists (checked by prepare) give the same result bit for bit,
    and a bad image still fails on the hot path's fall-back."""
    for uv in noisy_images(20, 5, 1.0):
        fast = posit_solve(P_O, uv, CAM)
        checked = posit_solve(P_O.tolist(), uv.tolist(), CAM)
        assert np.array_equal(fast.T_camera_object, checked.T_camera_object)
        assert (fast.iterations, fast.eps_change, fast.reprojection_rms) == (
            checked.iterations, checked.eps_change, checked.reprojection_rms,
        )  # fmt: skip
        # the reprojection RMS (computed in pixels) is eq. (2) of the returned pose
        P_c = P_O @ fast.T_camera_object[:3, :3].T + fast.T_camera_object[:3, 3]
        res = CAM.project(P_c) - uv
        assert fast.reprojection_rms == pytest.approx(math.sqrt(np.mean(np.sum(res**2, axis=1))), rel=1e-9)
    bad = uv.copy()
    bad[1, 1] = math.inf
    with pytest.raises(ValueError, match="infinity"):
        posit_solve(P_O, bad, CAM)


def test_posit_camera_constants_follow_the_camera() -> None:
    """The hot path reuses the last call's camera constants only for the same camera object with the same field
    objects: another camera (``dataclasses.replace``), or a field replaced in place, gives a fresh solve's pose."""
    uv = noisy_images(1, 9, 0.5)[0]
    other = dataclasses.replace(CAM, principal_point=(650.0, 500.0))
    poses = {}
    for cam in (CAM, other, CAM, other, other):
        checked = posit_solve(P_O.tolist(), uv.tolist(), cam).T_camera_object  # the checked path, by value
        hot = posit(P_O, uv, cam)
        assert np.array_equal(hot, checked)
        poses[id(cam)] = hot
    assert np.abs(poses[id(CAM)] - poses[id(other)]).max() > 1e-3  # the principal point matters
    mutable = PinholeCamera()
    assert np.array_equal(posit(P_O, uv, mutable), poses[id(CAM)])
    object.__setattr__(mutable, "principal_point", (650.0, 500.0))  # a frozen dataclass changed behind its back
    assert np.array_equal(posit(P_O, uv, mutable), poses[id(other)])
    object.__setattr__(mutable, "focal_length", 0.0066)
    assert np.array_equal(posit(P_O, uv, mutable), posit_solve(P_O.tolist(), uv, mutable).T_camera_object)
    assert not np.array_equal(posit(P_O, uv, mutable), poses[id(other)])


def test_posit_without_diagnostics_is_the_same_solve_with_every_check() -> None:
    """``diagnostics=False`` (what :func:`posit` and RANSAC's hypotheses use): the same pose, iterations and
    convergence bit for bit, NaN for what is only reported; the depth check and the convergence check still raise."""
    for k, uv in enumerate(noisy_images(60, 11, 1.0)):
        if k % 3 == 1:
            uv[[0, 5, 6]] = np.nan  # a visible subset: the checked path
        full = posit_solve(P_O, uv, CAM)
        lean = posit_solve(P_O, uv, CAM, diagnostics=False)
        assert np.array_equal(lean.T_camera_object, full.T_camera_object)
        assert np.array_equal(posit(P_O, uv, CAM), full.T_camera_object)
        assert (lean.iterations, lean.n_points, lean.converged) == (full.iterations, full.n_points, full.converged)
        assert math.isnan(lean.reprojection_rms) and math.isnan(lean.eps_change)
        capped = posit_solve(P_O, uv, CAM, max_iterations=2, tolerance=1e-15, raise_on_failure=False, diagnostics=False)
        assert not capped.converged and capped.eps_change > 1e-15  # not converged: its change is reported
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.6]
    uv = CAM.project(P_O @ T[:3, :3].T + T[:3, 3])  # the near face at 0.55 m, the far one at 0.65 m
    near_limit = PinholeCamera(min_depth=0.6)  # the same intrinsics; the near face counts as behind the camera
    messages = []
    for diagnostics in (True, False):
        with pytest.raises(BehindCameraError, match="in front of the camera") as info:
            posit_solve(P_O, uv, near_limit, diagnostics=diagnostics)
        messages.append(str(info.value))
    assert messages[0] == messages[1]
    with pytest.raises(ValueError, match="within 2 iterations"):
        posit(P_O, noisy_images(1, 3, 0.0)[0], CAM, max_iterations=2, tolerance=1e-15)


def test_stop_test_bounds_hold_for_every_direction() -> None:
    """``lower |g| <= max_j |P_j . g| <= upper |g|``, the premise of skipping the per-point maximum."""
    rng = np.random.default_rng(4)
    for P in (P_O, rng.normal(size=(5, 3)), rng.uniform(-0.01, 0.01, (7, 3)) + np.array([1.0, -2.0, 0.5])):
        model = _object_model(P, np.ones(len(P), dtype=bool))
        assert 0.0 <= model.lower <= model.upper
        _, _, Vt = np.linalg.svd(P)
        directions = np.vstack([rng.normal(size=(500, 3)), Vt, -Vt, P])
        for g in directions * rng.uniform(1e-12, 1.0, (len(directions), 1)):
            exact = np.abs(P @ g).max()
            norm = np.linalg.norm(g)
            assert model.lower * norm <= exact <= model.upper * norm
        assert not model.G.flags.writeable and not model.P_h.flags.writeable


def test_orthonormal_rows_is_the_svd_projection() -> None:
    rng = np.random.default_rng(6)
    for _ in range(50):
        i, j = rng.normal(size=3), rng.normal(size=3)
        i, j = i / np.linalg.norm(i), j / np.linalg.norm(j)
        R = orthonormal_rows(tuple(i), tuple(j))
        assert np.abs(R - project_to_so3(np.vstack([i, j, np.cross(i, j)]))).max() < 1e-12


# -- EKF ------------------------------------------------------------------------------------------


def _dE(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """dE/dphi and dE/dalpha of the ZYX rate matrix E (3,3), written out."""
    cf, sf, ca, sa = math.cos(theta[0]), math.sin(theta[0]), math.cos(theta[1]), math.sin(theta[1])
    d_phi = np.array([[0.0, -cf, -sf * ca], [0.0, -sf, cf * ca], [0.0, 0.0, 0.0]])
    d_alpha = np.array([[0.0, 0.0, -cf * sa], [0.0, 0.0, -sf * sa], [0.0, 0.0, -ca]])
    return d_phi, d_alpha


def reference_chart_change(x: np.ndarray, theta_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The state (internal order) in a chart whose angles are theta_b, and the (12,12) Jacobian of the map.

    Same rotation and camera-frame angular velocity ``E(theta) rate``: ``D = E_b^-1 E_a`` (np.linalg.inv),
    ``L = E_b^-1 (M_a - M_b D)`` with ``M = [dE/dphi rate, dE/dalpha rate, 0]``.
    """
    theta_a, rate_a = x[3:6], x[9:12]
    E_a = euler_rate_matrix(theta_a[0], theta_a[1])
    E_b_inv = np.linalg.inv(euler_rate_matrix(theta_b[0], theta_b[1]))
    D = E_b_inv @ E_a
    rate_b = D @ rate_a
    da, db = _dE(theta_a), _dE(theta_b)
    M_a = np.column_stack([da[0] @ rate_a, da[1] @ rate_a, np.zeros(3)])
    M_b = np.column_stack([db[0] @ rate_b, db[1] @ rate_b, np.zeros(3)])
    J = np.eye(12)
    J[3:6, 3:6] = J[9:12, 9:12] = D
    J[9:12, 3:6] = E_b_inv @ (M_a - M_b @ D)
    y = x.copy()
    y[3:6], y[9:12] = theta_b, rate_b
    return y, J


class ReferenceEKF:
    """Eqs. (15)-(23) with explicit matrices: A, Q, the (2m,12) H from the geometry helpers, S^-1, Joseph form.

    In the filter's local chart ``R = R(theta_c) R_ref``: H is the camera-frame (left) pose Jacobian times
    ``E(theta_c)``; the chart is re-centred (``R_ref <- R(theta_c) R_ref``) when ``max|theta_c|`` exceeds the
    filter's threshold, through :func:`reference_chart_change`.
    """

    def __init__(self, f: PoseEKF) -> None:
        self.f = f
        self.gated = 0  # points left out by the per-point gate
        inv = np.argsort(EQ15_FROM_INTERNAL)
        self.x = f.chart_state[inv]  # back to [pose; rates]
        self.P = f.chart_covariance[np.ix_(inv, inv)]
        self.R_ref = f.R_ref
        self.stamp = f.stamp

    def rotation(self) -> np.ndarray:
        return rotation_zyx(*self.x[3:6]) @ self.R_ref

    def global_state(self) -> tuple[np.ndarray, np.ndarray]:
        """State and covariance over the global ZYX angles of the rotation (internal order)."""
        theta_g = np.array(euler_zyx(self.rotation()))
        y, J = reference_chart_change(self.x, theta_g)
        return y, J @ self.P @ J.T

    def recentre_if_needed(self) -> None:
        if np.abs(self.x[3:6]).max() > self.f.recentre_threshold:
            R_new = self.rotation()
            self.x, J = reference_chart_change(self.x, np.zeros(3))
            self.P = J @ self.P @ J.T
            self.R_ref = R_new

    def update(self, uv: np.ndarray, stamp: float) -> tuple[float, bool]:
        f, dt = self.f, stamp - self.stamp
        A = np.kron(np.array([[1.0, dt], [0.0, 1.0]]), np.eye(6))
        if f.discrete_process_noise is None:
            psd = np.diag([f.translation_accel_psd] * 3 + [f.rotation_accel_psd] * 3)
            Q = np.kron(np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]]), psd)
        else:
            Q = f.discrete_process_noise * np.eye(12)
        x, P = A @ self.x, A @ self.P @ A.T + Q
        visible = ~np.isnan(uv[:, 0])
        R = rotation_zyx(*x[3:6]) @ self.R_ref
        P_c = f.object_points[visible] @ R.T + x[:3]
        J = pose_jacobian(P_c, CAM, t=x[:3])
        H = np.zeros((2 * len(P_c), 12))
        H[:, :3] = J[:, :3]
        H[:, 3:6] = J[:, 3:] @ euler_rate_matrix(x[3], x[4])
        nu = uv[visible].ravel() - CAM.project(P_c).ravel()
        Rm = f.pixel_sigma**2 * np.eye(len(nu))
        S = H @ P @ H.T + Rm
        if f.point_gate_probability is not None:  # per-point chi-square (2 dof) gate on each point's innovation
            gate = chi2.ppf(f.point_gate_probability, 2)
            keep = np.array([
                nu[2 * j : 2 * j + 2] @ np.linalg.inv(S[2 * j : 2 * j + 2, 2 * j : 2 * j + 2]) @ nu[2 * j : 2 * j + 2]
                <= gate for j in range(len(nu) // 2)
            ])  # fmt: skip
            self.gated += int((~keep).sum())
            if keep.sum() < f.min_points:  # too few points agree: the frame is rejected
                self.stamp = stamp
                self.x, self.P = x, P
                self.recentre_if_needed()
                return math.inf, True
            rows = np.repeat(keep, 2)
            nu, H, S, Rm = nu[rows], H[rows], S[np.ix_(rows, rows)], Rm[np.ix_(rows, rows)]
        S_inv = np.linalg.inv(S)
        nis = float(nu @ S_inv @ nu)
        self.stamp = stamp
        if nis > chi2.ppf(DEFAULT_GATE_PROBABILITY, len(nu)):
            self.x, self.P = x, P
            self.recentre_if_needed()
            return nis, True
        K = P @ H.T @ S_inv
        x = x + K @ nu
        x[3:6] = (x[3:6] + math.pi) % (2.0 * math.pi) - math.pi
        IKH = np.eye(12) - K @ H
        self.x, self.P = x, IKH @ P @ IKH.T + K @ Rm @ K.T
        self.recentre_if_needed()
        return nis, False


@pytest.mark.parametrize("threshold", [0.0, 0.3])
@pytest.mark.parametrize("tuning", ["default", "paper"])
def test_ekf_update_equals_the_textbook_filter(tuning: str, threshold: float) -> None:
    rng = np.random.default_rng(12 if tuning == "default" else 13)
    rejected = recentres = gated = 0
    for _ in range(3):
        traj = random_smooth_trajectory(rng, CAM)
        options = {"recentre_threshold": threshold}
        f = PoseEKF(CAM, P_O, **options) if tuning == "default" else PoseEKF.with_paper_tuning(CAM, P_O, **options)
        f.reset(traj.T_camera_object[0], 0.0)
        ref = ReferenceEKF(f)
        stamps = traj.stamps + rng.uniform(-0.005, 0.005, len(traj.stamps))  # variable dt
        stamps[0] = 0.0
        order = EQ15_FROM_INTERNAL
        for k in range(1, len(stamps)):
            uv = image_features(CAM, traj.T_camera_object[k], P_O, pixel_noise=1.0, rng=rng)
            if k % 3 == 0:
                uv[rng.choice(8, size=rng.integers(1, 6), replace=False)] = np.nan
            if k % 40 == 0:
                uv[np.flatnonzero(~np.isnan(uv[:, 0]))[0]] += 400.0  # a gross outlier: gated
            T = f.update(uv, float(stamps[k]))
            gated_before = ref.gated
            nis, was_rejected = ref.update(uv, float(stamps[k]))
            rejected += was_rejected
            assert f.rejected == was_rejected and f.gated_points == ref.gated - gated_before
            assert f.nis == pytest.approx(nis, rel=1e-8) or f.nis == nis == math.inf
            assert np.abs(f.R_ref - ref.R_ref).max() < 1e-9
            assert np.abs(f.chart_state - ref.x[order]).max() < 1e-9
            scale = np.abs(ref.P).max()
            assert np.abs(f.chart_covariance - ref.P[np.ix_(order, order)]).max() < 1e-9 * scale
            C = f.chart_covariance
            assert np.array_equal(C, C.T)
            assert np.abs(T[:3, :3] - ref.rotation()).max() < 1e-9
            # what callers see: the global ZYX angles of T_camera_object, their rates and covariance
            xg, Pg = ref.global_state()
            assert np.abs(f.state - xg[order]).max() < 1e-8
            assert euler_zyx(T[:3, :3]) == pytest.approx(tuple(xg[3:6]), abs=1e-8)
            assert np.abs(f.covariance - Pg[np.ix_(order, order)]).max() < 1e-8 * np.abs(Pg).max()
        recentres += f.recentres
        gated += ref.gated
    # the 400 px outliers are gated out point by point (the paper's r = 1000 px^2 hardly gates them)
    assert gated >= 3 or tuning == "paper"
    assert recentres > (500 if threshold == 0.0 else 0)


def test_measurement_jacobian_equals_the_geometry_route() -> None:
    """The one-product Jacobian equals pose_jacobian (left perturbation) times E(phi, alpha), and G is eq. (2)."""
    rng = np.random.default_rng(21)
    f = PoseEKF(CAM, P_O)
    for k in range(60):
        pose = np.concatenate([rng.uniform(-0.1, 0.1, 2), rng.uniform(0.3, 1.0, 1), rng.uniform(-3.1, 3.1, 3)])
        visible = rng.random(8) < 0.6 if k % 2 else np.ones(8, dtype=bool)
        if visible.sum() < 3:
            continue
        g, J = f.measurement_jacobian(pose, visible)
        P_c = P_O[visible] @ rotation_zyx(*pose[3:]).T + pose[:3]
        J_ref = pose_jacobian(P_c, CAM, t=pose[:3])
        J_ref[:, 3:] = J_ref[:, 3:] @ euler_rate_matrix(pose[3], pose[4])
        assert np.abs(J - J_ref).max() < 1e-12 * np.abs(J_ref).max()
        assert np.abs(g - CAM.project(P_c).ravel()).max() < 1e-10


def test_ekf_full_frame_fast_path_equals_the_validated_path() -> None:
    """A float64 (8, 2) frame with every point skips usable_mask; the same frames as lists (validated by
    usable_mask) give the same filter bit for bit, and bad frames still fail on the fast path's fall-back."""
    rng = np.random.default_rng(31)
    traj = random_smooth_trajectory(rng, CAM, duration=3.0)
    fast, checked = PoseEKF(CAM, P_O), PoseEKF(CAM, P_O)
    for f in (fast, checked):
        f.reset(traj.T_camera_object[0], 0.0)
    for k in range(1, len(traj.stamps)):
        uv = image_features(CAM, traj.T_camera_object[k], P_O, pixel_noise=1.0, rng=rng)
        T_fast = fast.update(uv, float(traj.stamps[k]))
        T_checked = checked.update(uv.tolist(), float(traj.stamps[k]))
        assert np.array_equal(T_fast, T_checked)
        assert np.array_equal(fast.chart_covariance, checked.chart_covariance) and fast.nis == checked.nis
        assert np.array_equal(fast.point_mask, checked.point_mask) and fast.point_mask.all()
    for value in (math.inf, -math.inf):  # the clear error, and no NumPy warning printed before it
        bad = uv.copy()
        bad[2, 0] = value
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            with pytest.raises(ValueError, match="infinity"):
                fast.update(bad, 100.0)
    strict = PoseEKF(CAM, P_O, min_points=9)  # more points than the cube has: every frame is too few
    strict.reset(traj.T_camera_object[0], 0.0)
    with pytest.raises(ValueError, match="9"):
        strict.update(uv, 1.0)
