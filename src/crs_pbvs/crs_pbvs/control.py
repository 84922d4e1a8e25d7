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
import operator
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property
from typing import cast

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

import crs_robot_sim.kinematics as kinematics
from crs_common.se3 import TransformError, check_transform, rotation_from_thetau_values, thetau_values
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
    T_C_O: FloatArray, T_Ed_O: FloatArray | Rows, T_E_C: FloatArray | Rows
) -> tuple[FloatArray, Rows]:
    """``(e, R_Ed_E as rows)`` from checked transforms, with ``T_Ed_O = T_E_C T_Cd_O`` (fixed per goal; it and
    ``T_E_C`` as arrays or rows).

    ``T_E_O = T_E_C T_C_O`` and ``T_Ed_E = T_Ed_O T_O_E``: ``R_Ed_E = R_Ed_O R_E_O^T``, ``t_Ed_E = t_Ed_O -
    R_Ed_E t_E_O``, on Python floats (the products of 3x3 blocks cost less than numpy's call overhead).
    """
    (a00, a01, a02, ax), (a10, a11, a12, ay), (a20, a21, a22, az) = (
        T_E_C.tolist() if isinstance(T_E_C, np.ndarray) else T_E_C
    )[:3]
    (c00, c01, c02, cx), (c10, c11, c12, cy), (c20, c21, c22, cz), _ = T_C_O.tolist()
    (d00, d01, d02, dx), (d10, d11, d12, dy), (d20, d21, d22, dz) = (
        T_Ed_O.tolist() if isinstance(T_Ed_O, np.ndarray) else T_Ed_O
    )[:3]
    # R_E_O = R_E_C R_C_O (rows e0, e1, e2), t_E_O = R_E_C t_C_O + t_E_C
    e0 = (a00 * c00 + a01 * c10 + a02 * c20, a00 * c01 + a01 * c11 + a02 * c21, a00 * c02 + a01 * c12 + a02 * c22)
    e1 = (a10 * c00 + a11 * c10 + a12 * c20, a10 * c01 + a11 * c11 + a12 * c21, a10 * c02 + a11 * c12 + a12 * c22)
    e2 = (a20 * c00 + a21 * c10 + a22 * c20, a20 * c01 + a21 * c11 + a22 * c21, a20 * c02 + a21 * c12 + a22 * c22)
    tx = a00 * cx + a01 * cy + a02 * cz + ax
    ty = a10 * cx + a11 * cy + a12 * cz + ay
    tz = a20 * cx + a21 * cy + a22 * cz + az
    R = [
        [d0 * f0 + d1 * f1 + d2 * f2 for f0, f1, f2 in (e0, e1, e2)]  # row i of R_Ed_O dotted with row j of R_E_O
        for d0, d1, d2 in ((d00, d01, d02), (d10, d11, d12), (d20, d21, d22))
    ]
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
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


def desired_base_rotation(R_Ed_E: FloatArray | Rows, T_B_E: FloatArray | Rows) -> Rows:
    """``R_Ed_B = R_Ed_E R_B_E^T`` (rows of Python floats) from ``R_Ed_E`` (3x3) and ``T_base_tool0`` (its
    rotation block is read), arrays or rows: the rotation of the task Jacobian (stage 1), on floats."""
    a: Rows = R_Ed_E.tolist() if isinstance(R_Ed_E, np.ndarray) else R_Ed_E
    t: Rows = T_B_E.tolist() if isinstance(T_B_E, np.ndarray) else T_B_E
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    t0, t1, t2 = t[0], t[1], t[2]
    b00, b01, b02, b10, b11, b12, b20, b21, b22 = t0[0], t0[1], t0[2], t1[0], t1[1], t1[2], t2[0], t2[1], t2[2]
    return [
        [a00 * b00 + a01 * b01 + a02 * b02, a00 * b10 + a01 * b11 + a02 * b12, a00 * b20 + a01 * b21 + a02 * b22],
        [a10 * b00 + a11 * b01 + a12 * b02, a10 * b10 + a11 * b11 + a12 * b12, a10 * b20 + a11 * b21 + a12 * b22],
        [a20 * b00 + a21 * b01 + a22 * b02, a20 * b10 + a21 * b11 + a22 * b12, a20 * b20 + a21 * b21 + a22 * b22],
    ]


