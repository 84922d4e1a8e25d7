"""Each stage of the control law on its own (issue 11), against an independent form of what it computes.

task Jacobian: finite differences of the true error along each joint; damped weighted least squares: the
normal equations solved by ``np.linalg.lstsq`` / ``solve``; joint-limit penalty: the caps it promises;
scaling: the limits and the direction; singularity stage: its piecewise-linear definition. Then the
noise-sized dead band of the controller (issue 14, item 4).
"""

import math

import numpy as np
import pytest

from crs_common.se3 import euler_to_T, inverse, rotation_from_thetau_values
from crs_pbvs.control import (
    ControlError,
    ControllerConfig,
    PBVSController,
    damped_weighted_least_squares,
    joint_limit_penalty,
    pbvs_error,
    scale_to_limits,
    singularity_stage,
    task_jacobian,
)
from crs_robot_sim import kinematics

RNG = np.random.default_rng(11)
T_BASE_OBJECT = euler_to_T([-0.27, -0.01, 0.28, 0.0, 0.0, 0.0])
Q_DESIRED = np.array([0.04, 0.68, 1.77, -0.05, 0.43])
LIM = kinematics.JOINT_LIMITS
VMAX = kinematics.VELOCITY_LIMITS


def camera_object(q):
    return inverse(kinematics.forward_kinematics(q)) @ T_BASE_OBJECT


def interior(n):
    lo, hi = LIM[:, 0] + 0.1, LIM[:, 1] - 0.1
    return lo + RNG.random((n, 5)) * (hi - lo)


def stage_inputs(q, q_desired=Q_DESIRED):
    """``(e, R_Ed_E, R_Ed_B, J)`` at q toward q_desired (the textbook forms, with numpy)."""
    e = pbvs_error(camera_object(q), camera_object(q_desired), np.eye(4))
    R_Ed_E = np.array(rotation_from_thetau_values(*e[3:]))
    T_B_E, J = kinematics.forward_kinematics_and_jacobian(q)
    return e, R_Ed_E, R_Ed_E @ T_B_E[:3, :3].T, J


def stage2(q, R_Ed_E, rotation_weight=1.0):
    return damped_weighted_least_squares(kinematics.arm_values(list(q)), R_Ed_E, rotation_weight, 0.03, 0.03)


def test_the_arm_values_give_the_frame1_blocks_and_the_tool_rotation():
    """The structure stage 2 relies on: J = blockdiag(R_B_1) J_1 with exact zeros off the two blocks, and
    R_1_tool0 as documented, against the textbook DH product."""
    for q in [*interior(200), *RNG.uniform(-2 * np.pi, 2 * np.pi, (200, 5)), np.zeros(5)]:
        R_B_1, J_1 = kinematics.frame1_jacobian(q)
        G = np.kron(np.eye(2), R_B_1)
        np.testing.assert_allclose(G @ J_1, kinematics.jacobian_from_frames(q), atol=1e-14)
        frames = kinematics.link_frames(q)
        np.testing.assert_allclose(R_B_1, frames[1, :3, :3], atol=1e-15)
        assert not J_1[np.ix_([0, 1, 5], [0, 4])].any() and not J_1[np.ix_([2, 3, 4], [1, 2, 3])].any()
        _, _, c4, s4, c123, s123 = kinematics.arm_values(q.tolist())[:6]
        R_1_E = np.array([[c4 * c123, -s4 * c123, -s123], [c4 * s123, -s4 * s123, c123], [-s4, -c4, 0.0]])
        np.testing.assert_allclose(R_1_E, R_B_1.T @ frames[-1, :3, :3], atol=1e-14)


def test_task_jacobian_is_the_derivative_of_the_error_in_joint_space():
    h = 1e-7
    for q in interior(20):
        q_desired = q + RNG.normal(0, 0.02, 5)  # near the goal, where L_w ~ I
        _, _, R_Ed_B, J = stage_inputs(q, q_desired)
        A = task_jacobian(R_Ed_B, J)
        for i in range(5):
            dq = np.zeros(5)
            dq[i] = h
            ep = pbvs_error(camera_object(q + dq), camera_object(q_desired), np.eye(4))
            em = pbvs_error(camera_object(q - dq), camera_object(q_desired), np.eye(4))
            fd = (ep - em) / (2 * h)
            np.testing.assert_allclose(A[:3, i], fd[:3], atol=1e-6)  # translation rows exactly
            np.testing.assert_allclose(A[3:, i], fd[3:], atol=0.05 * np.linalg.norm(fd[3:]) + 1e-6)  # up to L_w


