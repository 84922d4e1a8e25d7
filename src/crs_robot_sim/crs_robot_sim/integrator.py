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

    Five joints: cheaper than a dozen ufunc calls. The operations of the array form
    ``q + dt * min(max(qdot, -vmax), vmax)`` clamped by ``min(max(., lo), hi)``, then ``(q_next - q) / dt``,
    in the same order (IEEE arithmetic: the same floats as numpy's); ``min``/``max`` written as the comparisons
    Python's builtins make (``max(a, b)`` is b only if ``b > a``, ``min(a, b)`` b only if ``b < a``).
    """
    q_next: list[float] = []
    qdot: list[float] = []
    at_limit: list[bool] = []
    for qi, ci, (lo, hi), vi in zip(q, qdot_command, lim, vmax, strict=True):
        c = -vi if -vi > ci else ci  # max(ci, -vi)
        target = qi + dt * (vi if vi < c else c)  # min(., vi)
        qn = lo if lo > target else target  # max(target, lo)
        if hi < qn:  # min(., hi)
            qn = hi
        q_next.append(qn)
        qdot.append((qn - qi) / dt)
        at_limit.append(qn != target or (qn <= lo and ci < 0) or (qn >= hi and ci > 0))
    return q_next, qdot, at_limit
