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
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

import crs_robot_sim.kinematics as kinematics
from crs_common.se3 import (
    TransformError,
    check_transform,
    check_transform_rows,
    rotation_from_thetau_values,
    thetau_values,
)
from crs_common.validation import FLOAT64, CrsValueError, FloatArray, as_float_array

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


#: W = I (rotation_weight 1, the default): one shared read-only array, so that the law can skip multiplying by it
_UNIT_WEIGHTS = np.ones(6)
_UNIT_WEIGHTS.setflags(write=False)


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
    #: PBVSController: command zero inside the dead band ``min(tolerance, hold_sigmas * sigma)`` of each error
    #: part, sigma the estimate's noise (so without noise the error keeps decaying to the floor)
    hold_at_convergence: bool = True
    resume_factor: float = 2.0  # PBVSController: leave the hold when an error exceeds factor * the band
    hold_sigmas: float = 3.0  # width of the dead band in standard deviations of the estimate's noise
    noise_smoothing: float = 0.05  # weight of each new estimate in the running noise variance, (0, 1]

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
        _positive("hold_sigmas", self.hold_sigmas, "standard deviations", allow_zero=True)
        if not (math.isfinite(self.noise_smoothing) and 0 < self.noise_smoothing <= 1):
            raise ControlError(f"noise_smoothing: expected a weight in (0, 1], got {self.noise_smoothing}")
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
        # read-only arrays for the hot path (not fields: equality and hashing stay on the values above)
        for attr, value in (
            ("vmax", vmax),
            ("limits", lim),
            ("weights", _UNIT_WEIGHTS if self.rotation_weight == 1.0 else np.repeat([1.0, self.rotation_weight], 3)),
        ):
            if value is not _UNIT_WEIGHTS:
                value.setflags(write=False)
            object.__setattr__(self, attr, value)

    #: the arrays set in __post_init__: velocity limits (5,) rad/s, joint limits (5, 2) rad, diag of W (6,)
    vmax: FloatArray = field(init=False, repr=False, compare=False)
    limits: FloatArray = field(init=False, repr=False, compare=False)
    weights: FloatArray = field(init=False, repr=False, compare=False)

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
        x, y, z, a, b, c = np.asarray(error, dtype=np.float64).tolist()
        return (
            math.sqrt(x * x + y * y + z * z) <= factor * self.convergence_translation
            and math.sqrt(a * a + b * b + c * c) <= factor * self.convergence_rotation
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


_new_output = object.__new__


def _output(
    joint_velocities: FloatArray, status: ControlStatus, error: FloatArray, condition_number: float, gain: float,
    converged: bool, velocity_scale: float = 1.0, singularity_scale: float = 1.0, damping: float = 0.0,
    limited_joints: tuple[bool, ...] = (False,) * N_JOINTS, blocked_joints: tuple[bool, ...] = (False,) * N_JOINTS,
) -> ControlOutput:  # fmt: skip
    """``ControlOutput(...)`` for the step's hot path: the instance's dict filled in one update instead of the
    frozen dataclass's eleven ``object.__setattr__`` calls (it has no ``__post_init__``); the same fields in the
    same order, equality, repr and immutability (tested against the constructor)."""
    out: ControlOutput = _new_output(ControlOutput)
    out.__dict__.update(
        joint_velocities=joint_velocities, status=status, error=error, condition_number=condition_number, gain=gain,
        converged=converged, velocity_scale=velocity_scale, singularity_scale=singularity_scale, damping=damping,
        limited_joints=limited_joints, blocked_joints=blocked_joints,
    )  # fmt: skip
    return out


# -- the error, eqs. (24)-(26) ----------------------------------------------------------------------


def pbvs_error(T_camera_object: ArrayLike, T_cameradesired_object: ArrayLike, T_tool0_camera: ArrayLike) -> FloatArray:
    """The 6-vector ``[t; theta*u]`` of ``T_Ed_E = (T_E_C T_Cd_O)(T_E_C T_C_O)^-1`` (eqs. (24)-(26)).

    ``t`` (m) is the position of the current ``tool0`` origin in the desired ``tool0`` frame and
    ``theta*u`` (rad) the rotation vector of ``R_Ed_E`` (scipy's convention, closed form), with theta in
    [0, pi] (the shorter way round). At exactly theta = pi, u and -u describe the same rotation and scipy's
    deterministic choice is kept; the law then turns either way, both of which reduce theta. When the
    current pose equals the desired one the error is exactly zero.
    """
    try:
        T_C_O = check_transform(T_camera_object, "T_camera_object")
        T_Cd_O = check_transform(T_cameradesired_object, "T_cameradesired_object")
        T_E_C = check_transform(T_tool0_camera, "T_tool0_camera")
    except TransformError as exc:
        raise ControlError(str(exc)) from exc
    return pbvs_error_unchecked(T_C_O, T_Cd_O, T_E_C)


Rows = list[list[float]]


def _error_and_rotation(
    T_C_O: FloatArray | Rows, T_Ed_O: FloatArray | Rows, T_E_C: FloatArray | Rows
) -> tuple[FloatArray, Rows]:
    """``(e, R_Ed_E as rows)`` from checked transforms, with ``T_Ed_O = T_E_C T_Cd_O`` (fixed per goal; the three
    as arrays or rows).

    ``T_E_O = T_E_C T_C_O`` and ``T_Ed_E = T_Ed_O T_O_E``: ``R_Ed_E = R_Ed_O R_E_O^T``, ``t_Ed_E = t_Ed_O -
    R_Ed_E t_E_O``, on Python floats (the products of 3x3 blocks cost less than numpy's call overhead).
    """
    (a00, a01, a02, ax), (a10, a11, a12, ay), (a20, a21, a22, az) = (
        T_E_C.tolist() if isinstance(T_E_C, np.ndarray) else T_E_C
    )[:3]
    (c00, c01, c02, cx), (c10, c11, c12, cy), (c20, c21, c22, cz), _ = (
        T_C_O.tolist() if isinstance(T_C_O, np.ndarray) else T_C_O
    )
    (d00, d01, d02, dx), (d10, d11, d12, dy), (d20, d21, d22, dz) = (
        T_Ed_O.tolist() if isinstance(T_Ed_O, np.ndarray) else T_Ed_O
    )[:3]
    # R_E_O = R_E_C R_C_O (entries f_ij), t_E_O = R_E_C t_C_O + t_E_C
    f00 = a00 * c00 + a01 * c10 + a02 * c20
    f01 = a00 * c01 + a01 * c11 + a02 * c21
    f02 = a00 * c02 + a01 * c12 + a02 * c22
    f10 = a10 * c00 + a11 * c10 + a12 * c20
    f11 = a10 * c01 + a11 * c11 + a12 * c21
    f12 = a10 * c02 + a11 * c12 + a12 * c22
    f20 = a20 * c00 + a21 * c10 + a22 * c20
    f21 = a20 * c01 + a21 * c11 + a22 * c21
    f22 = a20 * c02 + a21 * c12 + a22 * c22
    tx = a00 * cx + a01 * cy + a02 * cz + ax
    ty = a10 * cx + a11 * cy + a12 * cz + ay
    tz = a20 * cx + a21 * cy + a22 * cz + az
    # R_Ed_E = R_Ed_O R_E_O^T: entry (i, j) is row i of R_Ed_O dotted with row j of R_E_O
    r00 = d00 * f00 + d01 * f01 + d02 * f02
    r01 = d00 * f10 + d01 * f11 + d02 * f12
    r02 = d00 * f20 + d01 * f21 + d02 * f22
    r10 = d10 * f00 + d11 * f01 + d12 * f02
    r11 = d10 * f10 + d11 * f11 + d12 * f12
    r12 = d10 * f20 + d11 * f21 + d12 * f22
    r20 = d20 * f00 + d21 * f01 + d22 * f02
    r21 = d20 * f10 + d21 * f11 + d22 * f12
    r22 = d20 * f20 + d21 * f21 + d22 * f22
    R = [[r00, r01, r02], [r10, r11, r12], [r20, r21, r22]]
    x, y, z = thetau_values(r00, r01, r02, r10, r11, r12, r20, r21, r22)
    e = np.array(
        [
            dx - (r00 * tx + r01 * ty + r02 * tz),
            dy - (r10 * tx + r11 * ty + r12 * tz),
            dz - (r20 * tx + r21 * ty + r22 * tz),
            x,
            y,
            z,
        ]
    )
    return e, R


def pbvs_error_unchecked(T_C_O: FloatArray, T_Cd_O: FloatArray, T_E_C: FloatArray) -> FloatArray:
    """:func:`pbvs_error` on transforms already checked (STYLE.md item 13: for loops over trusted poses)."""
    if np.array_equal(T_C_O, T_Cd_O):
        return np.zeros(6)  # exactly at the goal: exactly zero (the product below rounds to ~1e-16)
    return _error_and_rotation(T_C_O, T_E_C @ T_Cd_O, T_E_C)[0]


# -- the law, eqs. (27)-(28), as a sequence of named stages ----------------------------------------------
#
# compute_command = task_jacobian -> damped_weighted_least_squares -> joint_limit_penalty -> scale_to_limits
# -> singularity_stage. Each stage is a plain function on trusted arrays (tested on its own in
# test/test_control_stages.py); the public functions validate their inputs once and call them.


def task_jacobian(R_Ed_B: FloatArray, J: FloatArray) -> FloatArray:
    """Stage 1: ``A = blockdiag(R_Ed_B, R_Ed_B) J`` (6x5), the derivative of ``e`` w.r.t. q (eq. (28)).

    ``d/dt t_Ed_E = R_Ed_B v_B`` and (with ``L_w theta*u = theta*u``) the rotation rows likewise, so
    ``de/dt = A qdot`` along the error's own direction.
    """
    A = np.empty((6, J.shape[1]))
    A[:3] = R_Ed_B @ J[:3]
    A[3:] = R_Ed_B @ J[3:]
    return A


_EPS = float(np.finfo(np.float64).eps)

#: ``(c, s, p, r, |p|, |r|)`` of :func:`_waist_roll_block`
RollBlock = tuple[float, float, list[float], list[float], float, float]


def _waist_roll_block(X: float, c123: float, s123: float, w: float) -> RollBlock:
    """The SVD of the waist/roll block of ``W J_1`` (rows ``(v_z, w_x, w_y)``, columns ``(q0, q4)``), ``[[-X, 0],
    [0, -w s123], [w, w c123]]``, by one-sided Jacobi rotations of its two columns until they are orthogonal to
    rounding (``|a.b| <= eps |a| |b|``; one rotation, and a second one for an ill-conditioned block).

    Returns ``(c, s, p, r, |p|, |r|)``: ``V = [[c, s], [-s, c]]``, the rotated columns ``p`` and ``r`` (3 floats
    each, ``U = [p / |p|, r / |r|]``) and their norms, the block's singular values.

    The first sweep is written out on the columns' two zeros: the operations of the general sweep below that are
    left once the terms with a zero factor are dropped, where dropping them gives the same float (``x + 0.0`` and
    ``x - s * 0.0`` are x unless x is a zero, ``0.0 * y`` and ``1.0 * y`` keep their sign), so the results are those
    of four general sweeps bit for bit (tested against that form)."""
    p0, p2 = -X, w  # column q0: (p0, 0, p2)
    r1, r2 = -w * s123, w * c123  # column q4: (0, r1, r2)
    alpha, beta = p0 * p0 + p2 * p2, r1 * r1 + r2 * r2
    gamma = p2 * r2  # (p0 * 0 + 0 * r1 are zeros: the same float, or a zero either way, which ends the sweeps)
    if abs(gamma) <= _EPS * math.sqrt(alpha * beta):  # also a zero column
        return 1.0, 0.0, [p0, 0.0, p2], [0.0, r1, r2], math.sqrt(alpha), math.sqrt(beta)
    zeta = (beta - alpha) / (2.0 * gamma)
    t = math.copysign(1.0 / (abs(zeta) + math.hypot(1.0, zeta)), zeta)  # the smaller root of t^2 + 2 zeta t = 1
    c = 1.0 / math.sqrt(1.0 + t * t)
    s = c * t
    p0, p1, p2, r0, r1, r2 = (
        c * p0 - s * 0.0, 0.0 - s * r1, c * p2 - s * r2, s * p0 + 0.0, s * 0.0 + c * r1, s * p2 + c * r2
    )  # fmt: skip  (all from the columns before the rotation)
    s = 0.0 + s  # (c, s) = (1 c - 0 s, 0 c + 1 s) after the first rotation
    for _ in range(3):
        alpha, beta = p0 * p0 + p1 * p1 + p2 * p2, r0 * r0 + r1 * r1 + r2 * r2
        gamma = p0 * r0 + p1 * r1 + p2 * r2
        if abs(gamma) <= _EPS * math.sqrt(alpha * beta):  # also a zero column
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


_pack_3x3 = struct.Struct("=9d").pack


def _planar_block(arm: kinematics.ArmValues, w: float) -> FloatArray:
    """The planar block of ``W J_1`` (rows ``(v_x, v_y, w_z)``, columns ``(q1, q2, q3)``), 3x3, read-only (the SVD's
    input: the nine floats packed and viewed as a C-ordered float64 array, a third of ``np.array`` of nested lists;
    the same values and layout, so the SVD is the same)."""
    X, Y, dx2, dy2, dx3, dy3 = arm[6:]
    return np.frombuffer(_pack_3x3(-Y, -dy2, -dy3, X, dx2, dx3, w, w, w)).reshape(3, 3)


#: 3 floats; a 3x3 matrix's 9 floats in row-major order
Flat3 = tuple[float, float, float]
Flat9 = tuple[float, float, float, float, float, float, float, float, float]
_unpack_3 = struct.Struct("=3d").unpack
_unpack_9 = struct.Struct("=9d").unpack


def _rows3(m: Flat9) -> Rows:
    """A row-major 3x3 (9 floats) as rows."""
    return [list(m[0:3]), list(m[3:6]), list(m[6:9])]


#: Stage 2's factors (:func:`_dls_factors`), the fields of :class:`DampedLeastSquares` after ``rotation_weight``:
#: ``(s_planar, U_planar, Vt_planar, roll, mu, condition_number, inv_planar, inv_roll)``
DlsFactors = tuple[Flat3, Flat9, Flat9, RollBlock, float, float, Flat3, tuple[float, float]]


def _task_rhs(task: list[float], lam: float, w: float) -> list[float]:
    """``b = -lambda W e_task`` (6 floats): the right-hand side of stage 2 in the desired frame."""
    k = -lam
    t0, t1, t2, r0, r1, r2 = task
    kw = k * w  # (-lambda W e: the same floats as the array product, k * 1.0 is k)
    return [k * t0, k * t1, k * t2, kw * r0, kw * r1, kw * r2]


def _tool_rhs(R_Ed_E: Rows, b: FloatArray | list[float]) -> list[float]:
    """``blockdiag(R_Ed_E^T, R_Ed_E^T) b`` (6 floats): the first half of :func:`_rotate_values`, which depends on
    the estimate only (the control step keeps it while an estimate is reused)."""
    b0, b1, b2, b3, b4, b5 = b.tolist() if isinstance(b, np.ndarray) else b
    (e00, e01, e02), (e10, e11, e12), (e20, e21, e22) = R_Ed_E
    return [
        b0 * e00 + b1 * e10 + b2 * e20, b0 * e01 + b1 * e11 + b2 * e21, b0 * e02 + b1 * e12 + b2 * e22,
        b3 * e00 + b4 * e10 + b5 * e20, b3 * e01 + b4 * e11 + b5 * e21, b3 * e02 + b4 * e12 + b5 * e22,
    ]  # fmt: skip


def _frame1_rhs(arm: kinematics.ArmValues, b_tool: list[float]) -> list[float]:
    """``blockdiag(R_1_E, R_1_E) b_tool`` (6 floats, ``R_1_E`` of :func:`crs_robot_sim.kinematics.arm_values`): the
    second half of :func:`_rotate_values`."""
    u, v, t, U, V, W = b_tool
    _, _, c4, s4, c123, s123 = arm[:6]
    cu = c4 * u - s4 * v
    cU = c4 * U - s4 * V
    return [
        c123 * cu - s123 * t, s123 * cu + c123 * t, -s4 * u - c4 * v,
        c123 * cU - s123 * W, s123 * cU + c123 * W, -s4 * U - c4 * V,
    ]  # fmt: skip


def _rotate_values(arm: kinematics.ArmValues, R_Ed_E: Rows, b: FloatArray | list[float]) -> list[float]:
    """:meth:`DampedLeastSquares.rotate`: ``b_1 = blockdiag(R_1_Ed, R_1_Ed) b`` (6 floats), ``R_1_Ed = R_1_E
    R_Ed_E^T``: :func:`_tool_rhs`, then :func:`_frame1_rhs`."""
    return _frame1_rhs(arm, _tool_rhs(R_Ed_E, b))


def _solve_values(arm: kinematics.ArmValues, factors: DlsFactors, b_tool: list[float]) -> list[float]:
    """:meth:`DampedLeastSquares.solve_values` from the factors: x (5 floats) with every joint active, for the
    right-hand side in the tool frame (:func:`_tool_rhs`; the control step's clear case calls it without building
    the dataclass)."""
    vx, vy, vz, wx, wy, wz = _frame1_rhs(arm, b_tool)
    (s0, s1, s2), (u00, u01, u02, u10, u11, u12, u20, u21, u22), Vt, roll, _, _, inv_planar, inv_roll = factors
    i0, i1, i2 = inv_planar
    y0 = s0 * i0 * (u00 * vx + u10 * vy + u20 * wz)
    y1 = s1 * i1 * (u01 * vx + u11 * vy + u21 * wz)
    y2 = s2 * i2 * (u02 * vx + u12 * vy + u22 * wz)
    a0, a1, a2, b0, b1, b2, d0, d1, d2 = Vt
    c, s, (p0, p1, p2), (r0, r1, r2), _, _ = roll
    ip, ir = inv_roll
    yp = ip * (p0 * vz + p1 * wx + p2 * wy)  # s / (s^2 + mu^2) u.b with u = p / s
    yr = ir * (r0 * vz + r1 * wx + r2 * wy)
    return [
        c * yp + s * yr,
        a0 * y0 + b0 * y1 + d0 * y2,
        a1 * y0 + b1 * y1 + d1 * y2,
        a2 * y0 + b2 * y1 + d2 * y2,
        c * yr - s * yp,
    ]


@dataclass(eq=False)
class DampedLeastSquares:
    """Stage 2: the weighted, damped least-squares problem ``min ||W A x - b||^2 + mu^2 ||x||^2`` by the SVD of
    ``W J``, in the two blocks of the arm's structure.

    In link frame 1 (:func:`crs_robot_sim.kinematics.arm_values`) ``J = blockdiag(R_B_1, R_B_1) J_1`` and ``J_1`` is
    block diagonal up to a permutation: a 3x3 planar block (joints 1-3 on ``(v_x, v_y, w_z)``) and a 3x2 waist/roll
    block (joints 0 and 4 on ``(v_z, w_x, w_y)``). ``W`` is a multiple of I on each 3-block, so it commutes with the
    rotations: ``W A = blockdiag(R_Ed_1, R_Ed_1) W J_1`` and the singular values of ``W A`` and ``W J`` are the union
    of the blocks' (the planar one by OpenCV's Jacobi SVD, the other by one Jacobi rotation); ``condition_number`` is
    the one of ``W J`` (inf when ``s_min <= 1e-12 max(1, s_max)``). ``mu^2 = damping^2 (1 - (s_min /
    damping_threshold)^2)`` below the threshold, else 0. :meth:`solve` rotates ``b`` into frame 1 (``R_1_Ed =
    R_1_E R_Ed_E^T``) and solves each block, ``x = V diag(s / (s^2 + mu^2)) U^T b_1``; :meth:`inverse_diagonal` is
    the diagonal of ``(A^T W^2 A + mu^2 I)^+``; terms with ``s^2 + mu^2 <= 1e-15 (s_max^2 + mu^2)`` are dropped, as
    ``pinv``. ``s``, ``U_J``, ``Vt`` (the SVD of ``W J`` in ``base_link``, descending) are formed on demand.
    """

    arm: kinematics.ArmValues
    R_Ed_E: Rows
    rotation_weight: float
    s_planar: Flat3  # descending
    U_planar: Flat9  # 3x3 row-major, rows (v_x, v_y, w_z)
    Vt_planar: Flat9  # 3x3 row-major, columns (q1, q2, q3)
    roll: RollBlock  # (c, s, p, r, |p|, |r|) of _waist_roll_block
    mu: float
    condition_number: float
    inv_planar: tuple[float, float, float]  # 1 / (s^2 + mu^2), the dropped terms 0
    inv_roll: tuple[float, float]

    def rotate(self, b: FloatArray | list[float]) -> list[float]:
        """``b_1 = blockdiag(R_1_Ed, R_1_Ed) b`` (6 floats, rows ``[v; w]`` of frame 1), ``b`` in the desired frame."""
        return _rotate_values(self.arm, self.R_Ed_E, b)

    @property
    def factors(self) -> DlsFactors:
        """The SVD factors and the damping as :func:`_dls_factors` returns them."""
        return (
            self.s_planar, self.U_planar, self.Vt_planar, self.roll, self.mu, self.condition_number, self.inv_planar,
            self.inv_roll,
        )  # fmt: skip

    def solve_values(self, b: FloatArray | list[float]) -> list[float]:
        """x (5 floats) of the problem without joint-limit penalty (all joints active) for ``b`` (desired frame)."""
        return _solve_values(self.arm, self.factors, _tool_rhs(self.R_Ed_E, b))

    def solve(self, b: FloatArray | list[float]) -> FloatArray:
        """:meth:`solve_values` as an array (5,)."""
        return np.array(self.solve_values(b))

    def inverse_diagonal(self) -> FloatArray:
        """The diagonal (5,) of ``(A^T W^2 A + mu^2 I)^+``: ``sum_k V_ik^2 / (s_k^2 + mu^2)``."""
        c, s = self.roll[0], self.roll[1]
        ip, ir = self.inv_roll
        planar = [
            sum(row[j] ** 2 * inv for row, inv in zip(_rows3(self.Vt_planar), self.inv_planar, strict=True))
            for j in range(3)
        ]
        return np.array([c * c * ip + s * s * ir, *planar, s * s * ip + c * c * ir])

    # -- the full factors, formed on demand (the joint-limit stage, tests) --

    @cached_property
    def WJ_1(self) -> FloatArray:
        """``W J_1`` (6,5): the weighted Jacobian in link frame 1 (rows ``[v; w]``)."""
        _, _, _, _, c123, s123, X, Y, dx2, dy2, dx3, dy3 = self.arm
        w = self.rotation_weight
        return np.array(
            [
                [0.0, -Y, -dy2, -dy3, 0.0],
                [0.0, X, dx2, dx3, 0.0],
                [-X, 0.0, 0.0, 0.0, 0.0],
                [0.0, 0.0, 0.0, 0.0, -w * s123],
                [w, 0.0, 0.0, 0.0, w * c123],
                [0.0, w, w, w, 0.0],
            ]
        )

    @cached_property
    def _order(self) -> list[tuple[float, int]]:
        """(singular value, k) in descending order: k = 0..2 planar, 3 and 4 the waist/roll block's p and r."""
        return sorted(zip([*self.s_planar, *self.roll[4:]], range(5), strict=True), key=lambda v: -v[0])

    @property
    def s(self) -> FloatArray:
        """(5,) the singular values of ``W J``, descending."""
        return np.array([v for v, _ in self._order])

    @cached_property
    def Vt(self) -> FloatArray:
        """(5,5) right singular vectors (rows), in the order of :attr:`s`."""
        c, s = self.roll[0], self.roll[1]
        rows = [[0.0, *r, 0.0] for r in _rows3(self.Vt_planar)] + [[c, 0.0, 0.0, 0.0, -s], [s, 0.0, 0.0, 0.0, c]]
        return np.array([rows[k] for _, k in self._order])

    @cached_property
    def U_1(self) -> FloatArray:
        """(6,5) left singular vectors of ``W J_1`` (frame 1), orthonormal columns, in the order of :attr:`s`."""
        U = np.zeros((6, 5))
        U[[0, 1, 5], :3] = np.array(_rows3(self.U_planar))
        p, r = np.array(self.roll[2]), np.array(self.roll[3])
        sp, sr = self.roll[4], self.roll[5]
        if sp > 0 and sr > 0:
            p, r = p / sp, r / sr
        elif sp > 0 or sr > 0:  # one column is zero: any unit vector orthogonal to the other (rank deficient)
            keep = p / sp if sp > 0 else r / sr
            other = np.cross(keep, np.eye(3)[int(np.argmin(np.abs(keep)))])
            p, r = (keep, other / np.linalg.norm(other)) if sp > 0 else (other / np.linalg.norm(other), keep)
        else:
            p, r = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])
        U[[2, 3, 4], 3], U[[2, 3, 4], 4] = p, r
        return U[:, [k for _, k in self._order]]

    @cached_property
    def R_base_1(self) -> FloatArray:
        c0, s0 = self.arm[0], self.arm[1]
        return np.array([[c0, 0.0, s0], [s0, 0.0, -c0], [0.0, 1.0, 0.0]])

    @property
    def U_J(self) -> FloatArray:
        """(6,5) left singular vectors of ``W J`` (``base_link``): ``blockdiag(R_B_1, R_B_1) U_1``."""
        return task_jacobian(self.R_base_1, self.U_1)

    @property
    def WJ(self) -> FloatArray:
        """``W J`` (6,5) in ``base_link``."""
        return task_jacobian(self.R_base_1, self.WJ_1)