@pytest.mark.parametrize("rotation_weight", [1.0, 0.3])
def test_the_svd_of_the_weighted_jacobian_is_lapacks(rotation_weight):
    """The SVD by blocks (OpenCV's Jacobi SVD of the planar block, one Jacobi rotation of the waist/roll one)
    against numpy's LAPACK SVD of the whole W J over random, near-singular and singular q."""
    w = np.array([1.0, 1.0, 1.0, *3 * [rotation_weight]])
    near = [np.array([a, b, c, d, 0.0]) for a, b, c, d in RNG.normal(0, 1e-3, (40, 4))]  # elbow straight, wrist over
    wide = RNG.uniform(-2 * np.pi, 2 * np.pi, (200, 5))
    # near and at the waist/roll block's singularity (X = 0 with sin(q1 + q2 + q3) = 0: the flange on the base axis
    # and the tool vertical; with a1 = a2, q2 = pi - 2 q1 and q3 = -(q1 + q2))
    over_base = [np.array([a, 0.3, np.pi - 0.6, 0.3 - np.pi + d, b]) for a, b, d in RNG.normal(0, 1e-3, (20, 3))]
    over_base.append(np.array([0.1, 0.3, np.pi - 0.6, 0.3 - np.pi, 0.2]))
    for q in [*interior(300), *wide, *near, *over_base, np.zeros(5)]:
        J = kinematics.jacobian(q)
        dls = stage2(q, np.eye(3), rotation_weight)
        WJ = w[:, None] * J
        s_ref = np.linalg.svd(WJ, compute_uv=False)
        np.testing.assert_allclose(dls.s, s_ref, rtol=0, atol=1e-13 * s_ref[0])
        np.testing.assert_allclose((dls.U_J * dls.s) @ dls.Vt, WJ, atol=1e-14)
        np.testing.assert_allclose(dls.U_J.T @ dls.U_J, np.eye(5), atol=1e-13)
        np.testing.assert_allclose(dls.Vt @ dls.Vt.T, np.eye(5), atol=1e-13)
        cond = s_ref[0] / s_ref[-1] if s_ref[-1] > 1e-12 * max(1.0, s_ref[0]) else math.inf
        assert dls.condition_number == pytest.approx(cond, rel=1e-8)


@pytest.mark.parametrize("rotation_weight", [1.0, 0.3])
def test_damped_least_squares_solves_the_normal_equations(rotation_weight):
    w = np.array([1.0, 1.0, 1.0, *3 * [rotation_weight]])
    for q in [*interior(30), np.array([0.0, 0.3, 1e-4, 0.2, 0.0]), np.zeros(5)]:
        e, R_Ed_E, R_Ed_B, J = stage_inputs(q)
        dls = stage2(q, R_Ed_E, rotation_weight)
        A = task_jacobian(R_Ed_B, J)
        b = -0.5 * w * e
        x, diag = dls.solve(b), dls.inverse_diagonal()
        Aw = w[:, None] * A
        s_ref = np.linalg.svd(w[:, None] * J, compute_uv=False)
        np.testing.assert_allclose(dls.s, s_ref, atol=1e-12)
        if s_ref[-1] > 1e-9:
            assert dls.condition_number == pytest.approx(s_ref[0] / s_ref[-1], rel=1e-9)
        else:
            assert dls.condition_number == math.inf
        N = Aw.T @ Aw + dls.mu**2 * np.eye(5)
        if dls.mu > 0:
            np.testing.assert_allclose(x, np.linalg.solve(N, Aw.T @ b), atol=1e-10)
            np.testing.assert_allclose(diag, np.diag(np.linalg.inv(N)), rtol=1e-8)
            assert s_ref[-1] < 0.03  # damping only below the threshold
        else:
            np.testing.assert_allclose(x, np.linalg.lstsq(Aw, b, rcond=None)[0], atol=1e-10)
            assert s_ref[-1] >= 0.03


