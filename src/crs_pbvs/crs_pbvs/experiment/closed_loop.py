"""The ROS-free closed-loop check: arm kinematics + camera + an estimator + the PBVS law, at fixed rates.

A test tool over the same core functions the nodes use (``crs_robot_sim.integrator.euler_step_values``, the
Euler step of ``integrate_joints`` on trusted floats, ``crs_vision_sim.sensor.image_features`` as its
checked-once ``FeatureProjector``, the estimators of ``crs_pose_estimation`` and
:class:`crs_pbvs.control.PBVSController`, stepped by ``step_values``: its ``step`` on the loop's own joint angles
as floats, checked once at the start), so that the law is tested in seconds without DDS.

Timing. Control ticks are ``t_n = n / control_rate``. At each tick the controller sees the latest pose
estimate, its command is integrated over one control period (saturation and joint-limit clamping in the
integrator), and the arm moves linearly in joint space over that period. Images are taken at
``t = k / camera_rate`` with the arm where it is at that instant (interpolated inside the period, exact
for the Euler step), stamped with that time and estimated at once; the estimate is used from the next
control tick on. An estimator failure (``EstimationError``) is counted and leaves the previous estimate
in use until it is older than ``estimate_timeout``, after which the controller gets no estimate
(``NO_ESTIMATE``, zero velocity). ``estimator="exact"`` feeds the true pose (for testing the law alone).

Faults (``scenario.faults``, :mod:`crs_vision_sim.faults`), as in the node graph: the images go through a
:class:`~crs_vision_sim.faults.FaultInjector` (occlusion, outliers, dropped frames; a dropped frame is
not estimated: recorded with the features it would have had and a NaN estimate); the estimator is made with
the camera it is told about (:func:`~crs_vision_sim.faults.estimator_camera`) and the controller with the
configured hand-eye transform, while the images and the arm use the true ones. With ``latency`` L an
estimate of the image of time t_img reaches the controller at the first tick t > t_img + L (L = 0: the
next tick, as without faults); its age, which ``estimate_timeout`` bounds, is counted from the image
time (the estimate's stamp).
"""

from __future__ import annotations

import dataclasses
import math
import struct
from array import array
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

import crs_robot_sim.kinematics as kinematics
from crs_common.se3 import inverse, thetau_many
from crs_common.validation import CrsValueError, FloatArray
from crs_robot_sim.integrator import euler_step_values
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.faults import DelayLine, FaultInjector, estimator_camera
from crs_vision_sim.object_model import CUBE_POINTS
from crs_vision_sim.sensor import FeatureProjector, image_features

from ..control import ControlError, ControllerConfig, ControlStatus, PBVSController
from .scenario import Scenario

#: Estimator name that feeds the true ``T_camera_object`` to the controller (no estimation at all).
EXACT = "exact"


@dataclass(frozen=True)
class Trajectory:
    """Everything recorded along a run. Control-rate arrays have K rows, camera-rate arrays F rows."""

    t: FloatArray  # (K,) s, control ticks
    q: FloatArray  # (K, 5) rad, at the tick
    qdot_command: FloatArray  # (K, 5) rad/s, the controller's command
    qdot: FloatArray  # (K, 5) rad/s, what the integrator applied over the following period
    error: FloatArray  # (K, 6) the controller's error (from the estimate); NaN without an estimate
    true_error: FloatArray  # (K, 6) the error of the true pose at the tick
    status: tuple[ControlStatus, ...]  # (K,)
    condition_number: FloatArray  # (K,)
    at_limit: FloatArray  # (K, 5) bool as float: the integrator held the joint at a limit
    t_camera: FloatArray  # (F,) s, image stamps
    T_camera_object_true: FloatArray  # (F, 4, 4)
    T_camera_object_estimated: FloatArray  # (F, 4, 4), NaN where the estimator failed
    features: FloatArray  # (F, N, 2) px, NaN rows for points not visible


@dataclass(frozen=True)
class ClosedLoopResult:
    """Summary of a run. Errors are ``||t||`` (m) and theta (rad) of ``T_Ed_E``."""

    converged: bool  # the controller reported convergence at the end of the run
    time_to_converge: float | None  # s from the start to the (last) convergence, None if never
    final_translation_error: float  # m, of the true pose at the end
    final_rotation_error: float  # rad, of the true pose at the end
    final_estimated_translation_error: float  # m, as the controller saw it
    final_estimated_rotation_error: float  # rad
    left_image: bool  # some object point was not visible in some image
    min_visible_points: int
    hit_joint_limit: bool  # the integrator clamped a joint at a limit at least once
    max_limit_violation: float  # rad, largest excursion beyond the limits (0 by construction)
    estimation_failures: int
    status_counts: dict[str, int]
    command_rms_after_convergence: float  # rad/s, RMS of the command over the settled part of the run
    settled_from: float  # s, start of that part (convergence time, or the last quarter of the run)
    lyapunov_increases: int  # control ticks where ||e_true||^2 increased by more than 1e-12
    #: s from the start after which the TRUE error stays within the tolerances to the end (None: never);
    #: with pixel noise the controller's own test may never pass while this does
    true_time_to_converge: float | None = None
    dropped_frames: int = 0  # frames not delivered (drop fault)
    outlier_points: int = 0  # points displaced by the outlier fault, over the run


