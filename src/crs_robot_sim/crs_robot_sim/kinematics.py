"""DH kinematics and geometric Jacobian of the 5-DOF CRS Catalyst-5T arm (the paper's Table 1, eqs. (3)-(7)).

Standard (distal) DH: ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with ``theta_i = q_i``. Frame 0 is
``base_link``; frame 5 (after the last joint) is ``tool0``, the flange. Angles in radians, lengths in
metres. No rclpy here: arrays in, arrays out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from crs_common.validation import FLOAT64, CrsValueError, FloatArray, as_float_array

N_JOINTS = 5
JOINT_NAMES: tuple[str, ...] = ("waist", "shoulder", "elbow", "wrist_pitch", "wrist_roll")

#: Table 1: one row per joint, (alpha [rad], a [m], d [m]).
DH_TABLE: FloatArray = np.array(
    [
        [np.pi / 2, 0.0, 0.254],
        [0.0, 0.254, 0.0],
        [0.0, 0.254, 0.0],
        [-np.pi / 2, 0.0, 0.0],
        [0.0, 0.0, 0.0508],
    ]
)

#: Table 1 joint limits, [min, max] per joint (rad).
JOINT_LIMITS: FloatArray = np.radians([[-180.0, 180.0], [0.0, 45.0], [0.0, 120.0], [-45.0, 45.0], [-75.0, 75.0]])

#: Per-joint speed limits (rad/s). The paper gives none; 1 rad/s is well inside the real arm's
#: joint speeds and keeps the simulated servo smooth at the default rates.
VELOCITY_LIMITS: FloatArray = np.full(N_JOINTS, 1.0)


class KinematicsError(CrsValueError):
    """Invalid input to the kinematics functions (wrong shape, NaN, ...)."""


class JointLimitError(KinematicsError):
    """A joint configuration outside :data:`JOINT_LIMITS`."""


def _joints(q: ArrayLike, name: str = "q") -> FloatArray:
    return as_float_array(q, (N_JOINTS,), f"{name} (joint angles, rad)", KinematicsError)


def joint_values(q: ArrayLike) -> list[float]:
    """The five joint angles (rad) as Python floats, after the boundary check of :func:`_joints`.

    The common case (a float64 array of shape (5,)) costs well under a microsecond; anything else goes
    through :func:`crs_robot_sim.validation.as_float_array` and its error message.
    """
    if type(q) is np.ndarray and q.shape == (N_JOINTS,) and q.dtype is FLOAT64:
        values: list[float] = q.tolist()
    else:
        values = _joints(q).tolist()
    if not all(map(math.isfinite, values)):
        _joints(q)  # raises, naming the bad entries
    return values


def dh_transform(theta: float, d: float, a: float, alpha: float) -> FloatArray:
    """``A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha)``: pose of link frame i in frame i-1."""
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha), np.sin(alpha)
    return np.array(
        [
            [ct, -st * ca, st * sa, a * ct],
            [st, ct * ca, -ct * sa, a * st],
            [0.0, sa, ca, d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def link_frames(q: ArrayLike) -> FloatArray:
    """All link frames ``T_base_i`` for i = 0..5, shape (6, 4, 4); ``[0]`` is identity, ``[5]`` is tool0.

    The textbook product of the DH transforms of :data:`DH_TABLE`: the reference the closed forms below
    are tested against.
    """
    qv = _joints(q)
    frames = np.empty((N_JOINTS + 1, 4, 4))
    frames[0] = np.eye(4)
    for i, (alpha, a, d) in enumerate(DH_TABLE):
        frames[i + 1] = frames[i] @ dh_transform(qv[i], d, a, alpha)
    return frames


# -- closed forms of Table 1 (the hot path) -----------------------------------------------------------------
#
# Table 1 has the structure: joint 0 a waist (alpha = 90 deg, offset d0), joints 1-3 a planar chain about
# one axis (links a1, a2, then alpha = -90 deg), joint 4 a roll with flange offset d4. In link frame 1 the
# arm is planar: with s123 = sin(q1 + q2 + q3) etc., the flange origin is (X, Y, 0) with
#     X = a1 c1 + a2 c12 - d4 s123,   Y = a1 s1 + a2 s12 + d4 c123,
# and a vector (x, y, z) of frame 1 is (c0 x + s0 z, s0 x - c0 z, y) in base_link (R_base_1 of joint 0).
# The joint axes are z_0 = (0, 0, 1), z_1 = z_2 = z_3 = (s0, -c0, 0) and z_4 = R_base_1 (-s123, c123, 0).
_D0 = float(DH_TABLE[0, 2])
_A1 = float(DH_TABLE[1, 1])
_A2 = float(DH_TABLE[2, 1])
_D4 = float(DH_TABLE[4, 2])
_ALPHAS = np.round(np.degrees(DH_TABLE[:, 0]), 9).tolist()
if _ALPHAS != [90.0, 0.0, 0.0, -90.0, 0.0] or DH_TABLE[[0, 3, 4], 1].any() or DH_TABLE[1:4, 2].any():
    raise ImportError("kinematics: the closed forms are derived for the structure of Table 1; DH_TABLE differs")


#: The arm's state as the control law reads it (:func:`arm_values`): ``(c0, s0, c4, s4, c123, s123, X, Y, dx2, dy2,
#: dx3, dy3)``, the cosines and sines of q0, q4 and q1 + q2 + q3, the flange origin (X, Y) in link frame 1 and
#: ``(dx_i, dy_i) = o_5 - o_i`` for joints 2 and 3 (o_1 is frame 1's origin, so ``(dx_1, dy_1) = (X, Y)``).
ArmValues = tuple[float, float, float, float, float, float, float, float, float, float, float, float]


def arm_values(q: list[float]) -> ArmValues:
    """The closed form of Table 1 on five trusted joint angles (Python floats, finite, rad), as :data:`ArmValues`.

    In link frame 1 (``R_base_1 = [[c0, 0, s0], [s0, 0, -c0], [0, 1, 0]]``, rows ``[v; w]`` rotated by it) the
    Jacobian splits into two blocks with exact zeros elsewhere (:func:`frame1_jacobian`): the planar joints
    1-3 move ``(v_x, v_y, w_z)`` with columns ``(-dy_i, dx_i, 1)``, and the waist and the roll move
    ``(v_z, w_x, w_y)`` with columns ``(-X, 0, 1)`` and ``(0, -s123, c123)``. The tool's rotation in frame 1
    is ``R_1_tool0 = [[c4 c123, -s4 c123, -s123], [c4 s123, -s4 s123, c123], [-s4, -c4, 0]]``.
    """
    q0, q1, q2, q3, q4 = q
    cos, sin = math.cos, math.sin
    q12 = q1 + q2
    q123 = q12 + q3
    c123, s123 = cos(q123), sin(q123)
    u1, v1 = _A1 * cos(q1), _A1 * sin(q1)  # o_2 in frame 1
    u2, v2 = u1 + _A2 * cos(q12), v1 + _A2 * sin(q12)  # o_3 = o_4 in frame 1
    X, Y = u2 - _D4 * s123, v2 + _D4 * c123  # o_5 in frame 1
    return cos(q0), sin(q0), cos(q4), sin(q4), c123, s123, X, Y, X - u1, Y - v1, X - u2, Y - v2


def _fk_jacobian_values(q: list[float], with_jacobian: bool) -> tuple[list[list[float]], list[list[float]]]:
    """Closed-form ``T_base_tool0`` rows (4 x 4) and, if asked, the Jacobian rows (6 x 5; else []) as floats."""
    c0, s0, c4, s4, c123, s123, X, Y, dx2, dy2, dx3, dy3 = arm_values(q)
    c4c, c4s, s4c, s4s = c4 * c123, c4 * s123, s4 * c123, s4 * s123
    T = [
        [c0 * c4c - s0 * s4, -c0 * s4c - s0 * c4, -c0 * s123, c0 * X],
        [s0 * c4c + c0 * s4, -s0 * s4c + c0 * c4, -s0 * s123, s0 * X],
        [c4s, -s4s, c123, Y + _D0],
        [0.0, 0.0, 0.0, 1.0],
    ]
    if not with_jacobian:
        return T, []
    # columns 1-3: z_1 x (o_5 - o_i) = R_base_1 (-dy, dx, 0) with (dx, dy) = o_5 - o_i in frame 1
    J = [
        [-s0 * X, -c0 * Y, -c0 * dy2, -c0 * dy3, 0.0],
        [c0 * X, -s0 * Y, -s0 * dy2, -s0 * dy3, 0.0],
        [0.0, X, dx2, dx3, 0.0],
        [0.0, s0, s0, s0, -c0 * s123],
        [0.0, -c0, -c0, -c0, -s0 * s123],
        [1.0, 0.0, 0.0, 0.0, c123],
    ]
    return T, J


def frame1_jacobian(q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(R_base_1, J_1)``: the Jacobian expressed in link frame 1, ``J = blockdiag(R_base_1, R_base_1) J_1``
    (6x5, rows ``[v; w]``), with the block structure of :func:`arm_values` (the form the control law's SVD uses)."""
    c0, s0, _, _, c123, s123, X, Y, dx2, dy2, dx3, dy3 = arm_values(joint_values(q))
    R_base_1 = np.array([[c0, 0.0, s0], [s0, 0.0, -c0], [0.0, 1.0, 0.0]])
    J_1 = np.array(
        [
            [0.0, -Y, -dy2, -dy3, 0.0],
            [0.0, X, dx2, dx3, 0.0],
            [-X, 0.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 0.0, -s123],
            [1.0, 0.0, 0.0, 0.0, c123],
            [0.0, 1.0, 1.0, 1.0, 0.0],
        ]
    )
    return R_base_1, J_1