def damped_weighted_least_squares(
    arm: kinematics.ArmValues, R_Ed_E: FloatArray | Rows, rotation_weight: float, damping: float,
    damping_threshold: float,
) -> DampedLeastSquares:  # fmt: skip
    """Stage 2 set-up: the SVD of ``W J`` by blocks (``arm`` from :func:`crs_robot_sim.kinematics.arm_values`,
    ``W = diag(1, 1, 1, w_r, w_r, w_r)``), the condition number and the damping; ``R_Ed_E`` (3x3, array or rows)
    rotates the right-hand sides (:meth:`DampedLeastSquares.rotate`).

    The singular values are those of ``W J`` alone, so the condition number depends on q only, exactly, whatever
    the error.
    """
    R_rows: Rows = R_Ed_E.tolist() if isinstance(R_Ed_E, np.ndarray) else R_Ed_E
    factors = _dls_factors(arm, rotation_weight, damping, damping_threshold)
    return DampedLeastSquares(arm, R_rows, rotation_weight, *factors)


def _dls_factors(arm: kinematics.ArmValues, w: float, damping: float, damping_threshold: float) -> DlsFactors:
    """The factors of :func:`damped_weighted_least_squares` (:data:`DlsFactors`), without the dataclass."""
    # OpenCV's one-sided Jacobi SVD of the 3x3 planar block (tested against LAPACK); float64 in, float64 out
    svd: tuple[FloatArray, FloatArray, FloatArray] = cv2.SVDecomp(_planar_block(arm, w))  # type: ignore[assignment]
    sv, U, Vt = svd
    # the values straight from the (new, C-ordered) arrays' buffers, cheaper than tolist (numpy's stubs lack Buffer)
    a, b, c = _unpack_3(sv)  # type: ignore[arg-type]
    roll = _waist_roll_block(arm[6], arm[4], arm[5], w)
    sp, sr = roll[4], roll[5]
    s0, s_min = _checked_extremes([a, b, c], sp, sr, arm)
    cond = _condition_number(s0, s_min)
    mu = 0.0
    if damping > 0 and s_min < damping_threshold:
        mu = damping * math.sqrt(1.0 - (s_min / damping_threshold) ** 2)
    m2 = mu * mu
    floor = 1e-15 * (s0 * s0 + m2)
    da, db, dc, dp, dr = a * a + m2, b * b + m2, c * c + m2, sp * sp + m2, sr * sr + m2
    return (
        (a, b, c), _unpack_9(U), _unpack_9(Vt), roll, mu, cond,  # type: ignore[arg-type]
        (1.0 / da if da > floor else 0.0, 1.0 / db if db > floor else 0.0, 1.0 / dc if dc > floor else 0.0),
        (1.0 / dp if dp > floor else 0.0, 1.0 / dr if dr > floor else 0.0),
    )  # fmt: skip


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