@dataclass(frozen=True)
class ClosedLoopRun:
    trajectory: Trajectory
    result: ClosedLoopResult
    scenario: Scenario
    T_cameradesired_object: FloatArray


def _make_estimator(name: str, camera: PinholeCamera, object_points: FloatArray, options: dict[str, Any]) -> Any:
    from crs_pose_estimation import make_estimator  # the estimator package owns the names

    return make_estimator(name, camera, object_points, **options)


def _estimation_error() -> type[Exception]:
    from crs_pose_estimation import EstimationError

    return EstimationError


def run_closed_loop(
    scenario: Scenario,
    config: ControllerConfig | None = None,
    *,
    estimator: str | None = None,
    estimator_options: dict[str, Any] | None = None,
    camera: PinholeCamera | None = None,
    object_points: FloatArray = CUBE_POINTS,
    desired_from_image: bool = False,
    estimate_timeout: float = 0.5,
    stop_when_converged: bool = False,
) -> ClosedLoopRun:
    """Servo the simulated arm as ``scenario`` says; returns the trajectory and its summary.

    ``config`` defaults to :class:`ControllerConfig` with the scenario's gain and convergence
    tolerances; ``estimator`` overrides the scenario's (``"exact"``: the true pose) and
    ``estimator_options`` go to ``make_estimator``. With
    ``desired_from_image`` the desired pose is estimated by the same estimator from the desired image
    (the paper's procedure, so that a biased estimator is biased at both ends); otherwise it is the
    true ``scenario.T_cameradesired_object``. ``stop_when_converged`` ends the run at convergence.
    """
    if not isinstance(scenario, Scenario):
        raise ControlError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    if not (math.isfinite(estimate_timeout) and estimate_timeout > 0):
        raise ControlError(f"estimate_timeout: expected a finite time > 0 s, got {estimate_timeout!r}")
    cam = PinholeCamera() if camera is None else camera
    name = scenario.estimator if estimator is None else estimator
    cfg = config or ControllerConfig(
        gain=scenario.gain,
        convergence_translation=scenario.convergence_translation,
        convergence_rotation=scenario.convergence_rotation,
    )
    rng = np.random.default_rng(scenario.seed)
    noise = scenario.pixel_noise
    model: Any = scenario.projection_model
    points = np.asarray(object_points, dtype=np.float64)
    T_B_O = scenario.T_base_object
    T_E_C = scenario.T_tool0_camera  # true: the arm carries it
    T_E_C_told = scenario.T_tool0_camera_configured  # what the controller is told (hand_eye_error)
    cam_told = estimator_camera(cam, scenario.faults)  # what the estimator is told (calibration errors)
    injector = FaultInjector(scenario.faults, scenario.seed)
    latency = scenario.faults.latency
    in_flight: DelayLine[tuple[FloatArray, float, FloatArray | None]] = DelayLine()

    true_pose = _TruePose(T_E_C, T_B_O)

    est: Any = None
    failure: type[Exception] = CrsValueError
    if name != EXACT:
        est = _make_estimator(name, cam_told, points, dict(estimator_options or {}))
        failure = _estimation_error()
    T_Cd_O = scenario.T_cameradesired_object
    if desired_from_image:
        if est is None:
            raise ControlError("desired_from_image: needs an estimator, got estimator='exact'")
        uv_d = image_features(cam, T_Cd_O, points, model, noise, rng)
        T_Cd_O = _make_estimator(name, cam_told, points, dict(estimator_options or {})).estimate(
            uv_d, 0.0
        ).T_camera_object
    T_Ed_B = T_E_C @ T_Cd_O @ inverse(T_B_O, check=False)  # the true desired tool0 pose in base_link, inverted
    controller = PBVSController(cfg, T_Cd_O, T_E_C_told)
    controller.reset(0.0)
    if est is not None:
        est.reset()

    dt = 1.0 / scenario.control_rate
    n_ticks = math.floor(scenario.duration * scenario.control_rate + 1e-9) + 1
    dt_cam = 1.0 / scenario.camera_rate
    lim = cfg.limits
    lim_rows, vmax_values = lim.tolist(), cfg.vmax.tolist()

    # the state as floats from here on: the scenario's start checked once (finite, (5,)), then the integrator's output
    q_values: list[float] = _initial_joints(scenario.initial_joint_positions)
    n_points = len(points)
    n_frames = math.ceil(n_ticks * dt / dt_cam) + 2  # an upper bound of the images taken (trimmed at the end)
    # the records: control-rate rows appended to flat float buffers (viewed as arrays once at the end), camera-rate
    # ones preallocated (filled per image, trimmed to what was reached)
    rec_q = array("d")  # flat: 5 floats per tick (viewed as (K, 5) at the end)
    rec_cmd = array("d")
    rec_qdot = array("d")
    rec_e = array("d")  # the errors' float64 bytes, 6 per tick
    rec_cond: list[float] = []
    rec_lim = array("d")  # the at-limit flags as 0.0 / 1.0
    rec_status: list[ControlStatus] = []
    cam_t = np.empty(n_frames)
    cam_true = np.empty((n_frames, 4, 4))
    cam_est = np.empty((n_frames, 4, 4))
    cam_uv = np.empty((n_frames, n_points, 2))
    project = FeatureProjector(cam, points, model, noise, rng).project  # camera, points, model checked once
    image_faults = scenario.faults.image_faults  # without them the injector would hand every frame on unchanged
    step = controller.step_values  # PBVSController.step on the trusted floats, without the ControlOutput
    converged_status = ControlStatus.CONVERGED
    latest: FloatArray | None = None
    latest_cov: FloatArray | None = None  # the estimate's covariance over [x y z w_x w_y w_z], where it has one
    latest_t = -math.inf
    failures = 0
    k_cam = 0
    ticks = 0
    stopped = False
    t_next_img = 0.0  # k_cam * dt_cam

    for n in range(n_ticks):
        t = n * dt
        if in_flight:
            for T_arrived, t_arrived, cov_arrived in in_flight.pop_due(t - 1e-12, strict=True):
                latest, latest_t, latest_cov = T_arrived, t_arrived, cov_arrived
        if latest is not None and t - latest_t <= estimate_timeout:
            x, status, e, cond = step(q_values, latest, t, latest_cov)[:4]
        else:
            x, status, e, cond = step(q_values, None, t, None)[:4]
        # the Euler step on floats (limits checked by the config); the true error is evaluated after the run
        q_next, qdot, at_limit = euler_step_values(q_values, x, dt, lim_rows, vmax_values)
        if not math.isfinite(sum(q_next)):  # the check of q that PBVSController.step makes (one NaN: a NaN sum)
            raise ControlError(f"q: expected finite joint angles (rad) after the step at t = {t} s, got {q_next}")
        rec_q.extend(q_values)
        rec_cmd.extend(x)
        rec_qdot.extend(qdot)
        rec_e.frombytes(e.tobytes())  # (a C-contiguous float64 (6,) array: its 6 values)
        rec_status.append(status)
        rec_cond.append(cond)
        rec_lim.extend(at_limit)
        ticks = n + 1
        if stop_when_converged and status is converged_status:
            stopped = True
            break
        # images taken during [t, t + dt), estimated at once
        while t_next_img < t + dt - 1e-12:
            t_img = t_next_img
            since = t_img - t  # s into the period: q + since * qdot on floats
            T_true = true_pose([qi + since * vi for qi, vi in zip(q_values, qdot, strict=True)])
            uv = project(T_true)  # a rigid transform by construction: no per-frame re-validation
            dropped = False
            if image_faults:
                frame = injector.apply(uv)
                uv, dropped = frame.image_points, frame.dropped
            cov = None
            if dropped:
                T_est = np.full((4, 4), np.nan)
            elif est is None:
                T_est = T_true
            else:
                try:
                    estimate = est.estimate(uv, t_img)
                    T_est = np.asarray(estimate.T_camera_object, dtype=np.float64)
                    cov = estimate.covariance_fixed_axes
                except failure:
                    T_est = np.full((4, 4), np.nan)
                    failures += 1
            if np.isfinite(T_est).all():
                in_flight.push(t_img + latency, (T_est, t_img, cov))
            cam_t[k_cam] = t_img
            cam_true[k_cam] = T_true
            cam_est[k_cam] = T_est
            cam_uv[k_cam] = uv
            k_cam += 1
            t_next_img = k_cam * dt_cam
        q_values = q_next
    q = np.array(q_values)

    # the largest excursion beyond the limits over the configurations after each completed step: the next
    # ticks' and, when the run was not stopped at convergence, the last one
    n_joints = kinematics.N_JOINTS
    q_rows = np.frombuffer(rec_q).reshape(ticks, n_joints)
    after = q_rows[1:ticks] if stopped else np.vstack([q_rows[1:ticks], q[None, :]])
    max_violation = max(0.0, float(np.max(np.maximum(lim[:, 0] - after, after - lim[:, 1])))) if len(after) else 0.0
    traj = Trajectory(
        t=np.arange(ticks, dtype=np.float64) * dt,
        q=q_rows,
        qdot_command=np.frombuffer(rec_cmd).reshape(ticks, n_joints),
        qdot=np.frombuffer(rec_qdot).reshape(ticks, n_joints),
        error=np.frombuffer(rec_e).reshape(ticks, 6),
        true_error=true_errors(q_rows, T_Ed_B),
        status=tuple(rec_status),
        condition_number=np.array(rec_cond, dtype=np.float64),
        at_limit=np.frombuffer(rec_lim).reshape(ticks, n_joints),
        t_camera=cam_t[:k_cam],
        T_camera_object_true=cam_true[:k_cam],
        T_camera_object_estimated=cam_est[:k_cam],
        features=cam_uv[:k_cam],
    )
    result = dataclasses.replace(
        _summarise(traj, controller, failures, max_violation, cfg),
        dropped_frames=injector.dropped,
        outlier_points=injector.outliers,
    )
    return ClosedLoopRun(traj, result, scenario, T_Cd_O)


