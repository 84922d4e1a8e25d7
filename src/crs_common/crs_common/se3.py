"""Homogeneous transforms, the paper's ZYX Euler angles and the [t; theta*u] pose vector.

Naming: ``T_a_b`` is the pose of frame b expressed in frame a (4x4), so ``T_a_c = T_a_b @ T_b_c``.
Rotations go through ``scipy.spatial.transform.Rotation``; nothing here hand-writes a conversion.

The paper's eq. (1) writes ``R(phi, alpha, psi) = Rz(phi) Ry(alpha) Rx(psi)``: intrinsic ZYX, which is
scipy's ``Rotation.from_euler("ZYX", [phi, alpha, psi])``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from .validation import CrsValueError, FloatArray, as_float_array


class TransformError(CrsValueError):
    """A matrix that should be a rigid transform or rotation is not one."""


#: Tolerance on ``R^T R = I`` and ``det R = 1`` for :func:`check_transform`.
ORTHONORMAL_TOL = 1e-6


def make_T(R_a_b: ArrayLike, t_a_b: ArrayLike) -> FloatArray:
    """Build ``T_a_b`` from a rotation matrix (3,3) and a translation (3,) (metres)."""
    R = as_float_array(R_a_b, (3, 3), "rotation", TransformError)
    t = as_float_array(t_a_b, (3,), "translation", TransformError)
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def pose_to_T(pose: ArrayLike) -> FloatArray:
    """``T_a_b`` from ``[x, y, z, phi, alpha, psi]``: translation (m) and ZYX Euler angles (rad), eq. (1)."""
    w = as_float_array(pose, (6,), "pose [x, y, z, phi, alpha, psi]", TransformError)
    return make_T(Rotation.from_euler("ZYX", w[3:]).as_matrix(), w[:3])


def T_to_pose(T_a_b: ArrayLike) -> FloatArray:
    """Inverse of :func:`pose_to_T`: ``[x, y, z, phi, alpha, psi]`` with ZYX Euler angles (rad).

    At the Euler singularity (alpha = +-pi/2) scipy picks one of the equivalent angle sets.
    """
    T = check_transform(T_a_b)
    euler = Rotation.from_matrix(T[:3, :3]).as_euler("ZYX")
    return np.concatenate([T[:3, 3], euler])


def inverse(T_a_b: ArrayLike) -> FloatArray:
    """``T_b_a`` from ``T_a_b``, using ``R^T`` (exact for a rigid transform)."""
    T = check_transform(T_a_b)
    R_t = T[:3, :3].T
    return make_T(R_t, -R_t @ T[:3, 3])


def thetau(R_a_b: ArrayLike) -> FloatArray:
    """The rotation vector theta*u (rad) of a rotation matrix, with theta in [0, pi].

    At exactly theta = pi both u and -u describe the rotation; scipy's choice is kept (it is
    deterministic for a given matrix), so the error's norm is still pi and the law turns either way.
    """
    R = as_float_array(R_a_b, (3, 3), "rotation", TransformError)
    return np.asarray(Rotation.from_matrix(R).as_rotvec(), dtype=np.float64)


def T_to_tu(T_a_b: ArrayLike) -> FloatArray:
    """The 6-vector ``[t; theta*u]`` of ``T_a_b``: translation (m) then rotation vector (rad)."""
    T = check_transform(T_a_b)
    return np.concatenate([T[:3, 3], thetau(T[:3, :3])])


def tu_to_T(tu: ArrayLike) -> FloatArray:
    """Inverse of :func:`T_to_tu`."""
    v = as_float_array(tu, (6,), "[t; theta*u]", TransformError)
    return make_T(Rotation.from_rotvec(v[3:]).as_matrix(), v[:3])


def quaternion_xyzw(T_a_b: ArrayLike) -> FloatArray:
    """Unit quaternion (x, y, z, w) of the rotation of ``T_a_b``, as geometry_msgs/Quaternion orders it."""
    T = check_transform(T_a_b)
    return np.asarray(Rotation.from_matrix(T[:3, :3]).as_quat(), dtype=np.float64)


def T_from_position_quaternion(position: ArrayLike, quat_xyzw: ArrayLike) -> FloatArray:
    """``T_a_b`` from a position (3,) and a quaternion (x, y, z, w); the quaternion need not be unit."""
    q = as_float_array(quat_xyzw, (4,), "quaternion (x, y, z, w)", TransformError)
    norm = float(np.linalg.norm(q))
    if not norm > 1e-9:
        raise TransformError(f"quaternion (x, y, z, w): expected a non-zero quaternion, got {q.tolist()}")
    return make_T(Rotation.from_quat(q / norm).as_matrix(), position)


def project_to_so3(M: ArrayLike) -> FloatArray:
    """The rotation matrix nearest to M in the Frobenius norm (SVD, with det = +1)."""
    A = as_float_array(M, (3, 3), "matrix", TransformError)
    U, _, Vt = np.linalg.svd(A)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt))) or 1.0])
    return np.asarray(U @ D @ Vt, dtype=np.float64)


def check_transform(T_a_b: ArrayLike, name: str = "transform") -> FloatArray:
    """Return ``T_a_b`` as a float array after checking it is a finite rigid 4x4 transform."""
    T = as_float_array(T_a_b, (4, 4), name, TransformError)
    if not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0]):
        raise TransformError(f"{name}: expected last row [0, 0, 0, 1], got {T[3].tolist()}")
    R = T[:3, :3]
    err = float(np.abs(R.T @ R - np.eye(3)).max())
    if err > ORTHONORMAL_TOL or np.linalg.det(R) < 0:
        raise TransformError(
            f"{name}: expected an orthonormal rotation block with det +1, got |R^T R - I| = {err:.2e}, "
            f"det = {np.linalg.det(R):.6f}"
        )
    return T
