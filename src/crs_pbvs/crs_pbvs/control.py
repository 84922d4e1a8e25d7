"""The PBVS control law of the paper's section IV for the 5-DOF arm (eqs. (24)-(28)), with its safety layer.

Frames: ``E`` = ``tool0`` (the end effector), ``Ed`` = the desired ``tool0`` pose, ``C`` = the camera
(``camera_optical_frame``), ``Cd`` = the camera at the desired pose, ``O`` = the object, ``B`` =
``base_link``. ``T_a_b`` is the pose of b in a. No rclpy here: arrays in, arrays out.

**Error** (eqs. (24)-(26)). With the hand-eye transform ``T_E_C`` (the paper's ``T_E^E`` is a typo):

    T_Ed_E = (T_E_C T_Cd_O) (T_E_C T_C_O)^-1,        e = [t_Ed_E; theta*u(R_Ed_E)]   (m, rad)

``e = 0`` exactly when the camera sees the object as in the desired image.

**Law** (eqs. (27)-(28)). The object and the desired frame are fixed in ``base_link``, so
``d/dt t_Ed_E = R_Ed_B v_B`` and ``d/dt theta*u = L_w(theta*u) R_Ed_B w_B`` with ``L_w theta*u = theta*u``.
The proportional command in the desired frame is ``[v_Ed; w_Ed] = -lambda e`` (eq. (27)); the task
Jacobian ``blockdiag(R_B_Ed, R_B_Ed)`` turns it into the twist of the ``tool0`` origin in ``base_link``
(eq. (28); the paper's off-diagonal identity blocks are a typo), and the robot Jacobian ``J(q)`` of
``crs_robot_sim.kinematics`` (6x5) maps it to joint rates. A 5-joint arm cannot follow every 6-D twist,
so the joint rates solve the weighted, damped least-squares problem

    qdot = argmin ||W (A qdot + lambda e)||^2 + qdot^T (mu^2 I + H) qdot,    A = blockdiag(R_Ed_B) J(q)

with ``W = diag(1, 1, 1, w_r, w_r, w_r)`` (``w_r`` = ``rotation_weight``, m/rad: one radian of error
weighs as much as ``w_r`` metres), ``mu`` the damping and ``H >= 0`` the joint-limit penalty. The
damping is ``mu^2 = damping^2 (1 - (s_min / damping_threshold)^2)`` when the smallest singular value
``s_min`` of ``W J`` is below ``damping_threshold`` and zero otherwise (exact least squares away from
singularities). Whatever ``mu`` and ``H``, ``qdot = -lambda M A^T W^2 e`` with ``M`` positive
(semi)definite, so ``d/dt ||W e||^2 = 2 e^T W^2 A qdot <= 0``: with the default ``w_r = 1`` the Lyapunov
function ``||e||^2`` never increases in continuous time. Every later step (velocity limits, singularity
deceleration) scales the whole vector by a factor in [0, 1], which keeps the direction and the sign.

**Safety.** Joint limits: inside ``joint_limit_margin`` of a limit, the speed of a joint toward that
limit is capped at ``vmax_i d_i / margin`` (``d_i`` the distance to the limit), which falls linearly to
zero at the limit, so the joint slows down exponentially (rate ``vmax_i / margin``) and never passes
the limit for control periods up to ``margin / vmax_i``. The cap is met by raising that joint's
penalty ``H_i`` (closed form by Sherman-Morrison), so the other joints take over what it cannot do; a
joint at its limit is removed from the problem (its rate is exactly zero) while the others keep
servoing. A cap that joint interactions leave exceeded is met by scaling the whole vector.

Singularities: above ``singularity_decelerate`` the whole vector is scaled down linearly to zero at ``singularity_halt``
(condition number of ``W J``); when the command moves away from the singularity (the condition number
decreases along it) both thresholds are multiplied by ``singularity_leaving_factor``, as MoveIt Servo's
``leaving_singularity_threshold_multiplier``, so that the arm can back out. Near ``q = 0`` (elbow
straight, rank 4) the damping bounds the rates and the deceleration stops them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial.transform import Rotation

import crs_robot_sim.kinematics as kinematics
from crs_common.se3 import TransformError, check_transform, thetau
from crs_common.validation import CrsValueError, FloatArray, as_float_array

N_JOINTS = kinematics.N_JOINTS


class ControlError(CrsValueError):
    """Invalid input to the controller (wrong shape, NaN, a bad configuration value, time going back)."""


class ControlStatus(StrEnum):
    """What the controller did on a step (the order below is the priority when several apply)."""

    NO_ESTIMATE = "no_estimate"  # no pose estimate: zero velocity
    CONVERGED = "converged"  # error within the convergence tolerances
    HALTED_SINGULARITY = "halted_singularity"  # condition number above the halt threshold: zero velocity
    AT_JOINT_LIMIT = "at_joint_limit"  # a joint inside its limit margin moving toward the limit: slowed/blocked
    DECELERATING_SINGULARITY = "decelerating_singularity"  # condition number above the decelerate threshold
    SERVOING = "servoing"  # the plain law


def _positive(name: str, value: float, unit: str, *, allow_zero: bool = False) -> None:
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise ControlError(f"{name}: expected a finite value {'>=' if allow_zero else '>'} 0 {unit}, got {value!r}")


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the PBVS law and its safety layer (units in each comment).

    ``gain`` is the constant lambda of eq. (27). With ``adaptive_gain`` the gain follows ViSP's
    ``vpAdaptiveGain``: ``lambda(x) = (l0 - linf) exp(-slope x / (l0 - linf)) + linf`` with ``x`` the
    infinity norm of the error (m and rad mixed, as ViSP), ``l0 = gain_at_zero``, ``linf =
    gain_at_infinity`` and ``slope = gain_slope_at_zero`` (``-dlambda/dx`` at 0).
    """

    gain: float = 0.5  # 1/s, constant lambda
    adaptive_gain: bool = False
    gain_at_zero: float = 1.0  # 1/s, lambda(0)
    gain_at_infinity: float = 0.3  # 1/s, lambda(inf)
    gain_slope_at_zero: float = 10.0  # 1/s per unit of ||e||_inf
    #: s; ViSP's smooth start: the task error is ``e(t) - e(t0) exp(-(t - t0) / smooth_start_time)``,
    #: so the command starts at zero and rises smoothly. 0 disables it (the paper's law).
    smooth_start_time: float = 0.0
    velocity_limits: tuple[float, ...] = field(default_factory=lambda: tuple(kinematics.VELOCITY_LIMITS.tolist()))
    joint_limits: tuple[tuple[float, float], ...] = field(
        default_factory=lambda: tuple((float(lo), float(hi)) for lo, hi in kinematics.JOINT_LIMITS)
    )
    joint_limit_margin: float = 0.05  # rad; slow down inside this distance of a limit
    damping: float = 0.03  # mu at a singularity (same units as the singular values of W J)
    damping_threshold: float = 0.03  # sigma_min of W J below which damping rises to ``damping``
    rotation_weight: float = 1.0  # m/rad, w_r of W
    singularity_decelerate: float = 80.0  # condition number of W J where deceleration starts
    singularity_halt: float = 200.0  # condition number where the command reaches zero
    singularity_leaving_factor: float = 2.0  # thresholds are multiplied by this when leaving a singularity
    convergence_translation: float = 0.0005  # m, ||t_Ed_E||
    convergence_rotation: float = math.radians(0.5)  # rad, theta of R_Ed_E
    hold_at_convergence: bool = True  # PBVSController: command zero while converged
    resume_factor: float = 2.0  # PBVSController: leave the hold when an error exceeds factor * tolerance

    def __post_init__(self) -> None:
        for name, unit in (("gain", "1/s"), ("gain_at_zero", "1/s"), ("gain_at_infinity", "1/s")):
            _positive(name, getattr(self, name), unit)
        _positive("gain_slope_at_zero", self.gain_slope_at_zero, "1/s per unit error", allow_zero=True)
        _positive("smooth_start_time", self.smooth_start_time, "s", allow_zero=True)
        _positive("joint_limit_margin", self.joint_limit_margin, "rad", allow_zero=True)
        _positive("damping", self.damping, "", allow_zero=True)
        _positive("damping_threshold", self.damping_threshold, "", allow_zero=True)
        _positive("rotation_weight", self.rotation_weight, "m/rad")
        _positive("singularity_decelerate", self.singularity_decelerate, "")
        _positive("singularity_halt", self.singularity_halt, "")
        _positive("convergence_translation", self.convergence_translation, "m")
        _positive("convergence_rotation", self.convergence_rotation, "rad")
        if not self.singularity_halt > self.singularity_decelerate >= 1.0:
            raise ControlError(
                "singularity thresholds: expected 1 <= singularity_decelerate < singularity_halt, got "
                f"{self.singularity_decelerate} and {self.singularity_halt}"
            )
        if not (math.isfinite(self.singularity_leaving_factor) and self.singularity_leaving_factor >= 1.0):
            raise ControlError(
                f"singularity_leaving_factor: expected a value >= 1, got {self.singularity_leaving_factor}"
            )
        if not (math.isfinite(self.resume_factor) and self.resume_factor >= 1.0):
            raise ControlError(f"resume_factor: expected a value >= 1, got {self.resume_factor}")
        if (self.damping_threshold > 0) != (self.damping > 0):
            raise ControlError(
                "damping and damping_threshold: expected both > 0 (damped least squares) or both 0, got "
                f"{self.damping} and {self.damping_threshold}"
            )
        vmax = as_float_array(self.velocity_limits, (N_JOINTS,), "velocity_limits (rad/s)", ControlError)
        if np.any(vmax <= 0):
            raise ControlError(f"velocity_limits: expected values > 0 rad/s, got {vmax.tolist()}")
        lim = as_float_array(self.joint_limits, (N_JOINTS, 2), "joint_limits (rad)", ControlError)
        span = lim[:, 1] - lim[:, 0]
        if np.any(span <= 0):
            raise ControlError(f"joint_limits: expected min < max for every joint, got {lim.tolist()}")
        if np.any(2 * self.joint_limit_margin >= span):
            raise ControlError(
                f"joint_limit_margin: expected less than half of the smallest joint range ({span.min() / 2:.4f} rad), "
                f"got {self.joint_limit_margin}"
            )
        # normalise to tuples of floats (so that configs compare and hash by value)
        object.__setattr__(self, "velocity_limits", tuple(float(v) for v in vmax))
        object.__setattr__(self, "joint_limits", tuple((float(a), float(b)) for a, b in lim))

    @property
    def velocity_limits_array(self) -> FloatArray:
        return np.asarray(self.velocity_limits, dtype=np.float64)

    @property
    def joint_limits_array(self) -> FloatArray:
        return np.asarray(self.joint_limits, dtype=np.float64)

    def gain_for(self, error: ArrayLike) -> float:
        """lambda (1/s) for an error (6,): the constant gain, or vpAdaptiveGain of ``||e||_inf``."""
        if not self.adaptive_gain:
            return self.gain
        x = float(np.max(np.abs(np.asarray(error, dtype=np.float64))))
        a = self.gain_at_zero - self.gain_at_infinity
        if abs(a) <= np.finfo(float).eps:
            return self.gain_at_infinity
        return float(a * math.exp(-self.gain_slope_at_zero / a * x) + self.gain_at_infinity)

    def is_converged(self, error: ArrayLike, factor: float = 1.0) -> bool:
        """True when ``||t|| <= factor * convergence_translation`` and ``theta <= factor * convergence_rotation``."""
        e = np.asarray(error, dtype=np.float64)
        return bool(
            np.linalg.norm(e[:3]) <= factor * self.convergence_translation
            and np.linalg.norm(e[3:]) <= factor * self.convergence_rotation
        )