@pytest.mark.parametrize("rotation_weight", [1.0, 0.3])
def test_the_undamped_solution_is_the_pseudo_inverse_over_many_configurations(rotation_weight):
    """Without damping, x = pinv(W A) b (numpy's LAPACK) for random rotations R_Ed_E and right-hand sides, over
    random, wide and near-singular q (elbow straight; flange on the base axis with the tool vertical). Both are
    backward stable, so they agree to a few eps times the condition number, relative to |x|."""
    w = np.array([1.0, 1.0, 1.0, *3 * [rotation_weight]])
    near_elbow = [np.array([a, 0.3, 1e-3 * b, 0.2, c]) for a, b, c in RNG.normal(0, 1, (30, 3))]
    over_base = [np.array([a, 0.3, np.pi - 0.6, 0.3 - np.pi + 1e-3 * d, b]) for a, b, d in RNG.normal(0, 1, (30, 3))]
    wide = RNG.uniform(-2 * np.pi, 2 * np.pi, (100, 5))
    for q in [*interior(200), *wide, *near_elbow, *over_base]:
        R_Ed_E = np.array(rotation_from_thetau_values(*RNG.normal(0, 1, 3)))
        T_B_E, J = kinematics.forward_kinematics_and_jacobian(q)
        Aw = w[:, None] * task_jacobian(R_Ed_E @ T_B_E[:3, :3].T, J)
        b = RNG.normal(0, 1, 6)
        dls = damped_weighted_least_squares(kinematics.arm_values(q.tolist()), R_Ed_E, rotation_weight, 0.0, 0.0)
        assert dls.mu == 0.0
        s_ref = np.linalg.svd(Aw, compute_uv=False)
        cond = s_ref[0] / s_ref[-1]
        x_ref = np.linalg.pinv(Aw) @ b
        tol = 20 * np.finfo(float).eps * cond * np.linalg.norm(x_ref)
        np.testing.assert_allclose(dls.solve(b), x_ref, rtol=0, atol=tol)
        np.testing.assert_allclose(dls.inverse_diagonal(), np.diag(np.linalg.inv(Aw.T @ Aw)), rtol=1e-12 * cond**2)


def test_joint_limit_penalty_meets_every_cap_and_blocks_joints_at_their_limit():
    margin = 0.05
    seen_penalty = seen_block = False
    for q in interior(200):
        k = RNG.integers(5)
        q[k] = LIM[k, RNG.integers(2)] + RNG.choice([0.0, 0.01, -0.01, 0.03]) * np.sign(np.mean(LIM[k]) - q[k])
        q = np.clip(q, LIM[:, 0], LIM[:, 1])
        e, R_Ed_E, _, _ = stage_inputs(q)
        dls = stage2(q, R_Ed_E)
        out = joint_limit_penalty(dls, -0.5 * e, q, LIM, VMAX, margin)
        assert np.all(out.penalty >= 0)
        assert np.all(out.qdot[~out.active] == 0.0)
        qdot, _, _ = scale_to_limits(out.qdot, q, LIM, VMAX, margin)
        toward = np.where(qdot > 0, LIM[:, 1] - q, q - LIM[:, 0])
        cap = np.where(toward < margin, VMAX * np.clip(toward, 0, None) / margin, np.inf)
        assert np.all(np.abs(qdot) <= cap * (1 + 1e-9) + 1e-15)
        seen_penalty |= bool(out.penalty.any())
        seen_block |= bool((~out.active).any())
    assert seen_penalty and seen_block


def test_joint_limit_penalty_is_the_plain_solution_away_from_the_limits():
    for q in interior(20):
        e, R_Ed_E, _, _ = stage_inputs(q)
        dls = stage2(q, R_Ed_E)
        out = joint_limit_penalty(dls, -0.5 * e, q, LIM, VMAX, 0.05)
        np.testing.assert_array_equal(out.qdot, dls.solve(-0.5 * e))
        assert not out.penalty.any() and out.active.all()