def task_jacobian(R_Ed_B: FloatArray, J: FloatArray) -> FloatArray:
    """Stage 1: ``A = blockdiag(R_Ed_B, R_Ed_B) J`` (6x5), the derivative of ``e`` w.r.t. q (eq. (28)).

    ``d/dt t_Ed_E = R_Ed_B v_B`` and (with ``L_w theta*u = theta*u``) the rotation rows likewise, so
    ``de/dt = A qdot`` along the error's own direction.
    """
    A = np.empty((6, J.shape[1]))
    A[:3] = R_Ed_B @ J[:3]
    A[3:] = R_Ed_B @ J[3:]
    return A


@dataclass(eq=False)
class DampedLeastSquares:
    """Stage 2: the weighted, damped least-squares problem ``min ||W A x - b||^2 + mu^2 ||x||^2`` by one SVD.

    ``W J = U_J diag(s) V^T``; since ``W`` is a multiple of I on each 3-block it commutes with
    ``blockdiag(R_Ed_B, R_Ed_B)``, so ``W A = (blockdiag(R_Ed_B) U_J) diag(s) V^T``: ``s`` are also the
    singular values of ``W A`` and ``condition_number`` is the one of ``W J`` (inf when ``s_min <= 1e-12
    s_max``). ``mu^2 = damping^2 (1 - (s_min / damping_threshold)^2)`` below the threshold, else 0.
    :meth:`solve` gives ``x = V diag(s / (s^2 + mu^2)) U_J^T blockdiag(R_B_Ed) b`` and :meth:`inverse_diagonal`
    the diagonal of ``(A^T W^2 A + mu^2 I)^+`` (terms with ``s^2 + mu^2 <= 1e-15 (s_max^2 + mu^2)`` dropped,
    as ``pinv``).
    """

    WJ: FloatArray  # (6,5) W J
    R_rows: Rows  # R_Ed_B (3,3) as rows of floats
    U_J: FloatArray  # (6,5) left singular vectors of W J
    s: FloatArray  # (5,) descending
    Vt: FloatArray  # (5,5)
    mu: float
    condition_number: float
    inverse_values: tuple[float, ...]  # (5,) 1 / (s^2 + mu^2), the dropped terms 0
    gain: FloatArray  # (5,) s / (s^2 + mu^2), the dropped terms 0

    @property
    def R_Ed_B(self) -> FloatArray:
        """``R_Ed_B`` (3,3)."""
        return np.array(self.R_rows)

    @cached_property
    def inverse_spectrum(self) -> FloatArray:
        """(5,) ``1 / (s^2 + mu^2)``, the dropped terms 0 (formed only when the joint-limit stage needs it)."""
        return np.array(self.inverse_values)

    @cached_property
    def U(self) -> FloatArray:
        """Left singular vectors of ``W A``: ``blockdiag(R_Ed_B) U_J`` (6,5), orthonormal columns."""
        return task_jacobian(self.R_Ed_B, self.U_J)

    @cached_property
    def Aw(self) -> FloatArray:
        """``W A = blockdiag(R_Ed_B, R_Ed_B) W J`` (6,5), formed only when the joint-limit stage needs it."""
        return task_jacobian(self.R_Ed_B, self.WJ)

    def solve(self, b: FloatArray | list[float]) -> FloatArray:
        """x of the problem without joint-limit penalty (all joints active); ``U^T b = U_J^T blockdiag(R_B_Ed) b``.

        ``blockdiag(R_B_Ed) b`` (the rows ``b_k^T R_Ed_B`` of the two 3-blocks ``b_k``) on floats."""
        b0, b1, b2, b3, b4, b5 = b.tolist() if isinstance(b, np.ndarray) else b
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self.R_rows
        rotated = [
            b0 * r00 + b1 * r10 + b2 * r20,
            b0 * r01 + b1 * r11 + b2 * r21,
            b0 * r02 + b1 * r12 + b2 * r22,
            b3 * r00 + b4 * r10 + b5 * r20,
            b3 * r01 + b4 * r11 + b5 * r21,
            b3 * r02 + b4 * r12 + b5 * r22,
        ]
        return self.Vt.T @ (self.gain * (self.U_J.T @ rotated))

    def inverse_diagonal(self) -> FloatArray:
        """The diagonal (5,) of ``(A^T W^2 A + mu^2 I)^+``: ``sum_k V_ik^2 / (s_k^2 + mu^2)``."""
        return np.asarray((self.Vt * self.Vt).T @ self.inverse_spectrum, dtype=np.float64)