def _velocity_scale(qdot: FloatArray | list[float], vmax: FloatArray | Sequence[float]) -> float:
    """Factor in (0, 1] that brings every joint within its speed limit (1 when none exceeds it); arrays or floats
    (five joints: ``max(|qdot_i| / vmax_i)`` written out)."""
    a, b, c, d, f = qdot.tolist() if isinstance(qdot, np.ndarray) else qdot
    va, vb, vc, vd, vf = vmax.tolist() if isinstance(vmax, np.ndarray) else vmax
    peak = max(abs(a) / va, abs(b) / vb, abs(c) / vc, abs(d) / vd, abs(f) / vf)
    return 1.0 if peak <= 1.0 else 1.0 / peak


def clearance(q: FloatArray | list[float], lim: FloatArray | tuple[tuple[float, float], ...]) -> float:
    """The smallest distance (rad) of any joint (q as an array or floats) to either of its limits (5, 2)
    (negative outside); the ten differences written out (five joints)."""
    (l0, h0), (l1, h1), (l2, h2), (l3, h3), (l4, h4) = lim.tolist() if type(lim) is np.ndarray else lim
    q0, q1, q2, q3, q4 = q.tolist() if type(q) is np.ndarray else q
    return min(q0 - l0, q1 - l1, q2 - l2, q3 - l3, q4 - l4, h0 - q0, h1 - q1, h2 - q2, h3 - q3, h4 - q4)


