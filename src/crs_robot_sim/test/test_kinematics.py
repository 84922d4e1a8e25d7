"""Kinematics of the CRS Catalyst-5T: hand-checked poses, the Jacobian against finite differences, limits."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crs_common.validation import CrsValueError
from crs_robot_sim import kinematics as kin

RNG = np.random.default_rng(20261213)


def random_configurations(n: int) -> np.ndarray:
    lo, hi = kin.JOINT_LIMITS[:, 0], kin.JOINT_LIMITS[:, 1]
    return lo + RNG.random((n, 5)) * (hi - lo)


def test_zero_configuration_is_the_straight_arm():
    # Worked by hand from Table 1: the arm lies along base x, the flange 0.0508 m above the elbow line.
    T = kin.forward_kinematics(np.zeros(5))
    np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], [0.508, 0.0, 0.254 + 0.0508], atol=1e-12)


def test_waist_quarter_turn_rotates_the_arm_about_base_z():
    T = kin.forward_kinematics([np.pi / 2, 0, 0, 0, 0])
    np.testing.assert_allclose(T[:3, 3], [0.0, 0.508, 0.3048], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-12)


def test_shoulder_quarter_turn_points_the_arm_up():
    # Joint 1 turns about z_1 = -y_base: the upper arm and forearm stand vertical and the flange axis
    # z_5 points along -x_base.
    T = kin.forward_kinematics([0, np.pi / 2, 0, 0, 0])
    np.testing.assert_allclose(T[:3, 3], [-0.0508, 0.0, 0.254 + 0.508], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], [-1.0, 0.0, 0.0], atol=1e-12)


def test_link_frames_chain_the_dh_transforms():
    q = random_configurations(1)[0]
    frames = kin.link_frames(q)
    assert frames.shape == (6, 4, 4)
    np.testing.assert_allclose(frames[0], np.eye(4))
    for i, (alpha, a, d) in enumerate(kin.DH_TABLE):
        np.testing.assert_allclose(frames[i + 1], frames[i] @ kin.dh_transform(q[i], d, a, alpha), atol=1e-14)
    np.testing.assert_allclose(frames[-1], kin.forward_kinematics(q))


def _numeric_jacobian(q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central differences of forward_kinematics: linear velocity of the origin and the angular velocity
    from the rotation increment (log map of R(q+h) R(q-h)^T / 2h), both in the base frame."""
    J = np.zeros((6, 5))
    for i in range(5):
        dq = np.zeros(5)
        dq[i] = h
        Tp, Tm = kin.forward_kinematics(q + dq), kin.forward_kinematics(q - dq)
        J[:3, i] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
        J[3:, i] = Rotation.from_matrix(Tp[:3, :3] @ Tm[:3, :3].T).as_rotvec() / (2 * h)
    return J


def test_jacobian_matches_finite_differences_at_random_configurations():
    for q in random_configurations(200):
        np.testing.assert_allclose(kin.jacobian(q), _numeric_jacobian(q), atol=1e-8)


def test_zero_configuration_is_singular_with_rank_four():
    m = kin.manipulability(np.zeros(5))
    assert m.rank == 4
    assert m.condition_number == np.inf
    assert m.sigma_min < 1e-12
    assert np.linalg.matrix_rank(kin.jacobian(np.zeros(5)), tol=1e-9) == 4


def test_condition_number_is_the_singular_value_ratio_away_from_singularities():
    for q in random_configurations(20):
        s = np.linalg.svd(kin.jacobian(q), compute_uv=False)
        m = kin.manipulability(q)
        if s[-1] > 1e-6:
            assert m.rank == 5
            assert kin.condition_number(q) == pytest.approx(s[0] / s[-1], rel=1e-12)
        assert m.sigma_min == pytest.approx(s[-1], abs=1e-15)


def test_joint_limits_match_table_one():
    assert kin.JOINT_LIMITS.shape == (5, 2)
    np.testing.assert_allclose(
        np.degrees(kin.JOINT_LIMITS), [[-180, 180], [0, 45], [0, 120], [-45, 45], [-75, 75]], atol=1e-12
    )


def test_limit_helpers_clamp_and_name_the_offending_joints():
    q = np.radians([10, 50, 60, -50, 0])  # shoulder and wrist pitch outside
    assert not kin.within_limits(q)
    clamped = kin.clamp_to_limits(q)
    assert kin.within_limits(clamped)
    np.testing.assert_allclose(np.degrees(clamped), [10, 45, 60, -45, 0])
    with pytest.raises(kin.JointLimitError, match=r"shoulder.*wrist_pitch"):
        kin.check_limits(q)
    np.testing.assert_array_equal(kin.check_limits(clamped), clamped)


@pytest.mark.parametrize(
    ("q", "match"),
    [
        (np.zeros(4), r"expected shape \(5,\), got \(4,\)"),
        (np.zeros((5, 1)), r"expected shape \(5,\), got \(5, 1\)"),
        ([0, 0, np.nan, 0, 0], "expected finite values, got NaN"),
        ([0, 0, np.inf, 0, 0], "expected finite values"),
        ("abc", "expected"),
    ],
)
def test_invalid_joint_vectors_raise_value_errors_saying_what_was_expected(q, match):
    for fn in (kin.forward_kinematics, kin.jacobian):
        with pytest.raises(kin.KinematicsError, match=match) as info:
            fn(q)
        assert isinstance(info.value, ValueError) and isinstance(info.value, CrsValueError)