def damped_weighted_least_squares(
    J: FloatArray | Rows, R_Ed_B: FloatArray | Rows, w: FloatArray, damping: float, damping_threshold: float
) -> DampedLeastSquares:
    """Stage 2 set-up: one SVD, of ``W J`` (``w`` the diagonal of W); the condition number and the damping.

    The SVD is of ``W J`` alone (``W A`` has the same singular values and ``V``), so the condition number
    depends on q only, exactly, whatever the error. ``J`` (6,5) and ``R_Ed_B`` (3,3) as arrays or rows.
    """
    Ja: FloatArray = np.array(J) if isinstance(J, list) else J
    R_rows: Rows = R_Ed_B.tolist() if isinstance(R_Ed_B, np.ndarray) else R_Ed_B
    WJ = Ja if w is _UNIT_WEIGHTS else w[:, None] * Ja  # (1.0 * x is x exactly)
    # OpenCV's one-sided Jacobi SVD: an eighth of LAPACK dgesdd's call cost here (tested against LAPACK); float64
    # in, float64 out
    sv, U_J, Vt = cast("tuple[FloatArray, FloatArray, FloatArray]", cv2.SVDecomp(WJ))
    s = sv[:, 0]
    s_list = s.tolist()
    s0, s_min = _checked_extremes(s_list, Ja)
    cond = _condition_number(s0, s_min)
    mu = 0.0
    if damping > 0 and s_min < damping_threshold:
        mu = damping * math.sqrt(1.0 - (s_min / damping_threshold) ** 2)
    d = [v * v + mu * mu for v in s_list]
    floor = 1e-15 * d[0]
    inv = [1.0 / v if v > floor else 0.0 for v in d]
    return DampedLeastSquares(
        WJ, R_rows, U_J, s, Vt, mu, cond, tuple(inv), np.array([a * b for a, b in zip(s_list, inv, strict=True)])
    )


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
    peak = max(map(operator.truediv, map(abs, qdot.tolist()), vmax.tolist()))
    return 1.0 if peak <= 1.0 else 1.0 / peak


def clearance(q: FloatArray | list[float], lim: FloatArray | tuple[tuple[float, float], ...]) -> float:
    """The smallest distance (rad) of any joint (q as an array or floats) to either of its limits (5, 2)
    (negative outside)."""
    lo_hi = lim.tolist() if type(lim) is np.ndarray else lim
    qs = q.tolist() if type(q) is np.ndarray else q
    lows, highs = zip(*lo_hi, strict=True)
    return min(min(map(operator.sub, qs, lows)), min(map(operator.sub, highs, qs)))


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
    Aw = dls.Aw
    mu = dls.mu
    b = np.asarray(b, dtype=np.float64)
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


def _checked_extremes(s: list[float], J: FloatArray) -> tuple[float, float]:
    """``(s_max, s_min)`` of singular values in descending order, or a :class:`ControlError` when they are not
    (a NaN, a negative value or a wrong order: the SVD failed)."""
    s0, s_min = s[0], s[-1]
    if not (s0 >= s_min >= 0.0 and all(map(operator.ge, s, s[1:])) and math.isfinite(s0)):
        raise ControlError(
            f"SVD of W J: expected finite singular values in descending order, got {s} at J = {J.tolist()}"
        )
    return s0, s_min


def _weighted_condition(J: FloatArray, w: FloatArray) -> float:
    """The condition number of ``W J`` from its singular values alone (no estimate, the hold, the look-ahead)."""
    sv = cv2.SVDecomp(w[:, None] * J, flags=cv2.SVD_NO_UV)[0]
    return _condition_number(*_checked_extremes(sv[:, 0].tolist(), J))