_NONE_OVER = np.zeros(N_JOINTS, dtype=bool)
_NO_PENALTY = np.zeros(N_JOINTS)
_ALL_ACTIVE = np.ones(N_JOINTS, dtype=bool)
for _constant in (_NONE_OVER, _NO_PENALTY, _ALL_ACTIVE):  # the stages' results clear of every margin (shared)
    _constant.setflags(write=False)


@dataclass(frozen=True)
class JointLimitResult:
    """Stage 3's outcome: the joint rates, the penalties raised and the joints removed (at a limit)."""

    qdot: FloatArray  # (5,) rad/s, before the whole-vector scaling
    penalty: FloatArray  # (5,) H_i >= 0
    active: NDArray[np.bool_]  # (5,) False: at its limit, removed from the problem (rate 0)


def joint_limit_penalty(
    dls: DampedLeastSquares,
    b: FloatArray | list[float],
    q: FloatArray,
    lim: FloatArray,
    vmax: FloatArray,
    margin: float,
    clear: bool | None = None,
) -> JointLimitResult:
    """Stage 3: the joint-limit penalty ``H`` of the least-squares problem (module docstring, Safety).

    Inside ``margin`` of a limit the speed toward it (after the velocity scaling of stage 4) is capped at
    ``vmax d / margin``; a joint over its cap gets its penalty raised so that it just meets it
    (Sherman-Morrison on the diagonal of the inverse), a joint at its limit moving toward it is removed.
    Away from every margin (the common case) this is the unpenalised solution of stage 2, unchanged
    (``clear``: that test, ``clearance(q, lim) >= margin > 0``, when the caller has made it already).
    """
    qdot = dls.solve(b)
    if clearance(q, lim) >= margin > 0 if clear is None else clear:
        return JointLimitResult(qdot, _NO_PENALTY, _ALL_ACTIVE)  # every cap is infinite: nothing to do
    penalty = np.zeros(N_JOINTS)
    active = np.ones(N_JOINTS, dtype=bool)
    diag = dls.inverse_diagonal()
    Aw = dls.WJ_1  # the problem in link frame 1: the same solutions (the rotation is orthogonal)
    mu = dls.mu
    b = np.array(dls.rotate(b))
    for _ in range(4 * N_JOINTS):
        toward = np.where(qdot > 0, lim[:, 1] - q, q - lim[:, 0])  # distance to the limit ahead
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
    return JointLimitResult(qdot, penalty, active)


