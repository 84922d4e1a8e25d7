"""The PBVS law: the error of eqs. (24)-(26), the law of eqs. (27)-(28), its safety layer and the controller.

References are independent of the code under test where one exists: OpenCV's Rodrigues for theta*u,
finite differences of the true error along the commanded motion for the sign (Lyapunov), first-order
inverse kinematics for the direction, and hand-built poses for the error.
"""

import math

import cv2
import numpy as np
import pytest

from crs_common.se3 import euler_to_T, inverse
from crs_pbvs.control import (
    ControlError,
    ControllerConfig,
    ControlOutput,
    ControlStatus,
    PBVSController,
    compute_command,
    joint_velocities,
    pbvs_error,
)
from crs_robot_sim import kinematics
from crs_robot_sim.kinematics import JOINT_LIMITS, VELOCITY_LIMITS, forward_kinematics

Q_DESIRED = np.array([0.04, 0.68, 1.77, -0.05, 0.43])
Q_INITIAL = np.array([0.24, 0.20, 1.47, -0.16, 0.54])
T_BASE_OBJECT = euler_to_T([-0.27, -0.01, 0.28, 0.0, 0.0, 0.0])
IDENTITY = np.eye(4)
IDENTITY.setflags(write=False)


def camera_object(q, T_tool0_camera=IDENTITY):
    """True T_camera_object with the arm at q."""
    return inverse(forward_kinematics(q) @ T_tool0_camera) @ T_BASE_OBJECT


def error_at(q, q_desired=Q_DESIRED, T_tool0_camera=IDENTITY):
    return pbvs_error(camera_object(q, T_tool0_camera), camera_object(q_desired, T_tool0_camera), T_tool0_camera)


def random_rigid(rng, translation=0.3):
    return euler_to_T(np.concatenate([rng.uniform(-translation, translation, 3), rng.uniform(-np.pi, np.pi, 3)]))


# -- the error, eqs. (24)-(26) --------------------------------------------------------------------------


def test_the_error_is_zero_at_the_desired_pose():
    T_C_O = camera_object(Q_DESIRED)
    T_E_C = euler_to_T([0.01, -0.02, 0.05, 0.1, 0.2, -0.3])
    e = pbvs_error(T_C_O, T_C_O.copy(), T_E_C)
    assert np.all(e == 0.0)
    assert np.all(joint_velocities(Q_DESIRED, e) == 0.0)
    # and continuous there: a pose 1e-9 away gives an error of that size
    T_near = euler_to_T([1e-9, 0, 0, 0, 0, 0]) @ T_C_O
    assert 0 < np.abs(pbvs_error(T_near, T_C_O, T_E_C)).max() < 1e-8


def test_the_error_is_the_pose_of_the_current_tool_in_the_desired_tool_frame():
    rng = np.random.default_rng(1)
    for _ in range(20):
        T_E_C = random_rigid(rng, 0.05)
        T_C_O = random_rigid(rng)
        T_Ed_E = random_rigid(rng, 0.2)  # the answer, chosen first
        # T_Ed_E = T_Ed_O T_O_E = (T_E_C T_Cd_O)(T_E_C T_C_O)^-1  =>  T_Cd_O = T_E_C^-1 T_Ed_E T_E_C T_C_O
        T_Cd_O = inverse(T_E_C) @ T_Ed_E @ T_E_C @ T_C_O
        e = pbvs_error(T_C_O, T_Cd_O, T_E_C)
        np.testing.assert_allclose(e[:3], T_Ed_E[:3, 3], atol=1e-12)
        rvec, _ = cv2.Rodrigues(T_Ed_E[:3, :3])  # OpenCV as the independent theta*u
        np.testing.assert_allclose(e[3:], rvec.ravel(), atol=1e-9)


