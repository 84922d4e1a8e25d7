"""Pose helpers: the paper's eq. (1) matrix, round trips, and theta*u against OpenCV's Rodrigues."""

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crs_common import se3 as tf

RNG = np.random.default_rng(7)


def paper_rotation(phi: float, alpha: float, psi: float) -> np.ndarray:
    """Eq. (1) of the paper, entry by entry."""
    c, s = np.cos, np.sin
    return np.array(
        [
            [
                c(phi) * c(alpha),
                c(phi) * s(alpha) * s(psi) - s(phi) * c(psi),
                c(phi) * s(alpha) * c(psi) + s(phi) * s(psi),
            ],
            [
                s(phi) * c(alpha),
                s(phi) * s(alpha) * s(psi) + c(phi) * c(psi),
                s(phi) * s(alpha) * c(psi) - c(phi) * s(psi),
            ],
            [-s(alpha), c(alpha) * s(psi), c(alpha) * c(psi)],
        ]
    )


def random_pose() -> np.ndarray:
    return np.concatenate(
        [RNG.uniform(-1, 1, 3), RNG.uniform(-np.pi, np.pi), RNG.uniform(-1.5, 1.5), RNG.uniform(-np.pi, np.pi)],
        axis=None,
    )


def test_pose_to_T_uses_the_papers_zyx_euler_matrix():
    for _ in range(50):
        w = random_pose()
        T = tf.euler_to_T(w)
        np.testing.assert_allclose(T[:3, :3], paper_rotation(*w[3:]), atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], w[:3])


def test_pose_round_trip_away_from_the_euler_singularity():
    for _ in range(50):
        w = random_pose()
        np.testing.assert_allclose(tf.T_to_euler(tf.euler_to_T(w)), w, atol=1e-10)


def test_inverse_composes_to_identity():
    for _ in range(20):
        T_a_b = tf.euler_to_T(random_pose())
        np.testing.assert_allclose(tf.inverse(T_a_b) @ T_a_b, np.eye(4), atol=1e-12)
        np.testing.assert_allclose(T_a_b @ tf.inverse(T_a_b), np.eye(4), atol=1e-12)


def test_thetau_matches_opencv_rodrigues_and_round_trips():
    for _ in range(50):
        T = tf.euler_to_T(random_pose())
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        np.testing.assert_allclose(tf.thetau(T[:3, :3]), rvec.ravel(), atol=1e-9)
        np.testing.assert_allclose(tf.tu_to_T(tf.T_to_tu(T)), T, atol=1e-12)
        assert np.linalg.norm(tf.thetau(T[:3, :3])) <= np.pi + 1e-12


def test_quaternion_round_trip():
    T = tf.euler_to_T(random_pose())
    q = tf.quaternion_xyzw(T)
    np.testing.assert_allclose(tf.T_from_position_quaternion(T[:3, 3], 3.0 * q), T, atol=1e-12)
    with pytest.raises(tf.TransformError, match="non-zero quaternion"):
        tf.T_from_position_quaternion([0, 0, 0], [0, 0, 0, 0])


def test_project_to_so3_returns_the_nearest_rotation():
    R = tf.euler_to_T(random_pose())[:3, :3]
    noisy = R + 1e-3 * RNG.standard_normal((3, 3))
    P = tf.project_to_so3(noisy)
    np.testing.assert_allclose(P.T @ P, np.eye(3), atol=1e-12)
    assert np.linalg.det(P) == pytest.approx(1.0)
    assert np.linalg.norm(P - R) < 3e-3
    reflected = np.diag([1.0, 1.0, -1.0])
    assert np.linalg.det(tf.project_to_so3(reflected)) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("T", "match"),
    [
        (np.eye(3), r"expected shape \(4, 4\), got \(3, 3\)"),
        (np.diag([1.0, 1.0, -1.0, 1.0]), "det"),
        (np.diag([2.0, 1.0, 1.0, 1.0]), "orthonormal"),
        (np.full((4, 4), np.nan), "finite"),
    ],
)
def test_check_transform_rejects_non_rigid_matrices(T, match):
    with pytest.raises(tf.TransformError, match=match):
        tf.check_transform(T)


# -- the closed forms for hot paths, against the libraries ----------------------------------------


def _random_angles(n: int) -> np.ndarray:
    return np.column_stack([RNG.uniform(-np.pi, np.pi, n), RNG.uniform(-1.5, 1.5, n), RNG.uniform(-np.pi, np.pi, n)])


def test_rotation_zyx_is_scipys_intrinsic_zyx_and_euler_zyx_inverts_it():
    for angles in _random_angles(50):
        R = tf.rotation_zyx(*angles)
        assert np.abs(R - Rotation.from_euler("ZYX", angles).as_matrix()).max() < 1e-14
        assert np.allclose(tf.euler_zyx(R), Rotation.from_matrix(R).as_euler("ZYX"), atol=1e-10)
        assert np.allclose(tf.euler_zyx(R), angles, atol=1e-10)


def test_euler_rate_matrix_maps_angle_rates_to_the_angular_velocity_by_finite_differences():
    h = 1e-6
    for phi, alpha, psi in _random_angles(10):
        E = tf.euler_rate_matrix(phi, alpha)
        R = Rotation.from_euler("ZYX", [phi, alpha, psi])
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            # w with R(theta + h e_k) = exp([w]x) R(theta): the angular velocity in the parent frame
            w = (Rotation.from_euler("ZYX", np.array([phi, alpha, psi]) + d) * R.inv()).as_rotvec() / h
            assert np.allclose(E[:, k], w, atol=1e-5)


def test_rotvec_to_matrix_is_rodrigues_of_opencv_and_scipy_also_for_tiny_angles():
    for scale in (1e-12, 1e-9, 1e-4, 1.0, 3.0):
        w = RNG.normal(size=3)
        w *= scale / np.linalg.norm(w)
        R = tf.rotvec_to_matrix(w)
        assert np.abs(R - cv2.Rodrigues(w)[0]).max() < 1e-13
        assert np.abs(R - Rotation.from_rotvec(w).as_matrix()).max() < 1e-13
        assert np.abs(tf.skew(w) @ np.array([1.0, -2.0, 0.5]) - np.cross(w, [1.0, -2.0, 0.5])).max() < 1e-15


def test_rotation_angle_between_is_the_relative_rotation_angle_down_to_tiny_angles():
    for scale in (1e-10, 1e-6, 1e-2, 1.0, 3.1):
        Ra = Rotation.random(random_state=RNG)
        w = RNG.normal(size=3)
        w *= scale / np.linalg.norm(w)
        Rb = Rotation.from_rotvec(w) * Ra
        angle = tf.rotation_angle_between(Rb.as_matrix(), Ra.as_matrix())
        assert angle == pytest.approx(scale, rel=1e-6)
        assert angle == pytest.approx(np.linalg.norm((Ra.inv() * Rb).as_rotvec()), rel=1e-6, abs=1e-15)


def test_make_T_unchecked_is_the_checked_transform_and_wrap_angle_lands_in_minus_pi_to_pi():
    R, t = Rotation.random(random_state=RNG).as_matrix(), RNG.normal(size=3)
    assert np.array_equal(tf.make_T(R, t, check=False), tf.make_T(R, t))
    a = np.array([-7.0, -np.pi, 0.0, np.pi, 7.0])
    wrapped = tf.wrap_angle(a)
    assert np.all((wrapped >= -np.pi) & (wrapped < np.pi))
    assert np.allclose(np.exp(1j * wrapped), np.exp(1j * a))
    assert tf.wrap_angle(7.0) == pytest.approx(7.0 - 2 * np.pi)