def forward_kinematics(q: ArrayLike) -> FloatArray:
    """``T_base_tool0`` (4x4) for joint angles q (5,) in rad: the paper's H = H_4^0 of eq. (3).

    Closed form of the DH product of Table 1 (equal to ``link_frames(q)[-1]`` to rounding).
    """
    return np.array(_fk_jacobian_values(joint_values(q), False)[0])


def jacobian(q: ArrayLike) -> FloatArray:
    """Geometric Jacobian (6x5) of the tool0 origin, rows ``[v; w]`` in ``base_link`` (eqs. (5)-(7)).

    Column i is ``[z_i x (o_5 - o_i); z_i]`` with ``z_i``, ``o_i`` the z axis and origin of link frame
    i (the axis of joint i). The paper's eq. (6) prints ``O_i - O_0``; the lever arm from the joint
    axis to the end effector, ``o_5 - o_i``, is the standard form and the one finite differences confirm.
    Closed form for Table 1 (see :func:`jacobian_from_frames` for the textbook product).
    """
    return np.array(_fk_jacobian_values(joint_values(q), True)[1])


def forward_kinematics_and_jacobian(q: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(T_base_tool0, J)`` together, sharing the trigonometry (what a control step needs)."""
    T, J = _fk_jacobian_values(joint_values(q), True)
    return np.array(T), np.array(J)


def forward_kinematics_and_jacobian_rows(q: ArrayLike) -> tuple[list[list[float]], list[list[float]]]:
    """``(T_base_tool0, J)`` as rows of Python floats (4 x 4 and 6 x 5): the control step's form, which reads
    a few entries of T and hands J to LAPACK (no array for T). The same closed form as
    :func:`forward_kinematics_and_jacobian`."""
    return _fk_jacobian_values(joint_values(q), True)


def forward_kinematics_and_jacobian_values(q: list[float]) -> tuple[list[list[float]], list[list[float]]]:
    """:func:`forward_kinematics_and_jacobian_rows` on five trusted joint angles (Python floats, finite, rad):
    no checks, for callers that validated q at their boundary."""
    return _fk_jacobian_values(q, True)


def forward_kinematics_values(q: list[float]) -> list[list[float]]:
    """:func:`forward_kinematics_rows` on five trusted joint angles (Python floats, finite, rad): no checks."""
    return _fk_jacobian_values(q, False)[0]


def forward_kinematics_rows(q: ArrayLike) -> list[list[float]]:
    """``T_base_tool0`` as rows (4 x 4) of Python floats: :func:`forward_kinematics` without the array."""
    return _fk_jacobian_values(joint_values(q), False)[0]


def forward_kinematics_many(q: ArrayLike) -> FloatArray:
    """``T_base_tool0`` (K, 4, 4) for K configurations q (K, 5) rad: :func:`forward_kinematics` vectorised over
    the rows (the closed form of Table 1 on arrays; equal to the per-row form to rounding), for evaluating a
    whole recorded trajectory at once."""
    qv = as_float_array(q, (None, N_JOINTS), "q (K, 5) joint angles, rad", KinematicsError)
    q0, q1, q2, q3, q4 = qv.T
    q12 = q1 + q2
    q123 = q12 + q3
    c0, s0, c4, s4 = np.cos(q0), np.sin(q0), np.cos(q4), np.sin(q4)
    c123, s123 = np.cos(q123), np.sin(q123)
    X = _A1 * np.cos(q1) + _A2 * np.cos(q12) - _D4 * s123  # o_5 in frame 1 (see _fk_jacobian_values)
    Y = _A1 * np.sin(q1) + _A2 * np.sin(q12) + _D4 * c123
    c4c, c4s, s4c, s4s = c4 * c123, c4 * s123, s4 * c123, s4 * s123
    T = np.zeros((len(qv), 4, 4))
    T[:, 0] = np.stack([c0 * c4c - s0 * s4, -c0 * s4c - s0 * c4, -c0 * s123, c0 * X], axis=1)
    T[:, 1] = np.stack([s0 * c4c + c0 * s4, -s0 * s4c + c0 * c4, -s0 * s123, s0 * X], axis=1)
    T[:, 2] = np.stack([c4s, -s4s, c123, Y + _D0], axis=1)
    T[:, 3, 3] = 1.0
    return T


def jacobian_from_frames(q: ArrayLike) -> FloatArray:
    """The geometric Jacobian from the textbook product :func:`link_frames` (the reference form)."""
    frames = link_frames(q)
    o_n = frames[-1, :3, 3]
    J = np.empty((6, N_JOINTS))
    for i in range(N_JOINTS):
        z_i = frames[i, :3, 2]
        J[:3, i] = np.cross(z_i, o_n - frames[i, :3, 3])
        J[3:, i] = z_i
    return J


@dataclass(frozen=True)
class Manipulability:
    """Singular-value summary of the Jacobian (the measures singularity handling uses)."""

    singular_values: FloatArray  # descending, (5,)
    condition_number: float  # sigma_max / sigma_min (inf at a singularity)
    sigma_min: float
    rank: int  # numerical rank at tolerance ``rank_tol``


def manipulability(q: ArrayLike, rank_tol: float = 1e-9) -> Manipulability:
    """Singular values, condition number and numerical rank of ``jacobian(q)``."""
    s = np.asarray(np.linalg.svd(jacobian(q), compute_uv=False), dtype=np.float64)
    sigma_min = float(s[-1])
    cond = float(s[0] / sigma_min) if sigma_min > rank_tol * max(1.0, float(s[0])) else float("inf")
    return Manipulability(s, cond, sigma_min, int(np.sum(s > rank_tol * max(1.0, float(s[0])))))


def condition_number(q: ArrayLike) -> float:
    """``sigma_max / sigma_min`` of the 6x5 Jacobian; ``inf`` where it loses rank (e.g. q = 0)."""
    return manipulability(q).condition_number


def within_limits(q: ArrayLike, limits: ArrayLike = JOINT_LIMITS, tol: float = 0.0) -> bool:
    """True when every joint is inside ``[min - tol, max + tol]``."""
    qv = _joints(q)
    lim = as_float_array(limits, (N_JOINTS, 2), "joint limits", KinematicsError)
    return bool(np.all(qv >= lim[:, 0] - tol) and np.all(qv <= lim[:, 1] + tol))


def check_limits(q: ArrayLike, limits: ArrayLike = JOINT_LIMITS, tol: float = 1e-9) -> FloatArray:
    """Return q as an array, or raise :class:`JointLimitError` naming every joint outside its limits."""
    qv = _joints(q)
    lim = as_float_array(limits, (N_JOINTS, 2), "joint limits", KinematicsError)
    bad = [
        f"{JOINT_NAMES[i]} = {np.degrees(qv[i]):.3f} deg not in "
        f"[{np.degrees(lim[i, 0]):.1f}, {np.degrees(lim[i, 1]):.1f}] deg"
        for i in range(N_JOINTS)
        if not lim[i, 0] - tol <= qv[i] <= lim[i, 1] + tol
    ]
    if bad:
        raise JointLimitError("joint limits: " + "; ".join(bad))
    return qv


def clamp_to_limits(q: ArrayLike, limits: ArrayLike = JOINT_LIMITS) -> FloatArray:
    """q with every joint clipped into its ``[min, max]``."""
    qv = _joints(q)
    lim = as_float_array(limits, (N_JOINTS, 2), "joint limits", KinematicsError)
    return np.clip(qv, lim[:, 0], lim[:, 1])