def singularity_stage(q: FloatArray, qdot: FloatArray, condition_number: float, w: FloatArray,
                      cfg: ControllerConfig) -> float:
    """Stage 5: the factor in [0, 1] of the singularity deceleration on the condition number of ``W J``.

    1 up to ``singularity_decelerate``, falling linearly to 0 at ``singularity_halt``; both thresholds times
    ``singularity_leaving_factor`` when a small step along ``qdot`` lowers the condition number (leaving).
    """
    cond = condition_number
    if cond <= cfg.singularity_decelerate:
        return 1.0  # below both thresholds whatever the direction (the leaving factor is >= 1)
    approaching = True
    norm = float(np.linalg.norm(qdot))
    if cond < math.inf and norm > 0:
        ahead = q + (1e-4 / norm) * qdot
        approaching = _weighted_condition(kinematics.jacobian(ahead), w) > cond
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
    qv = _joint_angles(q)
    e = _check_error(error)
    e_task = e if task_error is None else as_float_array(task_error, (6,), "task_error", ControlError)
    lam = cfg.gain_for(e) if gain is None else float(gain)
    _positive("gain", lam, "1/s")
    R_Ed_E = rotation_from_thetau_values(*e[3:].tolist())
    return _command(qv, e, R_Ed_E, e_task, lam, cfg)


_ALL_FALSE = (False,) * N_JOINTS