def scale_to_limits(
    qdot: FloatArray, q: FloatArray, lim: FloatArray, vmax: FloatArray, margin: float, clear: bool | None = None
) -> tuple[FloatArray, float, NDArray[np.bool_]]:
    """Stage 4: whole-vector scaling into the per-joint speed limits, then into the joint-limit caps.

    Returns ``(qdot scaled, velocity_scale, over)`` with ``over`` the joints whose cap forced a further
    scaling (what joint interactions left over after stage 3). Both scalings keep the direction. ``clear``
    as in :func:`joint_limit_penalty`.
    """
    velocity_scale = _velocity_scale(qdot, vmax)
    if velocity_scale != 1.0:
        qdot = qdot * velocity_scale
    if clearance(q, lim) >= margin > 0 if clear is None else clear:
        return qdot, velocity_scale, _NONE_OVER
    cap = _approach_caps(np.where(qdot > 0, lim[:, 1] - q, q - lim[:, 0]), vmax, margin)
    over = np.abs(qdot) > cap
    if over.any():
        qdot = qdot * float(np.min(cap[over] / np.abs(qdot[over])))
    return qdot, velocity_scale, over


def _condition_number(s0: float, s_min: float) -> float:
    """``s_max / s_min`` of ``W J``, inf when ``s_min <= 1e-12 max(1, s_max)`` (numerically singular)."""
    return s0 / s_min if s_min > 1e-12 * max(1.0, s0) else math.inf


def _checked_extremes(planar: list[float], sp: float, sr: float, arm: kinematics.ArmValues) -> tuple[float, float]:
    """``(s_max, s_min)`` of the singular values of the two blocks (the planar ones descending), or a
    :class:`ControlError` when they are not finite, non-negative and ordered (the SVD failed)."""
    s0, s_min = max(planar[0], sp, sr), min(planar[-1], sp, sr)
    if not (s_min >= 0.0 and math.isfinite(s0) and planar[0] >= planar[1] >= planar[2]):
        raise ControlError(
            f"SVD of W J: expected finite singular values, the planar ones in descending order, got {planar} and "
            f"{[sp, sr]} for the arm values {list(arm)}"
        )
    return s0, s_min


def _weighted_condition(q: list[float], rotation_weight: float) -> float:
    """The condition number of ``W J(q)`` from its singular values alone (no estimate, the hold, the look-ahead)."""
    arm = kinematics.arm_values(q)
    sv = cv2.SVDecomp(_planar_block(arm, rotation_weight), flags=cv2.SVD_NO_UV)[0]
    roll = _waist_roll_block(arm[6], arm[4], arm[5], rotation_weight)
    return _condition_number(*_checked_extremes([v for (v,) in sv.tolist()], roll[4], roll[5], arm))


def singularity_stage(
    q: FloatArray | list[float], qdot: FloatArray | list[float], condition_number: float, cfg: ControllerConfig
) -> float:
    """Stage 5: the factor in [0, 1] of the singularity deceleration on the condition number of ``W J``.

    1 up to ``singularity_decelerate``, falling linearly to 0 at ``singularity_halt``; both thresholds times
    ``singularity_leaving_factor`` when a small step along ``qdot`` lowers the condition number (leaving).
    ``q`` and ``qdot`` (5,) as arrays or floats.
    """
    cond = condition_number
    if cond <= cfg.singularity_decelerate:
        return 1.0  # below both thresholds whatever the direction (the leaving factor is >= 1)
    approaching = True
    qs = q.tolist() if isinstance(q, np.ndarray) else q
    rates = qdot.tolist() if isinstance(qdot, np.ndarray) else qdot
    norm = math.sqrt(sum(v * v for v in rates))
    if cond < math.inf and norm > 0:
        h = 1e-4 / norm
        ahead = [a + h * v for a, v in zip(qs, rates, strict=True)]
        approaching = _weighted_condition(ahead, cfg.rotation_weight) > cond
    factor = 1.0 if approaching else cfg.singularity_leaving_factor
    lo, hi = factor * cfg.singularity_decelerate, factor * cfg.singularity_halt
    if cond >= hi:
        return 0.0
    if cond > lo:
        return (hi - cond) / (hi - lo)
    return 1.0