def test_the_error_takes_the_shorter_way_round_up_to_pi():
    axis = np.array([0.0, 0.6, 0.8])
    T_C_O = camera_object(Q_DESIRED)
    for theta in (math.pi - 1e-3, math.pi, math.pi + 1e-3, 1.5 * math.pi):
        R = cv2.Rodrigues(theta * axis)[0]
        T_Ed_E = np.eye(4)
        T_Ed_E[:3, :3] = R
        e = pbvs_error(T_C_O, T_Ed_E @ T_C_O, np.eye(4))
        shorter = min(theta, 2 * math.pi - theta)
        assert np.linalg.norm(e[3:]) == pytest.approx(shorter, abs=1e-9)
        np.testing.assert_allclose(cv2.Rodrigues(e[3:])[0], R, atol=1e-9)  # same rotation either way


@pytest.mark.parametrize(
    ("args", "match"),
    [
        ((np.eye(3), np.eye(4), np.eye(4)), "T_camera_object: expected shape"),
        ((np.eye(4), np.full((4, 4), np.nan), np.eye(4)), "T_cameradesired_object: expected finite"),
        ((np.eye(4), np.eye(4), 2 * np.eye(4)), "T_tool0_camera"),
    ],
)
def test_bad_transforms_are_rejected_with_the_argument_named(args, match):
    with pytest.raises(ControlError, match=match):
        pbvs_error(*args)


# -- the law, eqs. (27)-(28) ------------------------------------------------------------------------------


def test_zero_error_gives_exactly_zero_velocity():
    for q in (Q_DESIRED, Q_INITIAL, np.zeros(5), JOINT_LIMITS[:, 1]):
        qdot = joint_velocities(q, np.zeros(6))
        assert qdot.shape == (5,)
        assert np.all(qdot == 0.0)


def test_near_the_goal_the_law_drives_every_joint_straight_back():
    # e(q_d + dq) ~ A dq, so the least-squares law gives qdot ~ -lambda dq (first-order inverse kinematics)
    rng = np.random.default_rng(2)
    cfg = ControllerConfig(gain=0.7)
    for _ in range(10):
        dq = rng.normal(0.0, 1e-4, 5)
        qdot = joint_velocities(Q_DESIRED + dq, error_at(Q_DESIRED + dq), cfg)
        np.testing.assert_allclose(qdot, -0.7 * dq, rtol=0, atol=2e-3 * np.abs(dq).max())


def test_the_error_norm_decreases_along_the_command_everywhere_lyapunov():
    # finite differences of the true error along the commanded motion: d/dt ||e||^2 < 0
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 40:
        q = rng.uniform(JOINT_LIMITS[:, 0] + 0.1, JOINT_LIMITS[:, 1] - 0.1)
        q_goal = rng.uniform(JOINT_LIMITS[:, 0] + 0.1, JOINT_LIMITS[:, 1] - 0.1)
        if kinematics.condition_number(q) > 60:
            continue
        e = error_at(q, q_goal)
        qdot = joint_velocities(q, e)
        h = 1e-6
        V_now, V_next = e @ e, np.sum(error_at(q + h * qdot, q_goal) ** 2)
        assert V_next < V_now, (q, q_goal)
        checked += 1


def test_the_weighted_norm_decreases_with_any_rotation_weight():
    rng = np.random.default_rng(4)
    for w_r in (0.1, 0.3, 3.0):
        cfg = ControllerConfig(rotation_weight=w_r)
        W2 = np.array([1, 1, 1, w_r**2, w_r**2, w_r**2])
        for _ in range(10):
            q = rng.uniform(JOINT_LIMITS[:, 0] + 0.2, JOINT_LIMITS[:, 1] - 0.2)
            e = error_at(q)
            qdot = joint_velocities(q, e, cfg)
            e_next = error_at(q + 1e-6 * qdot)
            assert np.sum(W2 * e_next**2) < np.sum(W2 * e**2)