def _initial_joints(q: Any) -> list[float]:
    """The scenario's start (5,) rad as floats, checked once (finite; the scenario checked its limits)."""
    try:
        return kinematics.joint_values(q)
    except kinematics.KinematicsError as exc:
        raise ControlError(str(exc)) from exc


class _TruePose:
    """``T_camera_object = (T_B_E(q) T_E_C)^-1 T_B_O`` for trusted joint angles (floats), as a (4, 4) array: the
    camera's true view of the object, on Python floats (``R_E_O = R_B_E^T R_B_O``, ``t_E_O = R_B_E^T (t_B_O -
    t_B_E)``, then ``T_C_E T_E_O``), the rigid transforms ``T_E_C`` (tool0 -> camera) and ``T_B_O`` fixed per run."""

    def __init__(self, T_E_C: FloatArray, T_B_O: FloatArray) -> None:
        self._T_C_E = inverse(T_E_C, check=False)[:3].tolist()
        self._T_B_O = T_B_O[:3].tolist()

    def __call__(self, q: list[float]) -> FloatArray:
        (a00, a01, a02, ax), (a10, a11, a12, ay), (a20, a21, a22, az), _ = kinematics.forward_kinematics_values(q)
        (o00, o01, o02, ox), (o10, o11, o12, oy), (o20, o21, o22, oz) = self._T_B_O
        dx, dy, dz = ox - ax, oy - ay, oz - az
        # rows of R_E_O = R_B_E^T R_B_O (column i of R_B_E dotted with the columns of R_B_O) and t_E_O
        e = [
            (b0 * o00 + b1 * o10 + b2 * o20, b0 * o01 + b1 * o11 + b2 * o21, b0 * o02 + b1 * o12 + b2 * o22,
             b0 * dx + b1 * dy + b2 * dz)
            for b0, b1, b2 in ((a00, a10, a20), (a01, a11, a21), (a02, a12, a22))
        ]  # fmt: skip
        (e00, e01, e02, ex), (e10, e11, e12, ey), (e20, e21, e22, ez) = e
        (c00, c01, c02, cx), (c10, c11, c12, cy), (c20, c21, c22, cz) = self._T_C_E
        # T_C_E T_E_O, row by row, packed into a read-only (4, 4) float64 array (a third of np.array of nested lists)
        return np.frombuffer(
            _pack_4x4(
                c00 * e00 + c01 * e10 + c02 * e20, c00 * e01 + c01 * e11 + c02 * e21, c00 * e02 + c01 * e12 + c02 * e22,
                c00 * ex + c01 * ey + c02 * ez + cx,
                c10 * e00 + c11 * e10 + c12 * e20, c10 * e01 + c11 * e11 + c12 * e21, c10 * e02 + c11 * e12 + c12 * e22,
                c10 * ex + c11 * ey + c12 * ez + cy,
                c20 * e00 + c21 * e10 + c22 * e20, c20 * e01 + c21 * e11 + c22 * e21, c20 * e02 + c21 * e12 + c22 * e22,
                c20 * ex + c21 * ey + c22 * ez + cz,
                0.0, 0.0, 0.0, 1.0,
            )
        ).reshape(4, 4)  # fmt: skip


