"""The law in closed loop, without DDS: arm + camera + each estimator + the PBVS controller.

What is judged (issue 4): convergence below 0.5 mm / 0.5 deg from the default scenario and from random
initial configurations with every estimator, joint limits never exceeded, the object in view in the
default scenario, ||e||^2 decreasing along noise-free runs, and a bounded error without chattering at
1 px of pixel noise.
"""

import dataclasses

import numpy as np
import pytest

from crs_pbvs.control import ControlError, ControllerConfig, ControlStatus
from crs_pbvs.experiment import closed_loop
from crs_pbvs.experiment.closed_loop import EXACT, random_initial_configurations, run_closed_loop
from crs_pbvs.experiment.scenario import load_scenario
from crs_pose_estimation import ESTIMATOR_NAMES, EstimationError
from crs_robot_sim.kinematics import JOINT_LIMITS

TOL_T = 0.0005  # m
TOL_R = np.radians(0.5)  # rad


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(None)


def assert_safe(run):
    q = run.trajectory.q
    assert np.all(q >= JOINT_LIMITS[:, 0]) and np.all(q <= JOINT_LIMITS[:, 1])
    assert run.result.max_limit_violation == 0.0


def assert_converged(run):
    r = run.result
    assert r.converged, r
    assert r.time_to_converge is not None and 0 < r.time_to_converge < run.scenario.duration
    assert r.true_time_to_converge is not None and r.true_time_to_converge <= r.time_to_converge + 1e-9
    assert r.final_translation_error <= TOL_T and r.final_rotation_error <= TOL_R


@pytest.mark.parametrize("estimator", ESTIMATOR_NAMES)
def test_the_default_scenario_converges_with_every_estimator(scenario, estimator):
    run = run_closed_loop(scenario, estimator=estimator)
    assert_converged(run)
    assert_safe(run)
    r = run.result
    assert not r.left_image and r.min_visible_points == 8
    assert not r.hit_joint_limit and r.estimation_failures == 0
    # the Lyapunov function of the true error never increases along the noise-free run
    assert r.lyapunov_increases == 0
    # and it really moved: from about 0.2 m and 52 deg away
    e0 = run.trajectory.true_error[0]
    assert np.linalg.norm(e0[:3]) > 0.1 and np.linalg.norm(e0[3:]) > np.radians(30)
    # once converged it stays converged and the command never exceeds its size at convergence: it holds
    # still (EKF: its covariance sizes the dead band) or keeps servoing toward zero error (no noise: no dead
    # band, issue 14)
    after = run.trajectory.t >= r.time_to_converge
    assert all(s is ControlStatus.CONVERGED for s, a in zip(run.trajectory.status, after, strict=True) if a)
    speed = np.linalg.norm(run.trajectory.qdot_command[after], axis=1)
    assert np.all(speed <= speed[0] * (1 + 1e-3)) and speed[-1] <= 0.5 * speed[0] + 1e-15


def test_without_noise_the_error_keeps_decaying_at_the_gain_to_the_floor(scenario):
    # issue 14, item 4: converged means "within tolerance", not "stop there"; 40 s of the default scenario
    run = run_closed_loop(scenario.replace(duration=40.0))
    r = run.result
    assert r.converged and r.time_to_converge is not None and r.time_to_converge < 15.0
    assert r.final_translation_error <= 1e-6 and r.final_rotation_error <= 1e-6
    tr = run.trajectory
    V = np.linalg.norm(tr.true_error, axis=1)
    i1, i2 = np.searchsorted(tr.t, [r.time_to_converge + 2.0, r.time_to_converge + 12.0])
    rate = np.log(V[i1] / V[i2]) / (tr.t[i2] - tr.t[i1])
    assert rate == pytest.approx(scenario.gain, rel=0.05)
    assert r.lyapunov_increases == 0


def test_the_error_decays_exponentially_at_the_gain(scenario):
    # far from velocity limits and singularities the closed loop is e(t) = e(0) exp(-lambda t)
    run = run_closed_loop(scenario.replace(gain=0.8, duration=4.0), estimator=EXACT)
    tr = run.trajectory
    V = np.linalg.norm(tr.true_error, axis=1)
    i1, i2 = np.searchsorted(tr.t, [1.0, 3.0])
    rate = np.log(V[i1] / V[i2]) / (tr.t[i2] - tr.t[i1])
    assert rate == pytest.approx(0.8, rel=0.05)