def test_the_gain_scales_the_command_and_can_be_overridden():
    e = error_at(Q_DESIRED + np.array([0.01, -0.01, 0.01, 0.0, 0.01]))
    slow = joint_velocities(Q_INITIAL, e, gain=0.1)
    np.testing.assert_allclose(joint_velocities(Q_INITIAL, e, gain=0.2), 2 * slow, rtol=1e-12)
    np.testing.assert_allclose(joint_velocities(Q_INITIAL, e, ControllerConfig(gain=0.1)), slow, rtol=1e-12)
    with pytest.raises(ControlError, match="gain"):
        joint_velocities(Q_INITIAL, e, gain=-1.0)


def test_velocity_limits_scale_the_whole_vector_keeping_its_direction():
    e = error_at(Q_INITIAL)
    fast = ControllerConfig(gain=50.0, velocity_limits=(100.0,) * 5)
    free = joint_velocities(Q_INITIAL, e, fast)
    vmax = np.array([0.3, 0.2, 0.5, 1.0, 1.0])
    limited = compute_command(Q_INITIAL, e, ControllerConfig(gain=50.0, velocity_limits=tuple(vmax)))
    qdot = limited.joint_velocities
    assert np.max(np.abs(qdot) / vmax) == pytest.approx(1.0)  # the binding joint is at its limit
    np.testing.assert_allclose(qdot / np.linalg.norm(qdot), free / np.linalg.norm(free), atol=1e-12)
    assert limited.velocity_scale == pytest.approx(np.linalg.norm(qdot) / np.linalg.norm(free))


def test_adaptive_gain_follows_vp_adaptive_gain():
    cfg = ControllerConfig(adaptive_gain=True, gain_at_zero=4.0, gain_at_infinity=0.4, gain_slope_at_zero=30.0)
    assert cfg.gain_for(np.zeros(6)) == pytest.approx(4.0)
    assert cfg.gain_for(np.full(6, 100.0)) == pytest.approx(0.4)
    h = 1e-7
    slope = (cfg.gain_for(np.full(6, h)) - cfg.gain_for(np.zeros(6))) / h
    assert slope == pytest.approx(-30.0, rel=1e-4)
    e = np.array([0.01, -0.2, 0.03, 0.0, 0.1, -0.05])  # the infinity norm picks 0.2
    assert cfg.gain_for(e) == pytest.approx(3.6 * math.exp(-30.0 / 3.6 * 0.2) + 0.4)
    assert compute_command(Q_INITIAL, e, cfg).gain == pytest.approx(cfg.gain_for(e))


# -- safety: joint limits ---------------------------------------------------------------------------------


def _error_pushing(joint, sign, q):
    """An error whose law moves ``joint`` in direction ``sign`` (from a small joint offset)."""
    dq = np.zeros(5)
    dq[joint] = sign * 0.02
    return error_at(q, q + dq)


def test_a_joint_at_its_limit_is_never_commanded_past_it_and_the_others_keep_going():
    q = Q_DESIRED.copy()
    q[1] = JOINT_LIMITS[1, 1]  # shoulder at its upper limit
    e = _error_pushing(1, +1, q) + _error_pushing(2, +1, q)
    out = compute_command(q, e)
    assert out.joint_velocities[1] == 0.0
    assert out.blocked_joints[1] and out.limited_joints[1]
    assert out.status is ControlStatus.AT_JOINT_LIMIT
    assert abs(out.joint_velocities[2]) > 1e-3
    # moving away from the limit is free
    away = compute_command(q, _error_pushing(1, -1, q))
    assert away.joint_velocities[1] < 0 and not away.limited_joints[1]
    assert away.status is ControlStatus.SERVOING


def test_inside_the_margin_the_speed_toward_a_limit_falls_linearly_to_zero():
    cfg = ControllerConfig(gain=5.0, joint_limit_margin=0.05)
    speeds = []
    for d in (0.2, 0.04, 0.02, 0.01, 0.001, 0.0):
        q = Q_DESIRED.copy()
        q[2] = JOINT_LIMITS[2, 1] - d  # elbow below its upper limit
        out = compute_command(q, _error_pushing(2, +1, q) * 3, cfg)
        v = out.joint_velocities[2]
        assert 0 <= v <= VELOCITY_LIMITS[2] * min(d, 0.05) / 0.05 + 1e-12  # the cap
        assert out.limited_joints[2] == (out.status is ControlStatus.AT_JOINT_LIMIT)
        if d <= 0.01:  # the free law (0.3 rad/s) exceeds the cap here
            assert out.limited_joints[2] and v == pytest.approx(VELOCITY_LIMITS[2] * d / 0.05)
            assert q[2] + 0.05 * v <= JOINT_LIMITS[2, 1]  # a period up to margin / vmax never passes the limit
        speeds.append(v)
    assert speeds == sorted(speeds, reverse=True) and speeds[-1] == 0.0