_pack_4x4 = struct.Struct("=16d").pack


def true_errors(q: FloatArray, T_Ed_B: FloatArray) -> FloatArray:
    """``[t; theta*u]`` (K, 6) of the true ``T_Ed_E = T_Ed_B T_B_E(q)`` for configurations q (K, 5), with
    ``T_Ed_B = T_E_C T_Cd_O T_O_B`` fixed per run: :func:`pbvs_error` of the true pose at each q
    (``T_E_C T_C_O = T_E_B T_B_O``), vectorised over the run."""
    T_Ed_E = T_Ed_B @ kinematics.forward_kinematics_many(q)
    return np.concatenate([T_Ed_E[:, :3, 3], thetau_many(T_Ed_E[:, :3, :3])], axis=1)


def _summarise(
    traj: Trajectory, controller: PBVSController, failures: int, max_violation: float, cfg: ControllerConfig
) -> ClosedLoopResult:
    last_e = traj.error[-1]
    last_true = traj.true_error[-1]
    visible = (~np.isnan(traj.features).any(axis=2)).sum(axis=1) if len(traj.features) else np.zeros(1, int)
    converged_at = controller.converged_at
    settled_from = converged_at if converged_at is not None else traj.t[-1] * 0.75
    settled = traj.t >= settled_from
    cmd = traj.qdot_command[settled]
    rms = float(np.sqrt(np.mean(np.sum(cmd**2, axis=1)))) if len(cmd) else 0.0
    V = np.sum(traj.true_error**2, axis=1)
    inside = (np.linalg.norm(traj.true_error[:, :3], axis=1) <= cfg.convergence_translation) & (
        np.linalg.norm(traj.true_error[:, 3:], axis=1) <= cfg.convergence_rotation
    )
    outside = np.flatnonzero(~inside)
    true_ttc: float | None = None
    if inside[-1]:
        first = 0 if outside.size == 0 else int(outside[-1]) + 1
        true_ttc = float(traj.t[first] - traj.t[0])
    return ClosedLoopResult(
        converged=traj.status[-1] is ControlStatus.CONVERGED,
        time_to_converge=controller.time_to_converge,
        final_translation_error=float(np.linalg.norm(last_true[:3])),
        final_rotation_error=float(np.linalg.norm(last_true[3:])),
        final_estimated_translation_error=float(np.linalg.norm(last_e[:3])),
        final_estimated_rotation_error=float(np.linalg.norm(last_e[3:])),
        left_image=bool(np.any(visible < traj.features.shape[1])) if len(traj.features) else False,
        min_visible_points=int(visible.min()),
        hit_joint_limit=bool(traj.at_limit.any()),
        max_limit_violation=max(0.0, max_violation),
        estimation_failures=failures,
        status_counts={s.value: n for s, n in Counter(traj.status).items()},  # (first-seen order, as before)
        command_rms_after_convergence=rms,
        settled_from=float(settled_from),
        lyapunov_increases=int(np.sum(np.diff(V) > 1e-12)),
        true_time_to_converge=true_ttc,
    )


