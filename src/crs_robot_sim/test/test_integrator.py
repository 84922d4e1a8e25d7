"""Joint integration: velocity saturation per joint, clamping into the limits, applied velocity."""

import numpy as np
import pytest

from crs_robot_sim.integrator import ARM_LIMITS, JointLimits, integrate_joints
from crs_robot_sim.kinematics import JOINT_LIMITS, VELOCITY_LIMITS, KinematicsError


def test_free_motion_is_an_euler_step():
    q = np.radians([0, 20, 60, 0, 0])
    cmd = np.array([0.1, -0.2, 0.3, 0.05, -0.4])
    step = integrate_joints(q, cmd, 0.01)
    np.testing.assert_allclose(step.q, q + 0.01 * cmd)
    np.testing.assert_allclose(step.qdot, cmd)
    assert not step.at_limit.any()


def test_each_joint_saturates_at_its_velocity_limit():
    q = np.radians([0, 20, 60, 0, 0])
    cmd = np.array([5.0, -5.0, 0.0, 0.0, 0.0])
    step = integrate_joints(q, cmd, 0.01)
    np.testing.assert_allclose(step.qdot[:2], [VELOCITY_LIMITS[0], -VELOCITY_LIMITS[1]])


def test_a_joint_pushed_past_its_limit_stops_there_with_zero_velocity():
    q = JOINT_LIMITS[:, 1] - 1e-4
    step = integrate_joints(q, np.full(5, 0.5), 0.01)
    np.testing.assert_allclose(step.q, JOINT_LIMITS[:, 1])
    assert step.at_limit.all()
    step2 = integrate_joints(step.q, np.full(5, 0.5), 0.01)
    np.testing.assert_allclose(step2.qdot, 0.0)
    # moving away from the limit is free
    away = integrate_joints(step.q, np.full(5, -0.5), 0.01)
    assert not away.at_limit.any()


@pytest.mark.parametrize("dt", [0.0, -0.01, np.nan])
def test_bad_time_step_is_rejected(dt):
    with pytest.raises(KinematicsError, match="dt"):
        integrate_joints(np.zeros(5), np.zeros(5), dt)


def test_wrong_length_command_is_rejected():
    with pytest.raises(KinematicsError, match=r"expected shape \(5,\), got \(6,\)"):
        integrate_joints(np.zeros(5), np.zeros(6), 0.01)


def test_the_step_is_the_clip_formula_over_random_inputs():
    """Reference: np.clip of the command into the speed limits and of the target into the joint limits."""
    rng = np.random.default_rng(5)
    lo, hi = JOINT_LIMITS[:, 0], JOINT_LIMITS[:, 1]
    for _ in range(2000):
        q = lo + (hi - lo) * rng.random(5)
        q[rng.random(5) < 0.2] = lo[0]  # some joints exactly at a limit
        q = np.clip(q, lo, hi)
        cmd = 3.0 * VELOCITY_LIMITS * rng.standard_normal(5)
        dt = float(rng.choice([1e-3, 0.01, 0.5]))
        step = integrate_joints(q, cmd, dt)
        target = q + dt * np.clip(cmd, -VELOCITY_LIMITS, VELOCITY_LIMITS)
        q_next = np.clip(target, lo, hi)
        np.testing.assert_array_equal(step.q, q_next)
        np.testing.assert_array_equal(step.qdot, (q_next - q) / dt)
        held = (q_next != target) | (q_next <= lo) & (cmd < 0) | (q_next >= hi) & (cmd > 0)
        np.testing.assert_array_equal(step.at_limit, held)


def test_limits_are_checked_once_with_the_callers_error():
    class Mine(ValueError):
        pass

    lim = JOINT_LIMITS.copy()
    lim[2] = lim[2, ::-1]
    with pytest.raises(Mine, match="expected min <= max for every joint"):
        JointLimits.checked(lim, VELOCITY_LIMITS, Mine)
    with pytest.raises(KinematicsError, match="velocity_limits: expected values >= 0 rad/s"):
        JointLimits.checked(JOINT_LIMITS, -VELOCITY_LIMITS)
    with pytest.raises(KinematicsError, match=r"expected shape \(5,\), got \(4,\)"):
        JointLimits.checked(JOINT_LIMITS, VELOCITY_LIMITS[:4])


def test_the_step_honours_the_limits_it_is_given():
    narrow = JointLimits.checked(np.column_stack([np.full(5, -0.1), np.full(5, 0.1)]), np.full(5, 0.2))
    step = integrate_joints(np.zeros(5), np.array([1.0, -1.0, 0.1, 0.0, 0.0]), 1.0, narrow)
    np.testing.assert_allclose(step.q, [0.1, -0.1, 0.1, 0.0, 0.0])  # speed 0.2 for 1 s, clamped at +-0.1
    assert step.at_limit.tolist() == [True, True, True, False, False]
    default = integrate_joints(np.zeros(5), np.full(5, 0.01), 1.0)
    np.testing.assert_allclose(default.q, integrate_joints(np.zeros(5), np.full(5, 0.01), 1.0, ARM_LIMITS).q)