def _joint_angles(q: ArrayLike) -> FloatArray:
    """q (5,) rad as a finite float64 array: a float64 (5,) array with a finite sum is one (the hot path; the sum
    of its values as floats: one NaN or infinity makes it non-finite, an overflow takes the checked path);
    anything else goes through ``as_float_array`` and its error message."""
    if type(q) is np.ndarray and q.shape == (N_JOINTS,) and q.dtype is FLOAT64 and math.isfinite(sum(q.tolist())):
        return q
    return as_float_array(q, (N_JOINTS,), "q (joint angles, rad)", ControlError)


def _check_error(error: ArrayLike, name: str = "error") -> tuple[FloatArray, list[float]]:
    """``(e, its 6 values as floats)`` for a finite (6,) error whose rotation vector has theta <= pi; a float64 (6,)
    array with a finite sum is finite (the hot path, as :func:`_joint_angles`), anything else is converted and
    checked by ``as_float_array``."""
    if type(error) is np.ndarray and error.shape == (6,) and error.dtype is FLOAT64:
        e, values = error, error.tolist()
        if not math.isfinite(sum(values)):
            as_float_array(error, (6,), f"{name} [t (m); theta*u (rad)]", ControlError)  # raises, naming the entries
    else:
        e = as_float_array(error, (6,), f"{name} [t (m); theta*u (rad)]", ControlError)
        values = e.tolist()
    _, _, _, a, b, c = values
    theta = math.sqrt(a * a + b * b + c * c)
    if theta > math.pi * (1 + 1e-9):
        raise ControlError(f"{name}: expected a rotation vector with theta <= pi rad, got theta = {theta:.6f} rad")
    return e, values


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
    return _output_of(_checked_command(q, error, config, gain, task_error))


def _checked_command(
    q: ArrayLike, error: ArrayLike, config: ControllerConfig | None, gain: float | None, task_error: ArrayLike | None
) -> StepValues:
    """The inputs of :func:`compute_command` checked at the boundary, then :func:`_command`."""
    cfg = DEFAULT_CONFIG if config is None else config
    qv = _joint_angles(q)
    e, values = _check_error(error)
    task = values if task_error is None else as_float_array(task_error, (6,), "task_error", ControlError).tolist()
    lam = cfg.gain_for(e) if gain is None else float(gain)
    _positive("gain", lam, "1/s")
    return _command(qv.tolist(), e, rotation_from_thetau_values(*values[3:]), task, lam, cfg)


_ALL_FALSE = (False,) * N_JOINTS

#: the statuses as module constants for the hot path (an Enum class attribute is a metaclass lookup, ~0.3 us)
_NO_ESTIMATE, _CONVERGED, _HALTED_SINGULARITY, _AT_JOINT_LIMIT, _DECELERATING_SINGULARITY, _SERVOING = (
    ControlStatus.NO_ESTIMATE, ControlStatus.CONVERGED, ControlStatus.HALTED_SINGULARITY,
    ControlStatus.AT_JOINT_LIMIT, ControlStatus.DECELERATING_SINGULARITY, ControlStatus.SERVOING,
)  # fmt: skip

#: What one step computes, in the order of :class:`ControlOutput`'s fields, with the joint rates as 5 floats
#: (the form the ROS-free loop uses; :func:`_output_of` makes the ControlOutput of it).
StepValues = tuple[
    list[float], ControlStatus, FloatArray, float, float, bool, float, float, float, tuple[bool, ...], tuple[bool, ...]
]


def _output_of(values: StepValues) -> ControlOutput:
    """The :class:`ControlOutput` of a step's values (the joint rates as a new array)."""
    return _output(np.array(values[0]), *values[1:])


def _command(
    q_values: list[float],
    e: FloatArray,
    R_Ed_E: Rows,
    task: list[float],
    lam: float,
    cfg: ControllerConfig,
    converged: bool | None = None,
    rhs: tuple[list[float], list[float]] | None = None,
) -> StepValues:
    """The five stages on trusted inputs (q as 5 floats, e (6,), its rotation R_Ed_E, the task error as 6 floats,
    lambda; and ``cfg.is_converged(e)`` when the caller knows it already, ``rhs = (b, b_tool)`` of
    :func:`_task_rhs` and :func:`_tool_rhs` for this task error, lambda and R_Ed_E when it has them).

    Away from every joint-limit margin (the common case) stages 3 and 4 reduce to stage 2's solution and the
    speed scaling (what the stage functions do when ``clear``), here on floats; the test suite checks that the
    result is the stages' composition exactly.
    """
    arm = kinematics.arm_values(q_values)
    w = cfg.rotation_weight
    factors = _dls_factors(arm, w, cfg.damping, cfg.damping_threshold)  # stage 2 (a dataclass off the clear case)
    margin = cfg.joint_limit_margin
    if rhs is None:
        b = _task_rhs(task, lam, w)
        b_tool = _tool_rhs(R_Ed_E, b)
    else:
        b, b_tool = rhs
    if clearance(q_values, cfg.joint_limits) >= margin > 0:  # every joint-limit cap is infinite
        x = _solve_values(arm, factors, b_tool)  # DampedLeastSquares.solve_values
        velocity_scale = _velocity_scale(x, cfg.velocity_limits)
        if velocity_scale != 1.0:
            x = [v * velocity_scale for v in x]
        limited_joints = blocked_joints = _ALL_FALSE
    else:
        lim, vmax, qv = cfg.limits, cfg.vmax, np.array(q_values)
        dls = DampedLeastSquares(arm, R_Ed_E, w, *factors)
        limits = joint_limit_penalty(dls, b, qv, lim, vmax, margin, False)
        qdot, velocity_scale, over = scale_to_limits(limits.qdot, qv, lim, vmax, margin, False)
        x = qdot.tolist()
        limited = (limits.penalty > 0) | ~limits.active | over
        limited_joints, blocked_joints = tuple(limited.tolist()), tuple((~limits.active).tolist())
    mu, cond = factors[4], factors[5]
    singularity_scale = 1.0 if cond <= cfg.singularity_decelerate else singularity_stage(q_values, x, cond, cfg)
    if singularity_scale != 1.0:
        x = [v * singularity_scale for v in x]
    if converged is None:
        converged = cfg.is_converged(e)
    if converged:
        status = _CONVERGED
    elif singularity_scale == 0.0:
        status = _HALTED_SINGULARITY
    elif limited_joints is not _ALL_FALSE and any(limited_joints):
        status = _AT_JOINT_LIMIT
    elif singularity_scale < 1.0:
        status = _DECELERATING_SINGULARITY
    else:
        status = _SERVOING
    v0, v1, v2, v3, v4 = x
    return (
        [v0 + 0.0, v1 + 0.0, v2 + 0.0, v3 + 0.0, v4 + 0.0],  # no negative zeros
        status, e, cond, lam, converged, velocity_scale, singularity_scale, mu, limited_joints, blocked_joints,
    )  # fmt: skip