def test_a_joint_limit_cap_keeps_the_lyapunov_decrease():
    q = Q_DESIRED.copy()
    q[2] = JOINT_LIMITS[2, 1] - 0.01
    q_goal = q + np.array([0.05, -0.05, 0.2, 0.05, 0.0])  # beyond the elbow's limit
    e = error_at(q, q_goal)
    out = compute_command(q, e, ControllerConfig(gain=5.0))
    assert out.limited_joints[2]
    assert np.sum(error_at(q + 1e-6 * out.joint_velocities, q_goal) ** 2) < e @ e


# -- safety: singularities (q = 0 is rank 4: the elbow straight) -----------------------------------------


def test_approaching_the_elbow_singularity_decelerates_then_halts_with_bounded_rates():
    cfg = ControllerConfig()
    e = _error_pushing(2, -1, np.array([0.0, 0.3, 0.3, 0.2, 0.0]))  # drives the elbow toward 0
    seen = []
    for elbow in (0.4, 0.2, 0.12, 0.1, 0.09, 0.08, 0.05, 0.02, 0.0):
        q = np.array([0.0, 0.3, elbow, 0.2, 0.0])
        out = compute_command(q, e, cfg)
        assert np.all(np.isfinite(out.joint_velocities))
        assert np.all(np.abs(out.joint_velocities) <= VELOCITY_LIMITS + 1e-12)
        if out.condition_number >= cfg.singularity_halt:
            assert out.status is ControlStatus.HALTED_SINGULARITY
            assert np.all(out.joint_velocities == 0.0)
        elif out.condition_number > cfg.singularity_decelerate:
            assert out.status is ControlStatus.DECELERATING_SINGULARITY
            assert 0 < out.singularity_scale < 1
        seen.append(out.status)
    assert ControlStatus.DECELERATING_SINGULARITY in seen and ControlStatus.HALTED_SINGULARITY in seen
    exact = compute_command(np.zeros(5), e, cfg)  # exactly singular: inf condition number, a safe stop
    assert exact.condition_number == math.inf and exact.status is ControlStatus.HALTED_SINGULARITY


def test_leaving_a_singularity_is_slowed_less_than_approaching_it():
    cfg = ControllerConfig()
    q = np.array([0.0, 0.3, 0.15, 0.2, 0.0])
    toward = compute_command(q, _error_pushing(2, -1, q), cfg)
    away = compute_command(q, _error_pushing(2, +1, q), cfg)
    assert toward.condition_number == away.condition_number > cfg.singularity_decelerate
    assert toward.joint_velocities[2] < 0 < away.joint_velocities[2]
    assert away.singularity_scale > toward.singularity_scale


def test_damping_bounds_the_rates_near_the_singularity_without_scaling():
    cfg = ControllerConfig(singularity_decelerate=1e6, singularity_halt=2e6, velocity_limits=(1e6,) * 5)
    e = np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])
    for elbow in (1e-2, 1e-4, 1e-6, 0.0):
        out = compute_command(np.array([0.0, 0.3, elbow, 0.2, 0.0]), e, cfg)
        # |qdot| <= lambda |e| / (2 mu) for the damped directions, and the rest is well conditioned
        assert np.linalg.norm(out.joint_velocities) < 0.5 * 0.01 / (2 * 0.03) + 0.1
        if elbow < 1e-3:
            assert out.damping > 0