def test_scaling_keeps_the_direction_and_the_speed_limits():
    for _ in range(200):
        qdot = RNG.normal(0, 2, 5)
        q = interior(1)[0]
        scaled, factor, over = scale_to_limits(qdot, q, LIM, VMAX, 0.05)
        assert 0 < factor <= 1 and not over.any()
        np.testing.assert_allclose(scaled, factor * qdot)
        assert np.max(np.abs(scaled) / VMAX) <= 1 + 1e-12
        if np.max(np.abs(qdot) / VMAX) <= 1:
            assert factor == 1.0


def test_singularity_stage_follows_its_piecewise_linear_definition():
    cfg = ControllerConfig()
    w = cfg.weights
    lo, hi = cfg.singularity_decelerate, cfg.singularity_halt  # the condition number below from LAPACK
    seen = set()
    for elbow in (0.5, 0.2, 0.15, 0.12, 0.1, 0.08, 0.06, 0.04, 0.0):
        q = np.array([0.0, 0.3, elbow, 0.2, 0.0])
        s = np.linalg.svd(w[:, None] * kinematics.jacobian(q), compute_uv=False)
        cond = s[0] / s[-1] if s[-1] > 1e-12 else math.inf
        for direction, factor in ((-1.0, 1.0), (1.0, cfg.singularity_leaving_factor)):  # closing / opening
            qdot = np.array([0.0, 0.0, direction * 0.1, 0.0, 0.0])
            scale = singularity_stage(q, qdot, cond, cfg)
            if cond <= lo:
                expected = 1.0
            elif cond == math.inf:
                expected = 0.0
            else:
                flo, fhi = factor * lo, factor * hi
                expected = 1.0 if cond <= flo else 0.0 if cond >= fhi else (fhi - cond) / (fhi - flo)
            assert scale == pytest.approx(expected), (elbow, direction, cond)
            seen.add(round(expected, 6) if expected in (0.0, 1.0) else "between")
    assert seen == {0.0, 1.0, "between"}


# -- the dead band sized from the estimate's noise (issue 14, item 4) ----------------------------------------


def test_without_noise_converged_does_not_stop_the_servo():
    ctl = PBVSController(ControllerConfig(), camera_object(Q_DESIRED), np.eye(4))
    q = Q_DESIRED + np.array([0, 0, 1e-3, 0, 0])  # inside the tolerance
    for k in range(5):
        out = ctl.step(q, camera_object(q), 0.1 * k)
        assert out.converged
        assert np.linalg.norm(out.joint_velocities) > 0  # still servoing toward zero error
        assert out.joint_velocities[2] < 0  # the elbow straight back
        q = q + 0.1 * out.joint_velocities
    assert ctl.converged_at == 0.0


def test_with_noise_the_band_is_sized_from_the_measured_noise_and_holds():
    cfg = ControllerConfig()
    ctl = PBVSController(cfg, camera_object(Q_DESIRED), np.eye(4))
    T = camera_object(Q_DESIRED)
    sigma = 1e-4  # m, per axis
    outs = []
    for k in range(200):
        noisy = T.copy()
        noisy[:3, 3] += RNG.normal(0, sigma, 3)
        outs.append(ctl.step(Q_DESIRED, noisy, 0.01 * k))
    sigma_t, sigma_r = ctl.noise_sigma
    assert sigma_r < 1e-12  # translation noise only
    assert sigma_t == pytest.approx(math.sqrt(3) * sigma, rel=0.35)  # RMS norm of 3-D noise
    band_t, _ = ctl.hold_band()
    assert band_t == pytest.approx(min(cfg.convergence_translation, cfg.hold_sigmas * sigma_t))
    held = [np.all(o.joint_velocities == 0.0) for o in outs[100:]]
    assert np.mean(held) > 0.9  # no chattering once the noise is known


