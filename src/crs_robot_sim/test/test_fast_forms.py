"""The closed-form forward kinematics and Jacobian of Table 1 against the DH product and finite differences,
over many random configurations (inside the joint limits and anywhere)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from crs_robot_sim import kinematics as kin

RNG = np.random.default_rng(20261216)
N = 500


def configurations(n: int, wide: bool = False) -> np.ndarray:
    """n random configurations inside the joint limits (``wide``: anywhere in [-2 pi, 2 pi])."""
    if wide:
        return RNG.uniform(-2 * np.pi, 2 * np.pi, (n, 5))
    lo, hi = kin.JOINT_LIMITS[:, 0], kin.JOINT_LIMITS[:, 1]
    return lo + RNG.random((n, 5)) * (hi - lo)


@pytest.mark.parametrize("wide", [False, True])
def test_closed_form_kinematics_equals_the_dh_product(wide):
    for q in configurations(N, wide):
        frames = kin.link_frames(q)
        T, J = kin.forward_kinematics_and_jacobian(q)
        np.testing.assert_allclose(kin.forward_kinematics(q), frames[-1], atol=1e-14)
        np.testing.assert_allclose(T, frames[-1], atol=1e-14)
        np.testing.assert_allclose(kin.jacobian(q), kin.jacobian_from_frames(q), atol=1e-14)
        np.testing.assert_allclose(J, kin.jacobian(q), atol=0)
        T_rows, J_rows = kin.forward_kinematics_and_jacobian_rows(q)  # the same floats, as rows
        np.testing.assert_array_equal(np.array(T_rows), T)
        np.testing.assert_array_equal(np.array(J_rows), J)
        np.testing.assert_array_equal(np.array(kin.forward_kinematics_rows(q)), T)


@pytest.mark.parametrize("wide", [False, True])
def test_vectorised_forward_kinematics_equals_the_per_row_form(wide):
    qs = configurations(N, wide)
    many = kin.forward_kinematics_many(qs)
    assert many.shape == (N, 4, 4)
    for q, T in zip(qs, many, strict=True):
        np.testing.assert_allclose(T, kin.forward_kinematics(q), atol=1e-15)
        np.testing.assert_allclose(T, kin.link_frames(q)[-1], atol=1e-14)
    assert kin.forward_kinematics_many(np.zeros((0, 5))).shape == (0, 4, 4)
    with pytest.raises(kin.KinematicsError, match="expected shape"):
        kin.forward_kinematics_many(np.zeros((3, 6)))


def test_closed_form_jacobian_equals_finite_differences():
    h = 1e-6
    for q in configurations(100, wide=True):
        J = kin.jacobian(q)
        for i in range(5):
            dq = np.zeros(5)
            dq[i] = h
            Tp, Tm = kin.link_frames(q + dq)[-1], kin.link_frames(q - dq)[-1]
            np.testing.assert_allclose(J[:3, i], (Tp[:3, 3] - Tm[:3, 3]) / (2 * h), atol=1e-8)
            w = Rotation.from_matrix(Tp[:3, :3] @ Tm[:3, :3].T).as_rotvec() / (2 * h)
            np.testing.assert_allclose(J[3:, i], w, atol=1e-8)


def test_fast_kinematics_rejects_bad_input_like_the_checked_path():
    for bad, match in (
        ([0.0] * 4, r"expected shape \(5,\), got \(4,\)"),
        ([0.0, np.nan, 0.0, 0.0, 0.0], "expected finite values"),
        (np.array([0.0, np.inf, 0.0, 0.0, 0.0]), "expected finite values"),
        ("abc", "expected a numeric array"),
    ):
        for fn in (
            kin.forward_kinematics,
            kin.jacobian,
            kin.forward_kinematics_and_jacobian,
            kin.forward_kinematics_and_jacobian_rows,
            kin.forward_kinematics_rows,
        ):
            with pytest.raises(kin.KinematicsError, match=match):
                fn(bad)
    # lists, ints and float32 go through the general conversion and give the same result
    q = [0.1, 0.2, 0.3, 0.4, 0.5]
    np.testing.assert_array_equal(kin.forward_kinematics(q), kin.forward_kinematics(np.array(q)))
    np.testing.assert_allclose(kin.jacobian(np.array(q, np.float32)), kin.jacobian(q), atol=1e-7)
    np.testing.assert_array_equal(kin.forward_kinematics([0, 0, 0, 0, 0]), kin.forward_kinematics(np.zeros(5)))