def test_near_a_joint_limit_the_arm_slows_down_instead_of_hitting_it(scenario):
    # a fast servo (gain 3) from a start where the shoulder runs down to its lower limit (0 rad)
    s = scenario.replace(initial_joint_positions=[0.978, 0.119, 0.44, 0.754, -0.803], gain=3.0, duration=6.0)
    margin = 0.05
    cfg = ControllerConfig(gain=3.0, joint_limit_margin=margin)
    run = run_closed_loop(s, cfg, estimator=EXACT, stop_when_converged=True)
    tr, r = run.trajectory, run.result
    assert_converged(run)
    assert_safe(run)
    assert "at_joint_limit" in r.status_counts and r.lyapunov_increases == 0
    assert not r.hit_joint_limit  # the integrator never had to clamp: the command itself respected the limit
    d = tr.q[:, 1] - JOINT_LIMITS[1, 0]  # shoulder's distance to its lower limit
    toward = tr.qdot_command[:, 1] < 0
    assert np.all(
        -tr.qdot_command[toward, 1] <= cfg.velocity_limits[1] * np.minimum(d[toward], margin) / margin + 1e-12
    )
    assert d.min() < 0.01  # it did get there
    # without the margin the same run drives the shoulder into its limit and the integrator clamps it
    hard = run_closed_loop(
        s, ControllerConfig(gain=3.0, joint_limit_margin=0.0), estimator=EXACT, stop_when_converged=True
    )
    assert hard.result.hit_joint_limit and hard.result.converged


def test_near_the_elbow_singularity_it_backs_out_slowly_or_halts(scenario):
    # scenario files refuse such starts (condition number >= 100), so the dataclass is replaced directly
    leaving = run_closed_loop(
        dataclasses.replace(scenario, initial_joint_positions=(0.24, 0.20, 0.05, -0.16, 0.54)),
        estimator=EXACT,
        stop_when_converged=True,
    )
    tr = leaving.trajectory
    assert tr.status[1] is ControlStatus.DECELERATING_SINGULARITY and tr.condition_number[1] > 300
    assert np.abs(tr.qdot_command).max() <= 1.0 + 1e-12  # never above the velocity limits
    assert_converged(leaving)
    for elbow in (0.02, 0.0):  # too close (condition number > 2 x the halt threshold) or exactly singular
        stuck = run_closed_loop(
            dataclasses.replace(scenario, initial_joint_positions=(0.24, 0.20, elbow, -0.16, 0.54), duration=1.0),
            estimator=EXACT,
        )
        assert set(stuck.trajectory.status[1:]) == {ControlStatus.HALTED_SINGULARITY}
        assert np.all(stuck.trajectory.qdot_command == 0.0)


def _cycle(n):
    return [ESTIMATOR_NAMES[i % len(ESTIMATOR_NAMES)] for i in range(n)]


def test_random_initial_configurations_converge(scenario):
    names = _cycle(6)
    qs = random_initial_configurations(scenario, len(names), np.random.default_rng(11))
    for q, name in zip(qs, names, strict=True):
        run = run_closed_loop(
            scenario.replace(initial_joint_positions=q.tolist()), estimator=name, stop_when_converged=True
        )
        assert run.result.converged, (q, name, run.result)
        assert run.result.final_translation_error <= TOL_T and run.result.final_rotation_error <= TOL_R
        assert_safe(run)


def _assert_many_converge(scenario, estimator, options=None):
    count = 12
    qs = random_initial_configurations(scenario, count, np.random.default_rng(2024))
    for q in qs:
        s = scenario.replace(initial_joint_positions=q.tolist())
        run = run_closed_loop(s, estimator=estimator, estimator_options=options, stop_when_converged=True)
        assert run.result.converged, (q, run.result)
        assert run.result.final_translation_error <= TOL_T and run.result.final_rotation_error <= TOL_R
        assert run.result.lyapunov_increases == 0, q
        assert_safe(run)