def test_a_covariance_sizes_the_band_through_the_hand_eye_transform():
    T_E_C = euler_to_T([0.01, 0.02, 0.03, 0.1, 0.2, 0.3])
    ctl = PBVSController(ControllerConfig(), camera_object(Q_DESIRED), T_E_C)
    cov = np.diag([1e-8, 2e-8, 3e-8, 0.0, 0.0, 0.0])  # translation noise only, camera axes
    sigma_t, sigma_r = ctl._error_sigma(cov)
    assert sigma_t == pytest.approx(math.sqrt(6e-8)) and sigma_r == 0.0  # a rotation keeps the trace
    cov_r = np.diag([0.0, 0.0, 0.0, 1e-6, 1e-6, 1e-6])
    _, sigma_r = ctl._error_sigma(cov_r)
    assert sigma_r == pytest.approx(math.sqrt(3e-6))
    # Monte Carlo of the error under that covariance agrees with the first-order propagation
    T = camera_object(Q_DESIRED)
    ctl.step(Q_DESIRED, T, 0.0)
    errs = []
    for _ in range(2000):
        d = RNG.multivariate_normal(np.zeros(6), cov + cov_r)
        Tn = T.copy()
        Tn[:3, :3] = np.array(rotation_from_thetau_values(*d[3:])) @ T[:3, :3]
        Tn[:3, 3] = T[:3, 3] + d[:3]
        errs.append(pbvs_error(Tn, T, T_E_C))
    errs = np.array(errs)
    st, sr = ctl._error_sigma(cov + cov_r)
    assert np.sqrt(np.mean(np.sum(errs[:, :3] ** 2, axis=1))) == pytest.approx(st, rel=0.1)
    assert np.sqrt(np.mean(np.sum(errs[:, 3:] ** 2, axis=1))) == pytest.approx(sr, rel=0.1)
    with pytest.raises(ControlError, match="covariance"):
        ctl.step(Q_DESIRED, T, 1.0, covariance=np.eye(3))


@pytest.mark.parametrize(("kwargs", "match"), [({"hold_sigmas": -1.0}, "hold_sigmas"),
                                                ({"noise_smoothing": 0.0}, "noise_smoothing")])
def test_bad_band_settings_are_rejected(kwargs, match):
    with pytest.raises(ControlError, match=match):
        ControllerConfig(**kwargs)


def _staged_command(q, e, cfg):
    """The reference: the five public stages composed by hand (the form of the module docstring)."""
    R_Ed_E = np.array(rotation_from_thetau_values(*e[3:]))
    lam = cfg.gain_for(e)
    arm = kinematics.arm_values(q.tolist())
    dls = damped_weighted_least_squares(arm, R_Ed_E, cfg.rotation_weight, cfg.damping, cfg.damping_threshold)
    lim, vmax, margin = cfg.limits, cfg.vmax, cfg.joint_limit_margin
    limits = joint_limit_penalty(dls, -lam * cfg.weights * e, q, lim, vmax, margin)
    qdot, velocity_scale, over = scale_to_limits(limits.qdot, q, lim, vmax, margin)
    sing = singularity_stage(q, qdot, dls.condition_number, cfg)
    return qdot * sing + 0.0, velocity_scale, sing, dls, over, limits


@pytest.mark.parametrize("gain", [0.5, 5.0, 50.0])
def test_the_fast_command_away_from_the_limits_is_the_staged_composition_exactly(gain):
    from crs_pbvs.control import compute_command

    cfg = ControllerConfig(gain=gain)
    qs = np.concatenate([interior(300), 0.02 * RNG.standard_normal((20, 5))])  # and some near q = 0 (singular)
    seen_fast = 0
    for q in qs:
        e = pbvs_error(camera_object(q), camera_object(Q_DESIRED), np.eye(4))
        out = compute_command(q, e, cfg)
        qdot, velocity_scale, sing, dls, over, limits = _staged_command(q, e, cfg)
        np.testing.assert_array_equal(out.joint_velocities, qdot)
        assert out.velocity_scale == velocity_scale and out.singularity_scale == sing
        assert out.condition_number == dls.condition_number and out.damping == dls.mu
        limited = (limits.penalty > 0) | ~limits.active | over
        assert out.limited_joints == tuple(limited.tolist())
        assert out.blocked_joints == tuple((~limits.active).tolist())
        seen_fast += int(min(min(v - lo, hi - v) for v, (lo, hi) in zip(q, LIM, strict=True)) >= cfg.joint_limit_margin)
    assert seen_fast >= 250  # the fast path was the one exercised