DEFAULT_CONFIG = ControllerConfig()


@dataclass(frozen=True)
class ControlOutput:
    """One step of the controller: the command and why it is what it is."""

    joint_velocities: FloatArray  # (5,) rad/s
    status: ControlStatus
    error: FloatArray  # (6,) [t (m); theta*u (rad)] of T_Ed_E; NaN when there is no estimate
    condition_number: float  # of W J(q) (inf at a singularity)
    gain: float  # lambda used, 1/s
    converged: bool
    velocity_scale: float = 1.0  # factor from the per-joint velocity limits, in (0, 1]
    singularity_scale: float = 1.0  # factor from the singularity deceleration, in [0, 1]
    damping: float = 0.0  # mu used
    limited_joints: tuple[bool, ...] = (False,) * N_JOINTS  # slowed or blocked by the joint-limit margin
    blocked_joints: tuple[bool, ...] = (False,) * N_JOINTS  # at a limit, removed from the problem (rate 0)

    @property
    def translation_error(self) -> float:
        """||t_Ed_E|| (m)."""
        return float(np.linalg.norm(self.error[:3]))

    @property
    def rotation_error(self) -> float:
        """theta of R_Ed_E (rad)."""
        return float(np.linalg.norm(self.error[3:]))


# -- the error, eqs. (24)-(26) ----------------------------------------------------------------------