def _command(
    qv: FloatArray,
    e: FloatArray,
    R_Ed_E: Rows,
    e_task: FloatArray,
    lam: float,
    cfg: ControllerConfig,
    converged: bool | None = None,
) -> ControlOutput:
    """The five stages on trusted inputs (q (5,), e (6,), its rotation R_Ed_E, the task error, lambda; and
    ``cfg.is_converged(e)`` when the caller knows it already).

    Away from every joint-limit margin (the common case) stages 3 and 4 reduce to stage 2's solution and the
    speed scaling, inside the stage functions themselves: there is one implementation of the law.
    """
    q_values = qv.tolist()  # checked by the callers (_joint_angles)
    T_B_E, J = kinematics.forward_kinematics_and_jacobian_values(q_values)  # floats: T is read, J goes to the SVD
    R_Ed_B = desired_base_rotation(R_Ed_E, T_B_E)  # = (R_B_E R_Ed_E^T)^T
    w = cfg.weights
    lim, vmax, margin = cfg.limits, cfg.vmax, cfg.joint_limit_margin
    dls = damped_weighted_least_squares(J, R_Ed_B, w, cfg.damping, cfg.damping_threshold)
    clear = clearance(q_values, cfg.joint_limits) >= margin > 0  # the limits as floats: no conversion
    b = [v * -lam for v in e_task.tolist()] if w is _UNIT_WEIGHTS else -lam * w * e_task  # same floats at W = I
    limits = joint_limit_penalty(dls, b, qv, lim, vmax, margin, clear)
    qdot, velocity_scale, over = scale_to_limits(limits.qdot, qv, lim, vmax, margin, clear)
    singularity_scale = singularity_stage(qv, qdot, dls.condition_number, w, cfg)
    if singularity_scale != 1.0:
        qdot = qdot * singularity_scale
    if (limits.penalty is _NO_PENALTY and over is _NONE_OVER) or (  # identity: the stages' results when clear
        limits.active.all() and not over.any() and not limits.penalty.any()
    ):
        limited_joints = blocked_joints = _ALL_FALSE
    else:
        limited = (limits.penalty > 0) | ~limits.active | over
        limited_joints, blocked_joints = tuple(limited.tolist()), tuple((~limits.active).tolist())
    if converged is None:
        converged = cfg.is_converged(e)
    if converged:
        status = ControlStatus.CONVERGED
    elif singularity_scale == 0.0:
        status = ControlStatus.HALTED_SINGULARITY
    elif limited_joints is not _ALL_FALSE and any(limited_joints):
        status = ControlStatus.AT_JOINT_LIMIT
    elif singularity_scale < 1.0:
        status = ControlStatus.DECELERATING_SINGULARITY
    else:
        status = ControlStatus.SERVOING
    return ControlOutput(
        joint_velocities=qdot + 0.0,  # no negative zeros
        status=status,
        error=e,
        condition_number=dls.condition_number,
        gain=lam,
        converged=converged,
        velocity_scale=velocity_scale,
        singularity_scale=singularity_scale,
        damping=dls.mu,
        limited_joints=limited_joints,
        blocked_joints=blocked_joints,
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
        except TransformError as exc:
            raise ControlError(str(exc)) from exc
        self._e0: FloatArray | None = None
        self._holding = False
        self.converged_at: float | None = None
        self._error_cache: tuple[bytes, FloatArray, FloatArray, Rows] | None = None  # (key, T_C_O, e, R_Ed_E)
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
        self._last_e: FloatArray | None = None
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

    def _update_noise(self, T_C_O: FloatArray, e: FloatArray) -> None:
        """Running variance of the error between successive *new* estimates (an estimate reused is skipped)."""
        key = T_C_O.tobytes()
        if key == self._last_key:
            return
        if self._last_e is not None:
            dx, dy, dz, da, db, dc = (e - self._last_e).tolist()
            samples = (0.5 * (dx * dx + dy * dy + dz * dz), 0.5 * (da * da + db * db + dc * dc))
            k = self.config.noise_smoothing
            self._noise_var = [
                v if math.isnan(old) else old + k * (v - old) for old, v in zip(self._noise_var, samples, strict=True)
            ]
            self._noise_band = None
        self._last_T_C_O = T_C_O
        self._last_key = key
        self._last_e = e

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
        if not math.isfinite(t):
            raise ControlError(f"t: expected a finite time in s, got {t!r}")
        if self._last_t is not None and t < self._last_t:
            raise ControlError(f"t: expected a time >= the previous step's {self._last_t} s, got {t} s (call reset)")
        qv = _joint_angles(q)
        self._last_t = float(t)
        if self.start_time is None:
            self.start_time = float(t)
        cfg = self.config
        if T_camera_object is None or self._T_Cd_O is None:
            J = kinematics.jacobian(qv)
            return ControlOutput(
                joint_velocities=np.zeros(N_JOINTS),
                status=ControlStatus.NO_ESTIMATE,
                error=np.full(6, np.nan),
                condition_number=_weighted_condition(J, cfg.weights),
                gain=0.0,
                converged=False,
            )
        # The estimate is reused over several control ticks: the same bytes as the last checked one (for the
        # same goal) have the same error, so the check and the error are done once per new estimate.
        cached = self._error_cache
        if (
            cached is not None
            and isinstance(T_camera_object, np.ndarray)
            and T_camera_object.shape == (4, 4)
            and T_camera_object.dtype is FLOAT64
            and T_camera_object.tobytes() == cached[0]
        ):
            T_C_O, e, R_Ed_E = cached[1], cached[2].copy(), cached[3]
        else:
            try:
                T_C_O = check_transform(T_camera_object, "T_camera_object")
            except TransformError as exc:
                raise ControlError(str(exc)) from exc
            if (T_C_O == self._T_Cd_O).all():  # np.array_equal on two (4, 4) arrays
                e, R_Ed_E = np.zeros(6), [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]  # exactly zero
            else:
                goal = self._goal_rows
                if goal is None or goal[0] is not self.T_tool0_camera:  # T_Ed_O = T_E_C T_Cd_O, once per goal
                    goal = self._goal_rows = (
                        self.T_tool0_camera,
                        (self.T_tool0_camera @ self._T_Cd_O).tolist(),
                        self.T_tool0_camera.tolist(),
                    )
                e, R_Ed_E = _error_and_rotation(T_C_O, goal[1], goal[2])
            T_C_O = T_C_O.copy()  # the cache's own copy: the caller may change its array in place
            self._error_cache = (T_C_O.tobytes(), T_C_O, e.copy(), R_Ed_E)
        cov = None
        if covariance is not None:
            cov = as_float_array(covariance, (6, 6), "covariance (m, rad)", ControlError)
        self._update_noise(T_C_O, e)
        task = None
        if cfg.smooth_start_time > 0:
            if self._e0 is None:
                self._e0 = e.copy()
                self._t0 = float(t)
            task = e - self._e0 * math.exp(-(t - self._t0) / cfg.smooth_start_time)
        lam = cfg.gain_for(e)
        x, y, z, a, b, c = e.tolist()
        err_t, err_r = math.sqrt(x * x + y * y + z * z), math.sqrt(a * a + b * b + c * c)
        converged = err_t <= cfg.convergence_translation and err_r <= cfg.convergence_rotation  # is_converged(e)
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
                return ControlOutput(
                    joint_velocities=np.zeros(N_JOINTS),
                    status=ControlStatus.CONVERGED,
                    error=e,
                    condition_number=_weighted_condition(kinematics.jacobian(qv), cfg.weights),
                    gain=lam,
                    converged=True,
                )
        return _command(qv, e, R_Ed_E, e if task is None else task, lam, cfg, converged)


def _skew(v: FloatArray) -> FloatArray:
    """``[v]x`` (3x3), so that ``[v]x w = v x w``."""
    x, y, z = v.tolist()
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