@pytest.mark.slow
@pytest.mark.parametrize(
    "estimator",
    [
        "posit",
        "posit_refined",
        "epnp",
        "ekf",
    ],
)
def test_many_random_initial_configurations_converge_with_every_estimator(scenario, estimator):
    _assert_many_converge(scenario, estimator)


@pytest.mark.slow
def test_many_random_initial_configurations_converge_with_the_ekf_without_its_gate(scenario):
    _assert_many_converge(scenario, "ekf", {"gate_probability": None})


_NOISY_RUNS: dict = {}


def _noisy_run(scenario, estimator, options=None, config=None):
    """The 1 px run of an estimator, shared by the tests of this module (each run costs a few seconds)."""
    key = (estimator, repr(options), repr(config))
    if key not in _NOISY_RUNS:
        _NOISY_RUNS[key] = run_closed_loop(
            scenario.replace(pixel_noise=1.0, seed=0), config, estimator=estimator, estimator_options=options
        )
    return _NOISY_RUNS[key]


def _settled_figures(run, after=15.0):
    tr = run.trajectory
    late = tr.t >= after
    e = tr.true_error[late]
    cmd = tr.qdot_command[late]
    return (
        float(np.max(np.linalg.norm(e[:, :3], axis=1))),
        float(np.max(np.linalg.norm(e[:, 3:], axis=1))),
        float(np.sqrt(np.mean(np.sum(cmd**2, axis=1)))),
        float(np.max(np.abs(tr.qdot_command))),
    )


@pytest.mark.parametrize(
    ("estimator", "options"),
    [
        ("posit", None),
        ("posit_refined", None),
        ("epnp", None),
        ("ekf", None),
        pytest.param("ekf", {"gate_probability": None}, id="ekf-without-gate"),
    ],
)
def test_with_one_pixel_of_noise_the_error_stays_bounded_without_chattering(scenario, estimator, options):
    run = _noisy_run(scenario, estimator, options)
    assert_safe(run)
    assert not run.result.left_image
    t_max, r_max, rms, peak = _settled_figures(run)
    # bounded by what the estimator allows: its per-image error is ~2-3 mm; the loop averages it down, so
    # the true error even ends inside the tolerances (while the noisy estimate of it does not)
    assert t_max < 1e-3 and r_max < np.radians(0.2)
    assert run.result.true_time_to_converge is not None and run.result.true_time_to_converge < 18.0
    # no chattering: the settled command is a small fraction of the transient's and of the speed limits
    assert rms < 0.05 * peak and rms < 0.015


def test_a_failing_estimator_stops_the_arm_with_no_estimate(scenario, monkeypatch):
    class FailsAfterAWhile:
        def __init__(self):
            self.inner = closed_loop._make_estimator("epnp", *self.args)
            self.count = 0

        def reset(self, T_camera_object=None, stamp=None):
            self.inner.reset()

        def estimate(self, image_points, stamp):
            self.count += 1
            if self.count > 15:
                raise EstimationError("synthetic failure")
            return self.inner.estimate(image_points, stamp)

    def make(name, camera, points, options):
        FailsAfterAWhile.args = (camera, points, options)
        return FailsAfterAWhile()

    real = closed_loop._make_estimator
    monkeypatch.setattr(closed_loop, "_make_estimator", lambda *a: make(*a) if a[0] == "flaky" else real(*a))
    run = run_closed_loop(scenario.replace(duration=2.0), estimator="flaky", estimate_timeout=0.2)
    r, tr = run.result, run.trajectory
    assert r.estimation_failures == len(tr.t_camera) - 15
    last_good = tr.t_camera[14]
    stale = tr.t > last_good + 0.2 + 1e-9
    assert all(s is ControlStatus.NO_ESTIMATE for s, late in zip(tr.status, stale, strict=True) if late)
    assert np.all(tr.qdot_command[stale] == 0.0)
    assert np.ptp(tr.q[stale], axis=0).max() == 0.0  # the arm stands still
    moving = (tr.t > 0.05) & (tr.t <= last_good)
    assert np.all(np.linalg.norm(tr.qdot_command[moving], axis=1) > 0)


def test_the_desired_pose_can_come_from_the_desired_image(scenario):
    run = run_closed_loop(scenario, estimator="posit_refined", desired_from_image=True, stop_when_converged=True)
    assert_converged(run)
    with pytest.raises(ControlError, match="desired_from_image"):
        run_closed_loop(scenario, estimator=EXACT, desired_from_image=True)