def test_a_reused_estimate_gives_the_same_step_as_a_fresh_check():
    cfg = ControllerConfig(hold_at_convergence=False)
    goal = camera_object(Q_DESIRED)
    cached, fresh = PBVSController(cfg, goal), PBVSController(cfg, goal)
    cached.reset(0.0)
    fresh.reset(0.0)
    qs = interior(60)
    T = camera_object(qs[0])
    for k, q in enumerate(qs):
        if k % 3 == 0:
            T = camera_object(q)  # a new estimate every third tick, as camera 30 Hz / control 100 Hz
        a = cached.step(q, T, 0.01 * k)
        b = fresh.step(q, T.tolist(), 0.01 * k)  # a list: never the cached bytes path
        np.testing.assert_array_equal(a.joint_velocities, b.joint_velocities)
        np.testing.assert_array_equal(a.error, b.error)
        assert a.status == b.status
    # an estimate changed in place after a step is checked again (its new bytes miss the cache)
    T[0, 3] = np.nan
    with pytest.raises(ControlError, match="finite"):
        cached.step(qs[-1], T, 1.0)
    # a new goal: the same estimate gives the error toward the new goal
    cached.set_desired(camera_object(qs[0]))
    T_ok = camera_object(qs[1])
    out = cached.step(qs[1], T_ok, 1.0)
    np.testing.assert_allclose(out.error, pbvs_error(T_ok, camera_object(qs[0]), np.eye(4)), atol=1e-15)


def _roll_block_general(X, c123, s123, w):
    """The reference for control._waist_roll_block: four general one-sided Jacobi sweeps of the two columns (the
    form it had before its first sweep was written out on the columns' zeros)."""
    p0, p1, p2 = -X, 0.0, w
    r0, r1, r2 = 0.0, -w * s123, w * c123
    c, s = 1.0, 0.0
    eps = float(np.finfo(np.float64).eps)
    for _ in range(4):
        alpha, beta = p0 * p0 + p1 * p1 + p2 * p2, r0 * r0 + r1 * r1 + r2 * r2
        gamma = p0 * r0 + p1 * r1 + p2 * r2
        if abs(gamma) <= eps * math.sqrt(alpha * beta):
            break
        zeta = (beta - alpha) / (2.0 * gamma)
        t = math.copysign(1.0 / (abs(zeta) + math.hypot(1.0, zeta)), zeta)
        cs = 1.0 / math.sqrt(1.0 + t * t)
        sn = cs * t
        p0, p1, p2, r0, r1, r2 = (
            cs * p0 - sn * r0, cs * p1 - sn * r1, cs * p2 - sn * r2,
            sn * p0 + cs * r0, sn * p1 + cs * r1, sn * p2 + cs * r2,
        )  # fmt: skip
        c, s = c * cs - s * sn, s * cs + c * sn
    else:
        alpha, beta = p0 * p0 + p1 * p1 + p2 * p2, r0 * r0 + r1 * r1 + r2 * r2
    return c, s, [p0, p1, p2], [r0, r1, r2], math.sqrt(alpha), math.sqrt(beta)


def test_the_waist_roll_block_is_the_general_jacobi_sweeps_bit_for_bit():
    # the written-out first sweep must give the very floats of the general one (signs of zeros included) on the
    # arm's configurations, on special angles and on the degenerate blocks (zero columns, X = +-0)
    from crs_pbvs.control import _waist_roll_block

    def bits(values):
        flat = [values[0], values[1], *values[2], *values[3], values[4], values[5]]
        return np.array(flat).tobytes()

    cases = []
    for q in np.concatenate([interior(500), 0.02 * RNG.standard_normal((50, 5))]):
        _, _, _, _, c123, s123, X, *_ = kinematics.arm_values(q.tolist())
        cases += [(X, c123, s123, w) for w in (1.0, 0.3, 2.5)]
    angles = [0.0, -0.0, math.pi / 2, -math.pi / 2, math.pi, 1e-9, 0.7]
    for X in (0.0, -0.0, 1e-300, -1e-12, 0.3, -0.45, 5.0):
        for a in angles:
            for w in (1.0, 1e-8, 0.0):
                cases.append((X, math.cos(a), math.sin(a), w))
    for X, c123, s123, w in cases:
        case = (X, c123, s123, w)
        assert bits(_waist_roll_block(*case)) == bits(_roll_block_general(*case)), case
    assert len(cases) > 1500