def object_in_view(scenario: Scenario, q: FloatArray, camera: PinholeCamera | None = None) -> bool:
    """True when every object point is visible from configuration q (rad)."""
    cam = PinholeCamera() if camera is None else camera
    T_C_O = scenario.T_camera_object_at(q)
    P_c = T_C_O[:3, :3] @ CUBE_POINTS.T + T_C_O[:3, 3:4]
    return bool(cam.visible(P_c.T).all())


def random_initial_configurations(
    scenario: Scenario,
    count: int,
    rng: np.random.Generator,
    *,
    max_condition_number: float = 100.0,
    limit_clearance: float = 0.0,
    max_draws: int = 1_000_000,
) -> FloatArray:
    """``count`` configurations (count, 5) drawn uniformly inside the joint limits (shrunk by
    ``limit_clearance`` rad) from which the whole object is in view and the Jacobian's condition number
    is below ``max_condition_number`` (rejection sampling, at most ``max_draws`` draws)."""
    lo = kinematics.JOINT_LIMITS[:, 0] + limit_clearance
    hi = kinematics.JOINT_LIMITS[:, 1] - limit_clearance
    found: list[FloatArray] = []
    for _ in range(max_draws):
        q = rng.uniform(lo, hi)
        if object_in_view(scenario, q) and kinematics.condition_number(q) < max_condition_number:
            found.append(q)
            if len(found) == count:
                return np.array(found)
    raise ControlError(f"random_initial_configurations: expected {count} configurations, found {len(found)}")