def pbvs_error(T_camera_object: ArrayLike, T_cameradesired_object: ArrayLike, T_tool0_camera: ArrayLike) -> FloatArray:
    """The 6-vector ``[t; theta*u]`` of ``T_Ed_E = (T_E_C T_Cd_O)(T_E_C T_C_O)^-1`` (eqs. (24)-(26)).

    ``t`` (m) is the position of the current ``tool0`` origin in the desired ``tool0`` frame and
    ``theta*u`` (rad) the rotation vector of ``R_Ed_E`` from scipy, with theta in [0, pi] (the shorter
    way round). At exactly theta = pi, u and -u describe the same rotation and scipy's deterministic
    choice is kept; the law then turns either way, both of which reduce theta. When the current pose
    equals the desired one the error is exactly zero.
    """
    try:
        T_C_O = check_transform(T_camera_object, "T_camera_object")
        T_Cd_O = check_transform(T_cameradesired_object, "T_cameradesired_object")
        T_E_C = check_transform(T_tool0_camera, "T_tool0_camera")
    except TransformError as exc:
        raise ControlError(str(exc)) from exc
    return _pbvs_error(T_C_O, T_Cd_O, T_E_C)


def _inverse_rigid(T_a_b: FloatArray) -> FloatArray:
    T_b_a = np.eye(4)
    T_b_a[:3, :3] = T_a_b[:3, :3].T
    T_b_a[:3, 3] = -T_a_b[:3, :3].T @ T_a_b[:3, 3]
    return T_b_a


