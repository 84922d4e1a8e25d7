"""Pose helpers: the paper's eq. (1) matrix, round trips, and theta*u against OpenCV's Rodrigues."""

import cv2
import numpy as np
import pytest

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
        T = tf.pose_to_T(w)
        np.testing.assert_allclose(T[:3, :3], paper_rotation(*w[3:]), atol=1e-12)
        np.testing.assert_allclose(T[:3, 3], w[:3])


def test_pose_round_trip_away_from_the_euler_singularity():
    for _ in range(50):
        w = random_pose()
        np.testing.assert_allclose(tf.T_to_pose(tf.pose_to_T(w)), w, atol=1e-10)


def test_inverse_composes_to_identity():
    for _ in range(20):
        T_a_b = tf.pose_to_T(random_pose())
        np.testing.assert_allclose(tf.inverse(T_a_b) @ T_a_b, np.eye(4), atol=1e-12)
        np.testing.assert_allclose(T_a_b @ tf.inverse(T_a_b), np.eye(4), atol=1e-12)


def test_thetau_matches_opencv_rodrigues_and_round_trips():
    for _ in range(50):
        T = tf.pose_to_T(random_pose())
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        np.testing.assert_allclose(tf.thetau(T[:3, :3]), rvec.ravel(), atol=1e-9)
        np.testing.assert_allclose(tf.tu_to_T(tf.T_to_tu(T)), T, atol=1e-12)
        assert np.linalg.norm(tf.thetau(T[:3, :3])) <= np.pi + 1e-12


def test_quaternion_round_trip():
    T = tf.pose_to_T(random_pose())
    q = tf.quaternion_xyzw(T)
    np.testing.assert_allclose(tf.T_from_position_quaternion(T[:3, 3], 3.0 * q), T, atol=1e-12)
    with pytest.raises(tf.TransformError, match="non-zero quaternion"):
        tf.T_from_position_quaternion([0, 0, 0], [0, 0, 0, 0])


def test_project_to_so3_returns_the_nearest_rotation():
    R = tf.pose_to_T(random_pose())[:3, :3]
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