def joint_velocities(
    q: ArrayLike, error: ArrayLike, config: ControllerConfig | None = None, *, gain: float | None = None
) -> FloatArray:
    """Joint rates (5,) rad/s of the PBVS law (eqs. (27)-(28)) for configuration q (rad) and error (6,).

    ``qdot = -lambda M A^T W^2 e`` by damped least squares through the robot Jacobian, then the
    joint-limit margins, the per-joint velocity limits (whole-vector scaling) and the singularity
    deceleration of :class:`ControllerConfig`; zero for a zero error. See :func:`compute_command` (the same
    checks and law, without building its :class:`ControlOutput`).
    """
    return np.array(_checked_command(q, error, config, gain, None)[0])


#: PBVSController's cache of the last new estimate (see ``PBVSController.__init__``)
_ErrorCache = tuple[
    bytes, FloatArray, FloatArray, Rows, list[float], float, float, float, bool, tuple[list[float], list[float]] | None
]


# -- the stateful controller the node holds -----------------------------------------------------------


#: m and rad: the smallest dead band; errors below it are rounding (1e-12 of a 0.5 m, 1 rad scale is 2e4 ulp).
ROUNDING_FLOOR = 1e-12


class PBVSController:
    """The law over time: smooth start, the convergence hold and the time it took to converge.

    ``step(q, T_camera_object, t)`` computes the error of the latest estimate (``None``: no estimate,
    zero velocity; also while no goal has been set) and the command. ``t`` is the time in seconds (the
    image stamp or the clock); it may not go back. ``converged`` means "within the tolerances"; it does
    not stop the servo by itself, so without estimation noise the error keeps decaying exponentially at
    the gain's rate down to the estimator's floor.

    The dead band (``hold_at_convergence``) keeps noise from making the arm chatter: with ``sigma_t``,
    ``sigma_r`` the RMS norms of the estimate's noise seen in the error's translation (m) and rotation
    (rad) parts, the command is zero from the step where ``||t|| <= b_t = min(tol_t, hold_sigmas sigma_t)``
    and ``theta <= b_r = min(tol_r, hold_sigmas sigma_r)`` (each at least :data:`ROUNDING_FLOOR`) until an
    error exceeds ``resume_factor`` times its band. sigma comes from the estimate's covariance when ``step``
    is given one (the EKF's, over ``[x y z w_x w_y w_z]`` of ``T_camera_object`` with rotations about the
    camera axes, propagated to the error at first order); otherwise it is measured from the estimates
    themselves: ``sigma^2 =
    E|e_k - e_(k-1)|^2 / 2`` over successive new estimates (white noise), a running mean with weight
    ``noise_smoothing``. Motion makes that an over-estimate by about ``lambda |e| / camera rate``, a few
    percent of ``|e|``, so it never holds a moving noise-free servo; with noise larger than the tolerances
    the band is the tolerance itself.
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
        self._T_Cd_O_rows: Rows | None = None  # its rows as floats (the exact-goal test)
        self._goal_rows: tuple[FloatArray, Rows, Rows] | None = None  # (T_E_C, T_Ed_O rows, T_E_C rows)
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
            self._T_Cd_O_rows = self._T_Cd_O.tolist()
        except TransformError as exc:
            raise ControlError(str(exc)) from exc
        self._e0: FloatArray | None = None
        self._holding = False
        self.converged_at: float | None = None
        #: (key, T_C_O, e, R_Ed_E, e's values, gain, ||t||, theta, converged, (b, b_tool) of the law without smooth
        #: start) of the last new estimate
        self._error_cache: _ErrorCache | None
        self._error_cache = None
        self._goal_rows = None  # T_Ed_O changes with the goal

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
        self._last_T_C_O: FloatArray | None = None
        self._last_key = b""
        self._last_values: list[float] | None = None  # the error of the last new estimate
        self._error_cache = None
        self._noise_var = [math.nan, math.nan]  # running E|de_t|^2 / 2 (m^2), E|de_r|^2 / 2 (rad^2)
        self._noise_band: tuple[float, float] | None = None  # hold_band(None) of _noise_var, until it changes

    @property
    def noise_sigma(self) -> tuple[float, float]:
        """(sigma_t m, sigma_r rad) measured from successive estimates so far (NaN before two estimates)."""
        return math.sqrt(self._noise_var[0]), math.sqrt(self._noise_var[1])

    def hold_band(self, covariance: FloatArray | None = None) -> tuple[float, float]:
        """The dead band (m, rad): ``min(tolerance, hold_sigmas * sigma)`` per part, at least :data:`ROUNDING_FLOOR`
        (an error below it is the rounding of the transforms, e.g. at a goal captured from the same estimate)."""
        cfg = self.config
        if covariance is not None:
            sigma_t, sigma_r = self._error_sigma(covariance)
        else:
            sigma_t, sigma_r = self.noise_sigma
        band_t = min(cfg.convergence_translation, cfg.hold_sigmas * sigma_t) if math.isfinite(sigma_t) else 0.0
        band_r = min(cfg.convergence_rotation, cfg.hold_sigmas * sigma_r) if math.isfinite(sigma_r) else 0.0
        return max(band_t, ROUNDING_FLOOR), max(band_r, ROUNDING_FLOOR)

    def _error_sigma(self, covariance: FloatArray) -> tuple[float, float]:
        """RMS norms of the error's translation and rotation noise for a covariance of ``T_camera_object``.

        A perturbation ``[dt; dw]`` of ``T_C_O`` (translation added, rotation ``exp([dw]x) R`` about the
        camera axes) is the left twist ``xi = [dt - dw x t_C_O; dw]``; then
        ``T_Ed_E' = T_Ed_E exp(-Ad(T_E_C) xi)``, and near the goal (``R_Ed_E ~ I``) the error moves by
        ``-Ad(T_E_C) xi``. ``Ad(T) = [[R, [t]x R], [0, R]]``.
        """
        T_E_C = self.T_tool0_camera
        t_C_O = self._last_T_C_O[:3, 3] if self._last_T_C_O is not None else np.zeros(3)
        M = np.eye(6)
        M[:3, 3:] = _skew(t_C_O)  # xi = M [dt; dw]
        Ad = np.zeros((6, 6))
        R, t = T_E_C[:3, :3], T_E_C[:3, 3]
        Ad[:3, :3] = R
        Ad[3:, 3:] = R
        Ad[:3, 3:] = _skew(t) @ R
        G = Ad @ M
        S = G @ covariance @ G.T
        return math.sqrt(max(float(np.trace(S[:3, :3])), 0.0)), math.sqrt(max(float(np.trace(S[3:, 3:])), 0.0))

    def _update_noise(self, T_C_O: FloatArray, values: list[float], key: bytes | None = None) -> None:
        """Running variance of the error (its 6 values) between successive *new* estimates (an estimate reused is
        skipped; ``key``: ``T_C_O.tobytes()`` when the caller has it)."""
        if key is None:
            key = T_C_O.tobytes()
        if key == self._last_key:
            return
        if self._last_values is not None:
            x0, x1, x2, x3, x4, x5 = values
            y0, y1, y2, y3, y4, y5 = self._last_values
            dx, dy, dz, da, db, dc = x0 - y0, x1 - y1, x2 - y2, x3 - y3, x4 - y4, x5 - y5  # (e - e_last) as floats
            v_t, v_r = 0.5 * (dx * dx + dy * dy + dz * dz), 0.5 * (da * da + db * db + dc * dc)  # the samples
            k = self.config.noise_smoothing
            o_t, o_r = self._noise_var
            self._noise_var = [
                v_t if math.isnan(o_t) else o_t + k * (v_t - o_t), v_r if math.isnan(o_r) else o_r + k * (v_r - o_r)
            ]  # fmt: skip
            self._noise_band = None
        self._last_T_C_O = T_C_O
        self._last_key = key
        self._last_values = values

    @property
    def time_to_converge(self) -> float | None:
        """Seconds from the start (first step or reset) to the current convergence, or None."""
        if self.converged_at is None or self.start_time is None:
            return None
        return self.converged_at - self.start_time

    def step(
        self, q: ArrayLike, T_camera_object: ArrayLike | None, t: float, covariance: ArrayLike | None = None
    ) -> ControlOutput:
        """One control step at time t (s) with the arm at q (rad) and the estimated ``T_camera_object``.

        ``covariance`` (6x6, optional): the estimate's covariance over ``[x y z w_x w_y w_z]`` (m, rad,
        rotations about the camera axes), which then sizes the dead band instead of the measured noise.
        """
        self._check_time(t)
        values = self.step_values(_joint_angles(q).tolist(), T_camera_object, t, covariance)
        cached = self._error_cache
        if cached is not None and values[2] is cached[2]:  # the cache's own error array: the caller gets a copy
            values = (values[0], values[1], values[2].copy(), *values[3:])
        return _output_of(values)

    def _check_time(self, t: float) -> None:
        if not math.isfinite(t):
            raise ControlError(f"t: expected a finite time in s, got {t!r}")
        if self._last_t is not None and t < self._last_t:
            raise ControlError(f"t: expected a time >= the previous step's {self._last_t} s, got {t} s (call reset)")

    def step_values(
        self, q_values: list[float], T_camera_object: ArrayLike | None, t: float, covariance: ArrayLike | None = None
    ) -> StepValues:
        """:meth:`step` for joint angles already checked (five finite Python floats, rad: STYLE.md item 13, e.g. the
        ROS-free loop's own integrated state), returning the step's values (:data:`StepValues`: the rates as floats,
        the error possibly the controller's cached array, not to be changed) instead of a :class:`ControlOutput`.
        Everything else (time, estimate, covariance) is checked as by :meth:`step`, which is this plus the output."""
        last = self._last_t
        if not (last is not None and last <= t < math.inf):  # (a finite time, not before the last: no NaN passes)
            self._check_time(t)  # raises unless this is the first step
        self._last_t = float(t)
        if self.start_time is None:
            self.start_time = float(t)
        cfg = self.config
        if T_camera_object is None or self._T_Cd_O is None:
            return (
                [0.0] * N_JOINTS, _NO_ESTIMATE, np.full(6, np.nan),
                _weighted_condition(q_values, cfg.rotation_weight), 0.0, False, 1.0, 1.0, 0.0, _ALL_FALSE, _ALL_FALSE,
            )  # fmt: skip
        # The estimate is reused over several control ticks: the same bytes as the last checked one (for the
        # same goal) have the same error, so the check, the error and what depends on it alone (its values, the
        # gain, the norms, the convergence test) are done once per new estimate.
        cached = self._error_cache
        if (
            cached is not None
            and isinstance(T_camera_object, np.ndarray)
            and T_camera_object.shape == (4, 4)
            and T_camera_object.dtype is FLOAT64
            and T_camera_object.tobytes() == cached[0]
        ):
            _, T_C_O, e, R_Ed_E, values, lam, err_t, err_r, converged, rhs = cached
            new_estimate = False  # seen by _update_noise when it was new (the cache is set there)
        else:
            new_estimate = True
            try:
                T_C_O, rows = check_transform_rows(T_camera_object, "T_camera_object")
            except TransformError as exc:
                raise ControlError(str(exc)) from exc
            if rows == self._T_Cd_O_rows:  # np.array_equal on the two (4, 4) arrays: float == entry by entry
                e, R_Ed_E = np.zeros(6), [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # exactly zero
            else:
                goal = self._goal_rows
                if goal is None or goal[0] is not self.T_tool0_camera:  # T_Ed_O = T_E_C T_Cd_O, once per goal
                    goal = self._goal_rows = (
                        self.T_tool0_camera,
                        (self.T_tool0_camera @ self._T_Cd_O).tolist(),
                        self.T_tool0_camera.tolist(),
                    )
                e, R_Ed_E = _error_and_rotation(rows, goal[1], goal[2])
            T_C_O = T_C_O.copy()  # the cache's own copy: the caller may change its array in place
            lam = cfg.gain_for(e)
            values = e.tolist()
            x, y, z, a, b, c = values
            err_t, err_r = math.sqrt(x * x + y * y + z * z), math.sqrt(a * a + b * b + c * c)
            converged = err_t <= cfg.convergence_translation and err_r <= cfg.convergence_rotation  # is_converged(e)
            key = T_C_O.tobytes()
            b = _task_rhs(values, lam, cfg.rotation_weight)  # the law's right-hand side while this estimate lasts
            rhs = (b, _tool_rhs(R_Ed_E, b))
            self._error_cache = (key, T_C_O, e, R_Ed_E, values, lam, err_t, err_r, converged, rhs)
        cov = None
        if covariance is not None:
            cov = as_float_array(covariance, (6, 6), "covariance (m, rad)", ControlError)
        if new_estimate:
            self._update_noise(T_C_O, values, key)
        task = values
        if cfg.smooth_start_time > 0:
            rhs = None  # the task error changes every step
            if self._e0 is None:
                self._e0 = e.copy()
                self._t0 = float(t)
            task = (e - self._e0 * math.exp(-(t - self._t0) / cfg.smooth_start_time)).tolist()
        if converged and self.converged_at is None:
            self.converged_at = float(t)
        elif not converged and not self._holding:
            self.converged_at = None
        if cfg.hold_at_convergence:
            if cov is not None:
                band_t, band_r = self.hold_band(cov)
            else:  # the measured noise changes with new estimates only
                band = self._noise_band
                if band is None:
                    band = self._noise_band = self.hold_band(None)
                band_t, band_r = band
            if self._holding and (err_t > cfg.resume_factor * band_t or err_r > cfg.resume_factor * band_r):
                self._holding = False
                if not converged:
                    self.converged_at = None
            elif not self._holding and err_t <= band_t and err_r <= band_r:
                self._holding = True
            if self._holding:  # the command is zero: the law is not evaluated, only the condition number
                if self.converged_at is None:
                    self.converged_at = float(t)
                return (
                    [0.0] * N_JOINTS, _CONVERGED, e, _weighted_condition(q_values, cfg.rotation_weight),
                    lam, True, 1.0, 1.0, 0.0, _ALL_FALSE, _ALL_FALSE,
                )  # fmt: skip
        return _command(q_values, e, R_Ed_E, task, lam, cfg, converged, rhs)


def _skew(v: FloatArray) -> FloatArray:
    """``[v]x`` (3x3), so that ``[v]x w = v x w``."""
    x, y, z = v.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