def _pbvs_error(T_C_O: FloatArray, T_Cd_O: FloatArray, T_E_C: FloatArray) -> FloatArray:
    """:func:`pbvs_error` on transforms already checked."""
    if np.array_equal(T_C_O, T_Cd_O):
        return np.zeros(6)  # exactly at the goal: exactly zero (the product below rounds to ~1e-16)
    T_Ed_E = (T_E_C @ T_Cd_O) @ _inverse_rigid(T_E_C @ T_C_O)
    return np.concatenate([T_Ed_E[:3, 3], thetau(T_Ed_E[:3, :3])])


# -- the law, eqs. (27)-(28) ------------------------------------------------------------------------


def _weights(config: ControllerConfig) -> FloatArray:
    return np.array([1.0, 1.0, 1.0, *(3 * [config.rotation_weight])])


def _weighted_condition(J: FloatArray, w: FloatArray) -> tuple[float, FloatArray]:
    s = np.asarray(np.linalg.svd(w[:, None] * J, compute_uv=False), dtype=np.float64)
    cond = float(s[0] / s[-1]) if s[-1] > 1e-12 * max(1.0, float(s[0])) else math.inf
    return cond, s


def _damped_solve(
    A: FloatArray, b: FloatArray, mu: float, penalty: FloatArray, active: NDArray[np.bool_]
) -> tuple[FloatArray, FloatArray]:
    """argmin ||A x - b||^2 + x^T (mu^2 I + diag(penalty)) x over the active joints (the others are 0).

    Returns x (5,) and the diagonal (5,) of ``(A^T A + mu^2 I + diag(penalty))^+`` on the active joints:
    adding ``dh`` to the penalty of joint i alone divides ``x_i`` by ``1 + dh * diag_i`` (Sherman-Morrison).
    """
    idx = np.flatnonzero(active)
    x = np.zeros(A.shape[1])
    diag = np.zeros(A.shape[1])
    if idx.size == 0:
        return x, diag
    A_a = A[:, idx]
    N = A_a.T @ A_a + np.diag(mu * mu + penalty[idx])
    N_inv = np.linalg.pinv(N, hermitian=True)
    x[idx] = N_inv @ (A_a.T @ b)
    diag[idx] = np.diag(N_inv)
    return x, diag