# -- configuration checks ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gain": 0.0}, "gain: expected a finite value > 0 1/s, got 0.0"),
        ({"gain": float("nan")}, "gain"),
        ({"singularity_decelerate": 50.0, "singularity_halt": 40.0}, "singularity thresholds"),
        ({"velocity_limits": (1.0, 1.0)}, r"velocity_limits \(rad/s\): expected shape \(5,\), got \(2,\)"),
        ({"velocity_limits": (1.0, 1.0, 0.0, 1.0, 1.0)}, "velocity_limits: expected values > 0"),
        ({"joint_limits": ((0, 1),) * 4 + ((1, 0),)}, "joint_limits: expected min < max"),
        ({"joint_limit_margin": 0.5}, "joint_limit_margin: expected less than half"),
        ({"damping": 0.0}, "damping and damping_threshold"),
        ({"convergence_translation": -1.0}, "convergence_translation"),
        ({"smooth_start_time": -1.0}, "smooth_start_time"),
        ({"resume_factor": 0.5}, "resume_factor"),
    ],
)
def test_bad_configuration_values_are_rejected_with_the_field_named(kwargs, match):
    with pytest.raises(ControlError, match=match):
        ControllerConfig(**kwargs)


def test_bad_inputs_to_the_law_are_rejected():
    with pytest.raises(ControlError, match=r"q \(joint angles, rad\): expected shape \(5,\)"):
        joint_velocities(np.zeros(4), np.zeros(6))
    with pytest.raises(ControlError, match="error"):
        joint_velocities(Q_INITIAL, np.full(6, np.nan))
    with pytest.raises(ControlError, match="theta <= pi"):
        joint_velocities(Q_INITIAL, np.array([0, 0, 0, 4.0, 0, 0]))


def test_status_values_are_the_documented_strings():
    assert {s.value for s in ControlStatus} == {
        "converged",
        "servoing",
        "decelerating_singularity",
        "halted_singularity",
        "at_joint_limit",
        "no_estimate",
    }
    assert ControlStatus.CONVERGED == "converged"


def test_the_convergence_test_uses_translation_and_rotation_separately():
    cfg = ControllerConfig()
    assert compute_command(Q_DESIRED, np.array([4e-4, 0, 0, 0, 0, 0]), cfg).status is ControlStatus.CONVERGED
    assert not cfg.is_converged([6e-4, 0, 0, 0, 0, 0])
    assert cfg.is_converged([0, 0, 0, math.radians(0.49), 0, 0])
    assert not cfg.is_converged([0, 0, 0, 0, math.radians(0.51), 0])


# -- the stateful controller ------------------------------------------------------------------------------


def test_controller_without_an_estimate_commands_zero():
    ctl = PBVSController(ControllerConfig(), camera_object(Q_DESIRED), np.eye(4))
    out = ctl.step(Q_INITIAL, None, 0.0)
    assert isinstance(out, ControlOutput)
    assert out.status is ControlStatus.NO_ESTIMATE and np.all(out.joint_velocities == 0.0)
    assert np.isnan(out.error).all() and not out.converged


def test_controller_matches_the_stateless_law_and_rejects_time_going_back():
    ctl = PBVSController(ControllerConfig(), camera_object(Q_DESIRED), np.eye(4))
    out = ctl.step(Q_INITIAL, camera_object(Q_INITIAL), 1.0)
    np.testing.assert_allclose(out.joint_velocities, joint_velocities(Q_INITIAL, error_at(Q_INITIAL)), atol=1e-15)
    with pytest.raises(ControlError, match="previous step"):
        ctl.step(Q_INITIAL, camera_object(Q_INITIAL), 0.5)
    with pytest.raises(ControlError, match="T_camera_object"):
        ctl.step(Q_INITIAL, np.eye(3), 2.0)