def test_a_custom_configuration_is_used(scenario):
    cfg = ControllerConfig(gain=1.5, convergence_translation=0.002, convergence_rotation=np.radians(1.0))
    fast = run_closed_loop(scenario, cfg, estimator=EXACT, stop_when_converged=True)
    slow = run_closed_loop(scenario, estimator=EXACT, stop_when_converged=True)
    assert fast.result.time_to_converge < slow.result.time_to_converge / 2
    r = fast.result
    assert r.converged and r.final_translation_error <= 0.002 and r.final_rotation_error <= np.radians(1.0)
    assert r.final_translation_error > TOL_T  # it stopped at the looser tolerance


def test_bad_arguments_are_rejected(scenario):
    with pytest.raises(ControlError, match="scenario"):
        run_closed_loop({"gain": 1.0})  # type: ignore[arg-type]
    with pytest.raises(ControlError, match="estimate_timeout"):
        run_closed_loop(scenario, estimate_timeout=0.0)
    with pytest.raises(EstimationError, match="estimator"):
        run_closed_loop(scenario, estimator="bogus")


# -- the EKF near gimbal lock (its state's angles live in a local ZYX chart) --------------------------


def _euler_alpha(T):
    return float(np.arcsin(np.clip(-T[2, 0], -1.0, 1.0)))


def test_the_ekf_converges_from_a_start_near_gimbal_lock(scenario):
    # a random start where the object is seen at alpha ~ 87 deg (the EKF with global ZYX angles locked out here)
    s = scenario.replace(initial_joint_positions=[0.034, 0.015, 1.92, -0.398, -0.037])
    run = run_closed_loop(s, estimator="ekf", stop_when_converged=True)
    tr = run.trajectory
    assert max(abs(_euler_alpha(T)) for T in tr.T_camera_object_true) > np.radians(85)
    assert_converged(run)
    assert_safe(run)
    assert run.result.estimation_failures == 0 and run.result.lyapunov_increases == 0
    # and the estimate tracked the truth all along (no gated-out stretch where it drifted)
    err = np.linalg.norm(tr.T_camera_object_estimated[:, :3, 3] - tr.T_camera_object_true[:, :3, 3], axis=1)
    assert err[5:].max() < 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_the_ekf_with_one_pixel_of_noise_settles_for_other_seeds(scenario, seed):
    run = run_closed_loop(scenario.replace(pixel_noise=1.0, seed=seed), estimator="ekf")
    assert_safe(run)
    assert not run.result.left_image and run.result.estimation_failures == 0
    t_max, r_max, rms, peak = _settled_figures(run, after=18.0)
    assert t_max < 1e-3 and r_max < np.radians(0.2)
    assert run.result.true_time_to_converge is not None and run.result.true_time_to_converge < 18.0
    assert rms < 0.05 * peak and rms < 0.015


@pytest.mark.parametrize("estimator", ["posit", "ekf"])
def test_with_noise_the_dead_band_does_not_chatter_more_than_the_hold_at_the_tolerance(scenario, estimator):
    # issue 14, item 4: the band sized from the noise; the baseline is the former hold at the tolerance
    # (hold_sigmas huge: the band is the tolerance whatever the noise), run on the same images
    cfg = ControllerConfig(
        gain=scenario.gain,
        convergence_translation=scenario.convergence_translation,
        convergence_rotation=scenario.convergence_rotation,
    )
    band = _noisy_run(scenario, estimator).result  # run_closed_loop builds cfg itself: the shared run
    hold = _noisy_run(scenario, estimator, config=dataclasses.replace(cfg, hold_sigmas=1e9)).result
    assert band.command_rms_after_convergence <= hold.command_rms_after_convergence * (1 + 1e-9)
    assert band.true_time_to_converge is not None
    assert band.final_translation_error <= TOL_T and band.final_rotation_error <= TOL_R