def _approach_caps(distance: FloatArray, vmax: FloatArray, margin: float) -> FloatArray:
    """Largest speed (rad/s) toward a limit ``distance`` rad ahead: ``vmax * d / margin`` inside the margin."""
    if margin <= 0:
        return np.where(distance > 0, np.inf, 0.0)
    return np.where(distance < margin, vmax * np.clip(distance, 0.0, None) / margin, np.inf)


def _velocity_scale(qdot: FloatArray, vmax: FloatArray) -> float:
    """Factor in (0, 1] that brings every joint within its speed limit (1 when none exceeds it)."""
    peak = float(np.max(np.abs(qdot) / vmax))
    return 1.0 if peak <= 1.0 else 1.0 / peak


def _check_error(error: ArrayLike, name: str = "error") -> FloatArray:
    e = as_float_array(error, (6,), f"{name} [t (m); theta*u (rad)]", ControlError)
    theta = float(np.linalg.norm(e[3:]))
    if theta > math.pi * (1 + 1e-9):
        raise ControlError(f"{name}: expected a rotation vector with theta <= pi rad, got theta = {theta:.6f} rad")
    return e


def compute_command(
    q: ArrayLike,
    error: ArrayLike,
    config: ControllerConfig | None = None,
    *,
    gain: float | None = None,
    task_error: ArrayLike | None = None,
) -> ControlOutput:
    """The stateless law with its safety layer: :func:`joint_velocities` with the reasons.

    ``q`` (5,) rad is the measured configuration, ``error`` (6,) the error of :func:`pbvs_error` (it
    fixes ``R_B_Ed = R_B_E(q) R_Ed_E^T``, the convergence test and the adaptive gain). ``task_error``
    (default ``error``) is what the proportional term acts on; the smooth start passes
    ``e(t) - e(t0) exp(-(t - t0)/tau)``. ``gain`` overrides the configured lambda (1/s).
    """
    cfg = DEFAULT_CONFIG if config is None else config
    qv = as_float_array(q, (N_JOINTS,), "q (joint angles, rad)", ControlError)
    e = _check_error(error)
    e_task = e if task_error is None else as_float_array(task_error, (6,), "task_error", ControlError)
    lam = cfg.gain_for(e) if gain is None else float(gain)
    _positive("gain", lam, "1/s")

    T_B_E = kinematics.forward_kinematics(qv)
    R_Ed_E = Rotation.from_rotvec(e[3:]).as_matrix()
    R_Ed_B = R_Ed_E @ T_B_E[:3, :3].T  # = (R_B_E R_Ed_E^T)^T
    J = kinematics.jacobian(qv)
    w = _weights(cfg)
    A = np.vstack([R_Ed_B @ J[:3], R_Ed_B @ J[3:]])  # d e / d q (rotation rows up to L_w)
    Aw = w[:, None] * A
    b = -lam * w * e_task
    cond, s = _weighted_condition(J, w)
    sigma_min = float(s[-1])
    mu = 0.0
    if cfg.damping > 0 and sigma_min < cfg.damping_threshold:
        mu = cfg.damping * math.sqrt(1.0 - (sigma_min / cfg.damping_threshold) ** 2)

    # joint-limit margins: inside the margin the speed toward the limit is capped at vmax * d / margin
    # (zero at the limit) by raising that joint's penalty; a joint at its limit is removed from the problem.
    lim = cfg.joint_limits_array
    vmax = cfg.velocity_limits_array
    margin = cfg.joint_limit_margin
    penalty = np.zeros(N_JOINTS)
    active = np.ones(N_JOINTS, dtype=bool)
    qdot, diag = _damped_solve(Aw, b, mu, penalty, active)
    for _ in range(4 * N_JOINTS):
        toward = np.where(qdot > 0, lim[:, 1] - qv, qv - lim[:, 0])  # distance to the limit ahead
        moving = active & (qdot != 0.0)
        at_limit = moving & (toward <= 1e-12)
        if at_limit.any():
            active &= ~at_limit
            qdot, diag = _damped_solve(Aw, b, mu, penalty, active)
            continue
        cap = _approach_caps(toward, vmax, margin)
        speed = np.abs(qdot) * _velocity_scale(qdot, vmax)  # what the joint will do after the scaling below
        excess = np.where(moving & (speed > cap * (1 + 1e-9)), speed / np.maximum(cap, 1e-300), 0.0)
        if not excess.any():
            break
        i = int(np.argmax(excess))
        if diag[i] <= 0:
            active[i] = False
        else:
            penalty[i] += (excess[i] - 1.0) / diag[i]
        qdot, diag = _damped_solve(Aw, b, mu, penalty, active)
    limited = (penalty > 0) | ~active

    # per-joint velocity limits: scale the whole vector (direction kept)
    velocity_scale = _velocity_scale(qdot, vmax)
    qdot = qdot * velocity_scale
    # whatever the interactions between joints left, no joint exceeds its cap (whole-vector scaling)
    cap = _approach_caps(np.where(qdot > 0, lim[:, 1] - qv, qv - lim[:, 0]), vmax, margin)
    over = np.abs(qdot) > cap
    if over.any():
        qdot = qdot * float(np.min(cap[over] / np.abs(qdot[over])))
        limited |= over

    # singularity: decelerate / halt on the condition number of W J
    singularity_scale = 1.0
    approaching = True
    norm = float(np.linalg.norm(qdot))
    if cfg.singularity_decelerate < cond < math.inf and norm > 0:
        ahead = qv + (1e-4 / norm) * qdot
        approaching = _weighted_condition(kinematics.jacobian(ahead), w)[0] > cond
    factor = 1.0 if approaching else cfg.singularity_leaving_factor
    lo, hi = factor * cfg.singularity_decelerate, factor * cfg.singularity_halt
    if cond >= hi:
        singularity_scale = 0.0
    elif cond > lo:
        singularity_scale = (hi - cond) / (hi - lo)

    qdot = qdot * singularity_scale
    converged = cfg.is_converged(e)
    if converged:
        status = ControlStatus.CONVERGED
    elif singularity_scale == 0.0:
        status = ControlStatus.HALTED_SINGULARITY
    elif limited.any():
        status = ControlStatus.AT_JOINT_LIMIT
    elif singularity_scale < 1.0:
        status = ControlStatus.DECELERATING_SINGULARITY
    else:
        status = ControlStatus.SERVOING
    return ControlOutput(
        joint_velocities=qdot + 0.0,  # no negative zeros
        status=status,
        error=e,
        condition_number=cond,
        gain=lam,
        converged=converged,
        velocity_scale=velocity_scale,
        singularity_scale=singularity_scale,
        damping=mu,
        limited_joints=tuple(bool(x) for x in limited),
        blocked_joints=tuple(bool(not x) for x in active),
    )