def test_smooth_start_begins_at_zero_and_rises_to_the_plain_law():
    cfg = ControllerConfig(smooth_start_time=0.25)
    ctl = PBVSController(cfg, camera_object(Q_DESIRED), np.eye(4))
    T = camera_object(Q_INITIAL)
    plain = joint_velocities(Q_INITIAL, error_at(Q_INITIAL), cfg)
    norms = [np.linalg.norm(ctl.step(Q_INITIAL, T, t).joint_velocities) for t in (0.0, 0.1, 0.3, 1.0, 5.0)]
    assert norms[0] == 0.0
    assert norms == sorted(norms)
    assert norms[-1] == pytest.approx(np.linalg.norm(plain), rel=1e-6)


def test_controller_holds_at_convergence_with_hysteresis_and_reports_the_time():
    ctl = PBVSController(ControllerConfig(), camera_object(Q_DESIRED), np.eye(4))
    ctl.reset(10.0)
    near = Q_DESIRED + np.array([0, 0, 1e-2, 0, 0])
    assert ctl.step(near, camera_object(near), 10.5).status is ControlStatus.SERVOING
    assert ctl.converged_at is None
    tiny = Q_DESIRED + np.array([0, 0, 1e-3, 0, 0])  # 0.26 mm: inside the tolerance
    out = ctl.step(tiny, camera_object(tiny), 11.0)
    assert out.status is ControlStatus.CONVERGED and out.converged and np.all(out.joint_velocities == 0.0)
    assert ctl.converged_at == 11.0 and ctl.time_to_converge == pytest.approx(1.0)
    # a little outside the tolerance but inside resume_factor times it: still holding
    edge = Q_DESIRED + np.array([0, 0, 2.8e-3, 0, 0])
    assert 1 < np.linalg.norm(error_at(edge)[:3]) / 5e-4 < 2
    assert ctl.step(edge, camera_object(edge), 11.5).status is ControlStatus.CONVERGED
    # far outside: servo again
    assert ctl.step(near, camera_object(near), 12.0).status is ControlStatus.SERVOING
    assert ctl.converged_at is None
    # a new goal starts over
    ctl.set_desired(camera_object(near))
    assert ctl.step(near, camera_object(near), 12.5).status is ControlStatus.CONVERGED


def test_controller_rejects_bad_construction():
    with pytest.raises(ControlError, match="T_cameradesired_object"):
        PBVSController(ControllerConfig(), np.zeros((4, 4)), np.eye(4))
    with pytest.raises(ControlError, match="config"):
        PBVSController({"gain": 1.0}, np.eye(4), np.eye(4))  # type: ignore[arg-type]


def test_output_fast_constructor_matches_the_dataclass():
    # control._output fills the frozen dataclass's dict at once: the same fields (names, order, values), the
    # same repr, and the instance stays frozen
    import dataclasses

    from crs_pbvs.control import ControlOutput, ControlStatus, _output

    rng = np.random.default_rng(41)
    statuses = list(ControlStatus)
    for _ in range(300):
        values = (
            rng.normal(size=5), statuses[int(rng.integers(len(statuses)))], rng.normal(size=6),
            float(rng.uniform(1, 9)), float(rng.uniform(0, 2)), bool(rng.integers(2)), float(rng.uniform()),
            float(rng.uniform()), float(rng.uniform()), tuple(bool(b) for b in rng.integers(2, size=5)),
            tuple(bool(b) for b in rng.integers(2, size=5)),
        )  # fmt: skip
        fast, ref = _output(*values), ControlOutput(*values)
        assert type(fast) is ControlOutput
        assert list(vars(fast)) == list(vars(ref)) == [f.name for f in dataclasses.fields(ControlOutput)]
        for name in vars(ref):
            np.testing.assert_array_equal(getattr(fast, name), getattr(ref, name))
        assert repr(fast) == repr(ref)
        with pytest.raises(dataclasses.FrozenInstanceError):
            fast.gain = 0.0  # type: ignore[misc]
    defaults = _output(np.zeros(5), ControlStatus.SERVOING, np.zeros(6), 1.0, 1.0, False)
    assert repr(defaults) == repr(ControlOutput(np.zeros(5), ControlStatus.SERVOING, np.zeros(6), 1.0, 1.0, False))