def test_the_recorded_true_error_is_pbvs_error_of_the_true_pose(scenario):
    """The loop's closed form ``T_Ed_E = (T_E_C T_Cd_O T_O_B) T_B_E(q)`` against :func:`pbvs_error` of the true pose."""
    from crs_pbvs.control import pbvs_error

    run = run_closed_loop(scenario.replace(duration=1.0), estimator=EXACT)
    tr = run.trajectory
    for q, e in zip(tr.q[::7], tr.true_error[::7], strict=True):
        ref = pbvs_error(scenario.T_camera_object_at(q), run.T_cameradesired_object, scenario.T_tool0_camera)
        np.testing.assert_allclose(e, ref, rtol=0, atol=1e-12)


def test_the_vectorised_true_error_is_pbvs_error_over_random_configurations(scenario):
    """``true_errors`` (the loop's record, evaluated once after the run) against :func:`pbvs_error` of the true pose,
    row by row, with a hand-eye offset and configurations anywhere inside the joint limits (large errors too)."""
    from crs_common.se3 import inverse
    from crs_pbvs.control import pbvs_error

    s = dataclasses.replace(scenario, hand_eye=(0.01, -0.02, 0.05, 0.1, -0.2, 0.3))  # not a valid view: math only
    rng = np.random.default_rng(31)
    q = JOINT_LIMITS[:, 0] + rng.random((400, 5)) * (JOINT_LIMITS[:, 1] - JOINT_LIMITS[:, 0])
    T_E_C, T_Cd_O = s.T_tool0_camera, s.T_cameradesired_object
    errors = closed_loop.true_errors(q, T_E_C @ T_Cd_O @ inverse(s.T_base_object))
    assert errors.shape == (400, 6)
    for qi, e in zip(q, errors, strict=True):
        ref = pbvs_error(s.T_camera_object_at(qi), T_Cd_O, T_E_C)
        if abs(np.linalg.norm(ref[3:]) - np.pi) < 1e-6:  # theta = pi: u and -u are the same rotation
            continue
        np.testing.assert_allclose(e, ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize(
    "initial", [None, (0.978, 0.119, 0.44, 0.754, -0.803)], ids=["default", "into_the_shoulder_limit"]
)
def test_the_loop_is_the_public_step_and_integrator_tick_by_tick(scenario, initial):
    # run_closed_loop runs PBVSController.step_values on its own float state and euler_step_values; replaying
    # its recorded estimates through the public PBVSController.step and integrate_joints (arrays, checked every
    # tick) gives the same run bit for bit: commands, applied rates, states, errors, statuses, condition numbers
    from crs_pbvs.control import PBVSController
    from crs_robot_sim.integrator import JointLimits, integrate_joints

    s = scenario.replace(duration=3.0, pixel_noise=0.5)
    if initial is not None:
        s = s.replace(initial_joint_positions=initial, gain=3.0)
    cfg = ControllerConfig(gain=s.gain, joint_limit_margin=0.05)
    run = run_closed_loop(s, cfg, estimator="posit")  # POSIT: no covariance, so the recorded poses are all it saw
    tr = run.trajectory
    ctl = PBVSController(cfg, run.T_cameradesired_object, s.T_tool0_camera_configured)
    ctl.reset(0.0)
    limits = JointLimits.checked(cfg.limits, cfg.vmax)
    q = np.asarray(s.initial_joint_positions, dtype=np.float64)
    latest = None
    for n, t in enumerate(tr.t):
        arrived = np.flatnonzero(tr.t_camera < t - 1e-12)  # latency 0: an image's estimate from the next tick on
        if arrived.size:
            latest = tr.T_camera_object_estimated[arrived[-1]]
        out = ctl.step(q, latest, t)
        np.testing.assert_array_equal(tr.q[n], q)
        np.testing.assert_array_equal(tr.qdot_command[n], out.joint_velocities)
        np.testing.assert_array_equal(tr.error[n], out.error)
        assert tr.status[n] is out.status and tr.condition_number[n] == out.condition_number
        moved = integrate_joints(q, out.joint_velocities, 1.0 / s.control_rate, limits)
        np.testing.assert_array_equal(tr.qdot[n], moved.qdot)
        np.testing.assert_array_equal(tr.at_limit[n], moved.at_limit)
        q = moved.q
    if initial is not None:
        assert "at_joint_limit" in run.result.status_counts  # the joint-limit stage was exercised
