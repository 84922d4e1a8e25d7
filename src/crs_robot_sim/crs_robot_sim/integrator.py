"""Joint-velocity integration of the simulated arm: what the robot_sim node and the closed-loop check step.

A commanded joint-velocity vector is saturated per joint at the velocity limits (as a drive saturates),
integrated with an explicit Euler step, and the result clamped into the joint limits. The velocity
actually applied over the step, ``(q_next - q) / dt``, is returned so that ``/joint_states`` reports
what the arm really did (zero on a joint held at its limit).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crs_common.validation import FloatArray, as_float_array

from .kinematics import JOINT_LIMITS, N_JOINTS, VELOCITY_LIMITS, KinematicsError


@dataclass(frozen=True)
class JointStep:
    """One integration step: new positions (rad), applied velocities (rad/s), joints held at a limit."""

    q: FloatArray
    qdot: FloatArray
    at_limit: NDArray[np.bool_]


@dataclass(frozen=True)
class JointLimits:
    """The arm's limits, checked once: positions ``[min, max]`` per joint (5, 2) rad, speeds (5,) rad/s."""

    position: FloatArray
    velocity: FloatArray

    @classmethod
    def checked(
        cls, position: ArrayLike, velocity: ArrayLike, error: type[ValueError] = KinematicsError
    ) -> JointLimits:
        """The limits, or ``error`` unless min <= max for every joint and every speed limit is >= 0."""
        lim = as_float_array(position, (N_JOINTS, 2), "joint limits [min, max] (rad)", error)
        vmax = as_float_array(velocity, (N_JOINTS,), "velocity_limits (rad/s)", error)
        if np.any(lim[:, 0] > lim[:, 1]):
            raise error(f"joint limits: expected min <= max for every joint, got {lim.tolist()}")
        if np.any(vmax < 0):
            raise error(f"velocity_limits: expected values >= 0 rad/s, got {vmax.tolist()}")
        return cls(lim, vmax)


#: The CRS arm's own limits (:data:`~crs_robot_sim.kinematics.JOINT_LIMITS`, ``VELOCITY_LIMITS``).
ARM_LIMITS = JointLimits.checked(JOINT_LIMITS, VELOCITY_LIMITS)


def integrate_joints(q: ArrayLike, qdot_command: ArrayLike, dt: float, limits: JointLimits = ARM_LIMITS) -> JointStep:
    """Euler step ``q + dt * clip(qdot, -vmax, vmax)``, clamped into ``[q_min, q_max]``."""
    qv = as_float_array(q, (N_JOINTS,), "q (joint angles, rad)", KinematicsError)
    cmd = as_float_array(qdot_command, (N_JOINTS,), "joint velocity command (rad/s)", KinematicsError)
    if not (np.isfinite(dt) and dt > 0):
        raise KinematicsError(f"dt: expected a finite time step > 0 s, got {dt}")
    return euler_step(qv, cmd, dt, limits.position, limits.velocity)


def euler_step(q: FloatArray, qdot_command: FloatArray, dt: float, lim: FloatArray, vmax: FloatArray) -> JointStep:
    """:func:`integrate_joints` on trusted arrays (q (5,), command (5,), limits (5, 2), vmax (5,)): no checks."""
    q_next, qdot, at_limit = euler_step_values(q.tolist(), qdot_command.tolist(), dt, lim.tolist(), vmax.tolist())
    return JointStep(np.array(q_next), np.array(qdot), np.array(at_limit))


def euler_step_values(
    q: list[float], qdot_command: list[float], dt: float, lim: list[list[float]], vmax: list[float]
) -> tuple[list[float], list[float], list[bool]]:
    """:func:`euler_step` on Python floats (q, command, vmax: 5 values; lim: 5 ``[min, max]`` pairs; trusted):
    ``(q_next, qdot applied, at_limit)``, for loops that keep the state as floats (the ROS-free closed loop).

    Five joints, written out: cheaper than a dozen ufunc calls or a loop over the joints. The operations of the array
    form ``q + dt * min(max(qdot, -vmax), vmax)`` clamped by ``min(max(., lo), hi)``, then ``(q_next - q) / dt``,
    in the same order (IEEE arithmetic: the same floats as numpy's); ``min``/``max`` written as the comparisons
    Python's builtins make (``max(a, b)`` is b only if ``b > a``, ``min(a, b)`` b only if ``b < a``).
    """
    q0, q1, q2, q3, q4 = q
    c0, c1, c2, c3, c4 = qdot_command
    (lo0, hi0), (lo1, hi1), (lo2, hi2), (lo3, hi3), (lo4, hi4) = lim
    v0, v1, v2, v3, v4 = vmax
    # joint by joint, written out (five joints): saturate, step, clamp, then the velocity applied
    c = -v0 if -v0 > c0 else c0  # max(c0, -v0)
    t0 = q0 + dt * (v0 if v0 < c else c)  # min(., v0)
    n0 = lo0 if lo0 > t0 else t0  # max(t0, lo0)
    if hi0 < n0:  # min(., hi0)
        n0 = hi0
    c = -v1 if -v1 > c1 else c1
    t1 = q1 + dt * (v1 if v1 < c else c)
    n1 = lo1 if lo1 > t1 else t1
    if hi1 < n1:
        n1 = hi1
    c = -v2 if -v2 > c2 else c2
    t2 = q2 + dt * (v2 if v2 < c else c)
    n2 = lo2 if lo2 > t2 else t2
    if hi2 < n2:
        n2 = hi2
    c = -v3 if -v3 > c3 else c3
    t3 = q3 + dt * (v3 if v3 < c else c)
    n3 = lo3 if lo3 > t3 else t3
    if hi3 < n3:
        n3 = hi3
    c = -v4 if -v4 > c4 else c4
    t4 = q4 + dt * (v4 if v4 < c else c)
    n4 = lo4 if lo4 > t4 else t4
    if hi4 < n4:
        n4 = hi4
    return (
        [n0, n1, n2, n3, n4],
        [(n0 - q0) / dt, (n1 - q1) / dt, (n2 - q2) / dt, (n3 - q3) / dt, (n4 - q4) / dt],
        [
            n0 != t0 or (n0 <= lo0 and c0 < 0) or (n0 >= hi0 and c0 > 0),
            n1 != t1 or (n1 <= lo1 and c1 < 0) or (n1 >= hi1 and c1 > 0),
            n2 != t2 or (n2 <= lo2 and c2 < 0) or (n2 >= hi2 and c2 > 0),
            n3 != t3 or (n3 <= lo3 and c3 < 0) or (n3 >= hi3 and c3 > 0),
            n4 != t4 or (n4 <= lo4 and c4 < 0) or (n4 >= hi4 and c4 > 0),
        ],
    )
