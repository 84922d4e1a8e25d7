"""DH kinematics and geometric Jacobian of the 5-DOF CRS Catalyst-5T arm (the paper's Table 1, eqs. (3)-(7)).

Standard (distal) DH: ``A_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` with ``theta_i = q_i``. Frame 0 is
``base_link``; frame 5 (after the last joint) is ``tool0``, the flange. Angles in radians, lengths in
metres. No rclpy here: arrays in, arrays out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from crs_common.validation import CrsValueError, FloatArray, as_float_array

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
    """All link frames ``T_base_i`` for i = 0..5, shape (6, 4, 4); ``[0]`` is identity, ``[5]`` is tool0."""
    qv = _joints(q)
    frames = np.empty((N_JOINTS + 1, 4, 4))
    frames[0] = np.eye(4)
    for i, (alpha, a, d) in enumerate(DH_TABLE):
        frames[i + 1] = frames[i] @ dh_transform(qv[i], d, a, alpha)
    return frames


def forward_kinematics(q: ArrayLike) -> FloatArray:
    """``T_base_tool0`` (4x4) for joint angles q (5,) in rad: the paper's H = H_4^0 of eq. (3)."""
    return link_frames(q)[-1]


def jacobian(q: ArrayLike) -> FloatArray:
    """Geometric Jacobian (6x5) of the tool0 origin, rows ``[v; w]`` in ``base_link`` (eqs. (5)-(7)).

    Column i is ``[z_i x (o_5 - o_i); z_i]`` with ``z_i``, ``o_i`` the z axis and origin of link frame
    i (the axis of joint i). The paper's eq. (6) prints ``O_i - O_0``; the lever arm from the joint
    axis to the end effector, ``o_5 - o_i``, is the standard form and the one finite differences confirm.
    """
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