def joint_velocities(
    q: ArrayLike, error: ArrayLike, config: ControllerConfig | None = None, *, gain: float | None = None
) -> FloatArray:
    """Joint rates (5,) rad/s of the PBVS law (eqs. (27)-(28)) for configuration q (rad) and error (6,).

    ``qdot = -lambda M A^T W^2 e`` by damped least squares through the robot Jacobian, then the
    joint-limit margins, the per-joint velocity limits (whole-vector scaling) and the singularity
    deceleration of :class:`ControllerConfig`; zero for a zero error. See :func:`compute_command`.
    """
    return compute_command(q, error, config, gain=gain).joint_velocities


# -- the stateful controller the node holds -----------------------------------------------------------


class PBVSController:
    """The law over time: smooth start, the convergence hold and the time it took to converge.

    ``step(q, T_camera_object, t)`` computes the error of the latest estimate (``None``: no estimate,
    zero velocity; also while no goal has been set) and the command. ``t`` is the time in seconds (the
    image stamp or the clock); it may not go back. While converged (and ``hold_at_convergence``) the
    command is zero until an error exceeds ``resume_factor`` times its tolerance, so that estimation
    noise does not make it chatter.
    """

    def __init__(
        self,
        config: ControllerConfig | None = None,
        T_cameradesired_object: ArrayLike | None = None,
        T_tool0_camera: ArrayLike | None = None,
    ) -> None:
        self.config = DEFAULT_CONFIG if config is None else config
        if not isinstance(self.config, ControllerConfig):
            raise ControlError(f"config: expected a ControllerConfig, got {type(self.config).__name__}")
        self._T_Cd_O: FloatArray | None = None
        if T_cameradesired_object is not None:
            self.set_desired(T_cameradesired_object)
        try:
            self.T_tool0_camera = check_transform(
                np.eye(4) if T_tool0_camera is None else T_tool0_camera, "T_tool0_camera"
            )
        except TransformError as exc:
            raise ControlError(str(exc)) from exc
        self.reset(None)

    @property
    def T_cameradesired_object(self) -> FloatArray | None:
        return None if self._T_Cd_O is None else self._T_Cd_O.copy()

    def set_desired(self, T_cameradesired_object: ArrayLike) -> None:
        """Change the goal; the convergence state and the smooth start begin again at the next step."""
        try:
            self._T_Cd_O = check_transform(T_cameradesired_object, "T_cameradesired_object").copy()
        except TransformError as exc:
            raise ControlError(str(exc)) from exc
        self._e0: FloatArray | None = None
        self._holding = False
        self.converged_at: float | None = None

    def reset(self, t: float | None = None) -> None:
        """Start again at time t (s): smooth start from the next error, no convergence, no time yet."""
        if t is not None and not math.isfinite(t):
            raise ControlError(f"t: expected a finite time in s, got {t!r}")
        self.start_time: float | None = None if t is None else float(t)
        self._last_t: float | None = None if t is None else float(t)
        self._e0 = None
        self._t0 = 0.0
        self._holding = False
        self.converged_at = None

    @property
    def time_to_converge(self) -> float | None:
        """Seconds from the start (first step or reset) to the current convergence, or None."""
        if self.converged_at is None or self.start_time is None:
            return None
        return self.converged_at - self.start_time

    def step(self, q: ArrayLike, T_camera_object: ArrayLike | None, t: float) -> ControlOutput:
        """One control step at time t (s) with the arm at q (rad) and the estimated ``T_camera_object``."""
        if not math.isfinite(t):
            raise ControlError(f"t: expected a finite time in s, got {t!r}")
        if self._last_t is not None and t < self._last_t:
            raise ControlError(f"t: expected a time >= the previous step's {self._last_t} s, got {t} s (call reset)")
        qv = as_float_array(q, (N_JOINTS,), "q (joint angles, rad)", ControlError)
        self._last_t = float(t)
        if self.start_time is None:
            self.start_time = float(t)
        cfg = self.config
        if T_camera_object is None or self._T_Cd_O is None:
            w = _weights(cfg)
            return ControlOutput(
                joint_velocities=np.zeros(N_JOINTS),
                status=ControlStatus.NO_ESTIMATE,
                error=np.full(6, np.nan),
                condition_number=_weighted_condition(kinematics.jacobian(qv), w)[0],
                gain=0.0,
                converged=False,
            )
        try:
            T_C_O = check_transform(T_camera_object, "T_camera_object")
        except TransformError as exc:
            raise ControlError(str(exc)) from exc
        e = _pbvs_error(T_C_O, self._T_Cd_O, self.T_tool0_camera)
        task = None
        if cfg.smooth_start_time > 0:
            if self._e0 is None:
                self._e0 = e.copy()
                self._t0 = float(t)
            task = e - self._e0 * math.exp(-(t - self._t0) / cfg.smooth_start_time)
        out = compute_command(qv, e, cfg, task_error=task)
        if cfg.hold_at_convergence:
            if self._holding and not cfg.is_converged(e, cfg.resume_factor):
                self._holding = False
                self.converged_at = None
            if not self._holding and out.converged:
                self._holding = True
                self.converged_at = float(t)
            if self._holding:
                out = ControlOutput(
                    joint_velocities=np.zeros(N_JOINTS),
                    status=ControlStatus.CONVERGED,
                    error=e,
                    condition_number=out.condition_number,
                    gain=out.gain,
                    converged=True,
                )
        else:
            if out.converged and self.converged_at is None:
                self.converged_at = float(t)
            elif not out.converged:
                self.converged_at = None
        return out
