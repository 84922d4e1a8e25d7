"""SE(3) and SO(3) of the whole project: homogeneous transforms, the paper's ZYX Euler angles, theta*u.

**Frame naming** (one scheme everywhere, DESIGN.md section 3). ``T_a_b`` is the pose of frame b
expressed in frame a (4x4), so ``T_a_c = T_a_b @ T_b_c`` reads correctly and ``P_a = R_a_b P_b + t_a_b``.
Frames are called by their DESIGN names: ``base`` (``base_link``), ``tool0``, ``camera``
(``camera_optical_frame``), ``object``; a desired frame adds ``desired`` (``T_cameradesired_object``).
Where a module writes the paper's letters (the control law: ``E`` = tool0, ``C`` = camera, ``O`` = object,
``Ed``/``Cd`` = desired), its docstring says so. A transform is never called a bare ``T`` or ``pose``.

**Euler angles.** The paper's eq. (1) writes ``R(phi, alpha, psi) = Rz(phi) Ry(alpha) Rx(psi)``: intrinsic
ZYX, which is scipy's ``Rotation.from_euler("ZYX", [phi, alpha, psi])``. A pose 6-vector is
``[x, y, z, phi, alpha, psi]`` (m, rad).

**Checked and fast forms.** The public conversions validate their input (shape, finiteness, a rigid
transform) and go through ``scipy.spatial.transform.Rotation``. The closed forms for hot paths
(:func:`rotation_zyx`, :func:`euler_zyx`, :func:`euler_rate_matrix`, :func:`rotvec_to_matrix`,
:func:`rotation_angle_between`, ``make_T(..., check=False)``, and on Python floats :func:`thetau_values` and
:func:`rotation_from_thetau_values`, the theta*u pair of the control law) take trusted arrays (STYLE.md item
13) and are tested against scipy and OpenCV (``src/crs_common/test/test_se3.py``,
``test_fast_forms.py``). :func:`thetau` and :func:`check_transform` are checked and still fast (closed
form on floats; they run on every estimate).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .validation import FLOAT64, CrsValueError, FloatArray, as_float_array


def _rotation() -> Any:
    """scipy's ``Rotation`` class, imported on first use: ``scipy.spatial`` is about half of every node's
    import time (0.5-1 s on this machine), and the nodes' hot paths use the closed forms below instead."""
    from scipy.spatial.transform import Rotation

    return Rotation


class TransformError(CrsValueError):
    """A matrix that should be a rigid transform or rotation is not one."""


#: Tolerance on ``R^T R = I`` and ``det R = 1`` for :func:`check_transform`.
ORTHONORMAL_TOL = 1e-6


def make_T(R_a_b: ArrayLike, t_a_b: ArrayLike, *, check: bool = True) -> FloatArray:
    """Build ``T_a_b`` from a rotation matrix (3,3) and a translation (3,) (metres).

    ``check=False`` skips the shape and finiteness checks, for trusted arrays on hot paths.
    """
    if check:
        R = as_float_array(R_a_b, (3, 3), "rotation", TransformError)
        t = as_float_array(t_a_b, (3,), "translation", TransformError)
    else:
        R, t = R_a_b, t_a_b  # type: ignore[assignment]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def euler_to_T(pose: ArrayLike) -> FloatArray:
    """``T_a_b`` from ``[x, y, z, phi, alpha, psi]``: translation (m) and ZYX Euler angles (rad), eq. (1)."""
    w = as_float_array(pose, (6,), "pose [x, y, z, phi, alpha, psi]", TransformError)
    return make_T(_rotation().from_euler("ZYX", w[3:]).as_matrix(), w[:3])


def T_to_euler(T_a_b: ArrayLike) -> FloatArray:
    """Inverse of :func:`euler_to_T`: ``[x, y, z, phi, alpha, psi]`` with ZYX Euler angles (rad).

    At the Euler singularity (alpha = +-pi/2) scipy picks one of the equivalent angle sets.
    """
    T = check_transform(T_a_b)
    euler = _rotation().from_matrix(T[:3, :3]).as_euler("ZYX")
    return np.concatenate([T[:3, 3], euler])


def inverse(T_a_b: ArrayLike, *, check: bool = True) -> FloatArray:
    """``T_b_a`` from ``T_a_b``, using ``R^T`` (exact for a rigid transform).

    ``check=False`` skips the rigid-transform check, for trusted arrays on hot paths.
    """
    T = check_transform(T_a_b) if check else np.asarray(T_a_b)
    R_t = T[:3, :3].T
    return make_T(R_t, -R_t @ T[:3, 3], check=check)


def quaternion_values(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w), not normalised, of an orthonormal rotation matrix given by its entries.

    Shepperd/Markley's method as scipy's ``Rotation.from_matrix``: the largest of ``tr R`` and the ``R_ii``
    picks the numerically stable formula (and makes that component positive). No checks.
    """
    tr = r00 + r11 + r22
    if tr >= r00 and tr >= r11 and tr >= r22:
        return r21 - r12, r02 - r20, r10 - r01, 1.0 + tr
    if r00 >= r11 and r00 >= r22:
        return 1.0 - tr + 2.0 * r00, r10 + r01, r20 + r02, r21 - r12
    if r11 >= r22:
        return r10 + r01, 1.0 - tr + 2.0 * r11, r21 + r12, r02 - r20
    return r20 + r02, r21 + r12, 1.0 - tr + 2.0 * r22, r10 - r01


def thetau_values(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> tuple[float, float, float]:
    """theta*u (rad) of an orthonormal rotation matrix given by its entries: the hot-path form of :func:`thetau`.

    The quaternion of :func:`quaternion_values`, made canonical (w >= 0, then the first non-zero of x, y, z
    positive, as scipy), then ``theta = 2 atan2(|v|, w)`` and ``theta*u = theta / sin(theta/2) v``
    (series ``2 + theta^2/12 + 7 theta^4/2880`` below 1e-3 rad, as scipy). No checks: the caller passes a
    rotation it trusts (orthonormal to rounding).
    """
    x, y, z, w = quaternion_values(r00, r01, r02, r10, r11, r12, r20, r21, r22)
    if w < 0 or (w == 0 and (x < 0 or (x == 0 and (y < 0 or (y == 0 and z < 0))))):
        x, y, z, w = -x, -y, -z, -w
    v = math.sqrt(x * x + y * y + z * z)
    n = math.sqrt(v * v + w * w)  # the quaternion's norm (it was not normalised above)
    angle = 2.0 * math.atan2(v, w)
    if angle <= 1e-3:
        a2 = angle * angle
        scale = (2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0) / n
    else:
        scale = angle / (v if v > 0 else 1.0)  # angle / sin(angle/2) of the unit quaternion, times 1/n
    return x * scale, y * scale, z * scale


def rotation_from_thetau_values(x: float, y: float, z: float) -> list[list[float]]:
    """Rows of the rotation matrix of theta*u = (x, y, z) rad: the hot-path form of ``tu_to_T``'s rotation.

    Rodrigues' formula ``R = I + a [u]x + b [u]x^2`` on ``v = theta u`` with ``a = sin(theta)/theta`` and
    ``b = (1 - cos(theta))/theta^2`` (their Taylor series below 1e-4 rad), tested against ``cv2.Rodrigues``
    and scipy's ``Rotation.from_rotvec``. No checks.
    """
    t2 = x * x + y * y + z * z
    if t2 < 1e-8:
        a = 1.0 - t2 / 6.0
        b = 0.5 - t2 / 24.0
    else:
        theta = math.sqrt(t2)
        a = math.sin(theta) / theta
        b = (1.0 - math.cos(theta)) / t2
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    return [
        [1.0 - b * (yy + zz), b * xy - a * z, b * xz + a * y],
        [b * xy + a * z, 1.0 - b * (xx + zz), b * yz - a * x],
        [b * xz - a * y, b * yz + a * x, 1.0 - b * (xx + yy)],
    ]


#: ``|R R^T - I|`` up to which :func:`thetau` trusts a matrix as orthonormal (scipy's own threshold; above
#: it scipy first projects the matrix onto SO(3), and so does :func:`thetau`, through scipy).
_ORTHONORMAL_EXACT = 1e-12


def _rows_orthonormality_error(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> float:
    """``max |R R^T - I|`` entry-wise for the rows ``(r00, r01, r02)``, ... of R (pass R's columns for R^T R)."""
    return max(
        abs(r00 * r00 + r01 * r01 + r02 * r02 - 1.0),
        abs(r10 * r10 + r11 * r11 + r12 * r12 - 1.0),
        abs(r20 * r20 + r21 * r21 + r22 * r22 - 1.0),
        abs(r00 * r10 + r01 * r11 + r02 * r12),
        abs(r00 * r20 + r01 * r21 + r02 * r22),
        abs(r10 * r20 + r11 * r21 + r12 * r22),
    )


def _orthonormal_exact(
    r00: float, r01: float, r02: float, r10: float, r11: float, r12: float, r20: float, r21: float, r22: float
) -> bool:
    """``|R R^T - I| <= 1e-12`` entry-wise: where the closed forms agree with scipy without its projection."""
    return _rows_orthonormality_error(r00, r01, r02, r10, r11, r12, r20, r21, r22) <= _ORTHONORMAL_EXACT


def thetau(R_a_b: ArrayLike) -> FloatArray:
    """The rotation vector theta*u (rad) of a rotation matrix, with theta in [0, pi].

    At exactly theta = pi both u and -u describe the rotation; scipy's choice is kept (it is
    deterministic for a given matrix), so the error's norm is still pi and the law turns either way.
    Closed form (:func:`thetau_values`, tested against scipy's ``Rotation.as_rotvec``); a matrix that is
    not orthonormal to 1e-12 goes through scipy, which first projects it onto SO(3).
    """
    R = as_float_array(R_a_b, (3, 3), "rotation", TransformError)
    rows = R.ravel().tolist()
    if not _orthonormal_exact(*rows):
        return np.asarray(_rotation().from_matrix(R).as_rotvec(), dtype=np.float64)
    return np.array(thetau_values(*rows))


def thetau_many(R_a_b: ArrayLike) -> FloatArray:
    """The rotation vectors theta*u (K, 3) rad of K orthonormal rotation matrices (K, 3, 3), theta in [0, pi]:
    :func:`thetau_values` vectorised over a stack (the same formulas and branches, selected per row), for whole
    recorded trajectories. Trusted input (orthonormal to rounding; only the shape and finiteness are checked)."""
    R = as_float_array(R_a_b, (None, 3, 3), "rotations (K, 3, 3)", TransformError)
    r00, r01, r02 = R[:, 0, 0], R[:, 0, 1], R[:, 0, 2]
    r10, r11, r12 = R[:, 1, 0], R[:, 1, 1], R[:, 1, 2]
    r20, r21, r22 = R[:, 2, 0], R[:, 2, 1], R[:, 2, 2]
    tr = r00 + r11 + r22
    # quaternion_values' four cases; np.argmax takes the first of equal values: the order of its tests
    cases = np.stack(
        [
            np.stack([r21 - r12, r02 - r20, r10 - r01, 1.0 + tr], axis=1),
            np.stack([1.0 - tr + 2.0 * r00, r10 + r01, r20 + r02, r21 - r12], axis=1),
            np.stack([r10 + r01, 1.0 - tr + 2.0 * r11, r21 + r12, r02 - r20], axis=1),
            np.stack([r20 + r02, r21 + r12, 1.0 - tr + 2.0 * r22, r10 - r01], axis=1),
        ]
    )
    pick = np.argmax(np.stack([tr, r00, r11, r22], axis=1), axis=1)
    quat = cases[pick, np.arange(len(R))]
    x, y, z, w = quat.T
    flip = (w < 0) | ((w == 0) & ((x < 0) | ((x == 0) & ((y < 0) | ((y == 0) & (z < 0))))))
    quat = np.where(flip[:, None], -quat, quat)
    x, y, z, w = quat.T
    v = np.sqrt(x * x + y * y + z * z)
    n = np.sqrt(v * v + w * w)
    angle = 2.0 * np.arctan2(v, w)
    a2 = angle * angle
    scale = np.where(
        angle <= 1e-3, (2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0) / n, angle / np.where(v > 0, v, 1.0)
    )
    return quat[:, :3] * scale[:, None]


def T_to_tu(T_a_b: ArrayLike) -> FloatArray:
    """The 6-vector ``[t; theta*u]`` of ``T_a_b``: translation (m) then rotation vector (rad)."""
    T = check_transform(T_a_b)
    return np.concatenate([T[:3, 3], thetau(T[:3, :3])])


def tu_to_T(tu: ArrayLike) -> FloatArray:
    """Inverse of :func:`T_to_tu`."""
    v = as_float_array(tu, (6,), "[t; theta*u]", TransformError)
    return make_T(_rotation().from_rotvec(v[3:]).as_matrix(), v[:3])


def quaternion_xyzw(T_a_b: ArrayLike) -> FloatArray:
    """Unit quaternion (x, y, z, w) of the rotation of ``T_a_b``, as geometry_msgs/Quaternion orders it.

    scipy's ``Rotation.from_matrix(R).as_quat()`` in closed form (:func:`quaternion_values`, same branch
    and sign); a rotation block not orthonormal to 1e-12 goes through scipy, which projects it first.
    """
    T = check_transform(T_a_b)
    return np.array(quaternion_xyzw_rows(T[:3, :3].tolist()))


def quaternion_xyzw_rows(rows: list[list[float]]) -> tuple[float, float, float, float]:
    """:func:`quaternion_xyzw` of the rotation in the first three columns of the first three ``rows`` (Python
    floats, e.g. the kinematics' closed-form ``T_base_tool0`` rows), without the transform checks: for callers
    whose rotation is valid by construction."""
    r0, r1, r2 = rows[0], rows[1], rows[2]
    r = (r0[0], r0[1], r0[2], r1[0], r1[1], r1[2], r2[0], r2[1], r2[2])
    if not _orthonormal_exact(*r):
        x, y, z, w = _rotation().from_matrix(np.array(r).reshape(3, 3)).as_quat().tolist()
        return x, y, z, w
    x, y, z, w = quaternion_values(*r)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return x / n, y / n, z / n, w / n


def position_quaternion_xyzw(T_a_b: ArrayLike) -> tuple[list[float], list[float]]:
    """The translation (x, y, z) m and the unit quaternion (x, y, z, w) of ``T_a_b``, as Python floats: what a
    ``geometry_msgs/Pose`` holds (the quaternion of :func:`quaternion_xyzw`; the transform checked once)."""
    _, rows = check_transform_rows(T_a_b)
    return [rows[0][3], rows[1][3], rows[2][3]], list(quaternion_xyzw_rows(rows))


def _plain_floats(value: object, n: int) -> list[float] | None:
    """``value`` as a list if it is a list or tuple of ``n`` finite Python floats (what :func:`as_float_array`
    accepts as is), else None (then that check runs, with its error message)."""
    if type(value) in (list, tuple):
        items = list(value)  # type: ignore[call-overload]
        if len(items) == n and all(type(v) is float and math.isfinite(v) for v in items):
            return items
    return None


def T_from_position_quaternion(position: ArrayLike, quat_xyzw: ArrayLike) -> FloatArray:
    """``T_a_b`` from a position (3,) and a quaternion (x, y, z, w); the quaternion need not be unit.

    The rotation of the normalised quaternion in closed form (as scipy's ``Rotation.from_quat().as_matrix()``).
    """
    (r00, r01, r02, r10, r11, r12, r20, r21, r22), (tx, ty, tz) = _rotation_translation(position, quat_xyzw)
    return np.array(
        [
            [r00, r01, r02, tx],
            [r10, r11, r12, ty],
            [r20, r21, r22, tz],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


#: The top three rows of a rigid transform (its last row is 0 0 0 1), as Python floats.
Rows34 = tuple[tuple[float, float, float, float], tuple[float, float, float, float], tuple[float, float, float, float]]


def T_inverse_from_position_quaternion(position: ArrayLike, quat_xyzw: ArrayLike) -> FloatArray:
    """``T_b_a = inv(T_a_b)`` from the position (3,) and quaternion (x, y, z, w) of ``T_a_b``: ``[R^T, -R^T t]``
    with R that of :func:`T_from_position_quaternion` (the same checks), in closed form on floats."""
    return np.array([*T_inverse_rows_from_position_quaternion(position, quat_xyzw), (0.0, 0.0, 0.0, 1.0)])


def T_inverse_rows_from_position_quaternion(position: ArrayLike, quat_xyzw: ArrayLike) -> Rows34:
    """The top three rows of :func:`T_inverse_from_position_quaternion` (the same floats and checks), as Python
    floats: for a caller that goes on on floats (:func:`compose_rows`)."""
    (r00, r01, r02, r10, r11, r12, r20, r21, r22), (tx, ty, tz) = _rotation_translation(position, quat_xyzw)
    return (
        (r00, r10, r20, -(r00 * tx + r10 * ty + r20 * tz)),
        (r01, r11, r21, -(r01 * tx + r11 * ty + r21 * tz)),
        (r02, r12, r22, -(r02 * tx + r12 * ty + r22 * tz)),
    )


def compose_rows(A: Rows34, B: Rows34) -> Rows34:
    """The top three rows of ``A @ B`` for two rigid transforms given by theirs (as
    :func:`T_inverse_rows_from_position_quaternion` gives them), on Python floats: ``A @ B`` to rounding (a product
    of 4x4 arrays may sum in another order). Trusted inputs (no checks): the hot path of a node that has just
    checked its pose."""
    (b00, b01, b02, b03), (b10, b11, b12, b13), (b20, b21, b22, b23) = B
    (a00, a01, a02, a03), (a10, a11, a12, a13), (a20, a21, a22, a23) = A
    return (
        (a00 * b00 + a01 * b10 + a02 * b20, a00 * b01 + a01 * b11 + a02 * b21, a00 * b02 + a01 * b12 + a02 * b22,
         a00 * b03 + a01 * b13 + a02 * b23 + a03),
        (a10 * b00 + a11 * b10 + a12 * b20, a10 * b01 + a11 * b11 + a12 * b21, a10 * b02 + a11 * b12 + a12 * b22,
         a10 * b03 + a11 * b13 + a12 * b23 + a13),
        (a20 * b00 + a21 * b10 + a22 * b20, a20 * b01 + a21 * b11 + a22 * b21, a20 * b02 + a21 * b12 + a22 * b22,
         a20 * b03 + a21 * b13 + a22 * b23 + a23),
    )  # fmt: skip


def _rotation_translation(
    position: ArrayLike, quat_xyzw: ArrayLike
) -> tuple[tuple[float, float, float, float, float, float, float, float, float], tuple[float, float, float]]:
    """The rotation (row-major entries) of the normalised quaternion and the translation, checked (finite, the
    quaternion not zero), as Python floats."""
    q = _plain_floats(quat_xyzw, 4)  # message fields: checked without NumPy
    t = _plain_floats(position, 3)
    if q is None or t is None:
        q = as_float_array(quat_xyzw, (4,), "quaternion (x, y, z, w)", TransformError).tolist()
        t = as_float_array(position, (3,), "translation", TransformError).tolist()
    x, y, z, w = q
    tx, ty, tz = t
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not norm > 1e-9:
        raise TransformError(f"quaternion (x, y, z, w): expected a non-zero quaternion, got {[x, y, z, w]}")
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, w * x, w * y, w * z
    rotation = (
        1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
    )  # fmt: skip
    return rotation, (tx, ty, tz)


def project_to_so3(M: ArrayLike) -> FloatArray:
    """The rotation matrix nearest to M in the Frobenius norm (SVD, with det = +1)."""
    A = as_float_array(M, (3, 3), "matrix", TransformError)
    U, _, Vt = np.linalg.svd(A)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt))) or 1.0])
    return np.asarray(U @ D @ Vt, dtype=np.float64)


def check_transform(T_a_b: ArrayLike, name: str = "transform") -> FloatArray:
    """Return ``T_a_b`` as a float array after checking it is a finite rigid 4x4 transform.

    Last row ``[0, 0, 0, 1]`` (to ``np.allclose``'s default tolerances), ``|R^T R - I| <= ORTHONORMAL_TOL``
    and ``det R > 0``; evaluated on Python floats (a few microseconds: it runs on every estimate).
    """
    if type(T_a_b) is np.ndarray and T_a_b.shape == (4, 4) and T_a_b.dtype is FLOAT64 and _rigid_rows(T_a_b.tolist()):
        return T_a_b  # the hot path; any failure re-runs the full checks below for the message
    return _checked_transform(T_a_b, name)


def check_transform_rows(T_a_b: ArrayLike, name: str = "transform") -> tuple[FloatArray, list[list[float]]]:
    """:func:`check_transform` and the transform's four rows as Python floats (for callers that go on with them)."""
    if type(T_a_b) is np.ndarray and T_a_b.shape == (4, 4) and T_a_b.dtype is FLOAT64:
        rows: list[list[float]] = T_a_b.tolist()
        if _rigid_rows(rows):
            return T_a_b, rows
    T = _checked_transform(T_a_b, name)
    return T, T.tolist()


def _rigid_rows(rows: list[list[float]]) -> bool:
    """The hot path of :func:`check_transform`: every test on the 16 floats of a float64 (4, 4) array's rows (the
    last row exactly ``[0, 0, 0, 1]``; False sends the caller to the full checks and their message)."""
    (r00, r01, r02, x), (r10, r11, r12, y), (r20, r21, r22, z), (a, b, c, d) = rows
    return (
        a == 0.0 and b == 0.0 and c == 0.0 and d == 1.0
        and math.isfinite(x + y + z)
        and _rows_orthonormality_error(r00, r10, r20, r01, r11, r21, r02, r12, r22) <= ORTHONORMAL_TOL
        and r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20) >= 0
    )  # fmt: skip


def _checked_transform(T_a_b: ArrayLike, name: str) -> FloatArray:
    """The full checks of :func:`check_transform`, with the message of the first that fails."""
    T = as_float_array(T_a_b, (4, 4), name, TransformError)
    (r00, r01, r02, _), (r10, r11, r12, _), (r20, r21, r22, _), last = T.tolist()
    if not all(abs(a - b) <= 1e-8 + 1e-5 * abs(b) for a, b in zip(last, (0.0, 0.0, 0.0, 1.0), strict=True)):
        raise TransformError(f"{name}: expected last row [0, 0, 0, 1], got {last}")
    err = _rows_orthonormality_error(r00, r10, r20, r01, r11, r21, r02, r12, r22)  # the columns: R^T R
    det = r00 * (r11 * r22 - r12 * r21) - r01 * (r10 * r22 - r12 * r20) + r02 * (r10 * r21 - r11 * r20)
    if err > ORTHONORMAL_TOL or det < 0:
        raise TransformError(
            f"{name}: expected an orthonormal rotation block with det +1, got |R^T R - I| = {err:.2e}, "
            f"det = {det:.6f}"
        )
    return T


# -- closed forms for hot paths (trusted input, tested against scipy / OpenCV) ----------------------------


def skew(w: FloatArray) -> FloatArray:
    """``[w]x`` (3,3), so that ``[w]x v = w x v``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def rotvec_to_matrix(w: FloatArray) -> FloatArray:
    """Rodrigues' formula ``exp([w]x)`` (3,3) for a rotation vector w = theta*u (rad), on floats."""
    x, y, z = np.asarray(w, dtype=np.float64).tolist()
    return np.array(rotation_from_thetau_values(x, y, z))


def rotation_zyx_rows(
    phi: float, alpha: float, psi: float
) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """The rows of ``R = Rz(phi) Ry(alpha) Rx(psi)`` of eq. (1) as plain floats: the one closed form.

    Hot paths (the EKF's measurement model and pose output) multiply these floats directly instead of
    building a (3,3) array; :func:`rotation_zyx` is the array form. Tested against scipy's ``from_euler("ZYX")``.
    """
    cf, sf = math.cos(phi), math.sin(phi)
    ca, sa = math.cos(alpha), math.sin(alpha)
    cp, sp = math.cos(psi), math.sin(psi)
    return (
        (cf * ca, cf * sa * sp - sf * cp, cf * sa * cp + sf * sp),
        (sf * ca, sf * sa * sp + cf * cp, sf * sa * cp - cf * sp),
        (-sa, ca * sp, ca * cp),
    )


def rotation_zyx(phi: float, alpha: float, psi: float) -> FloatArray:
    """``R = Rz(phi) Ry(alpha) Rx(psi)`` of eq. (1) in closed form (same as scipy's ``from_euler("ZYX")``)."""
    return np.array(rotation_zyx_rows(phi, alpha, psi))


def euler_zyx(R: FloatArray) -> tuple[float, float, float]:
    """``(phi, alpha, psi)`` rad of a rotation matrix, the inverse of :func:`rotation_zyx` (alpha in [-pi/2, pi/2])."""
    sa = -float(R[2, 0])
    alpha = math.asin(max(-1.0, min(1.0, sa)))
    phi = math.atan2(float(R[1, 0]), float(R[0, 0]))
    psi = math.atan2(float(R[2, 1]), float(R[2, 2]))
    return phi, alpha, psi


def euler_rate_matrix(phi: float, alpha: float) -> FloatArray:
    """E (3,3) with ``w = E [dphi, dalpha, dpsi]``: the angular velocity in the parent frame of ZYX angle rates.

    ``dR/dphi = [z]x R``, ``dR/dalpha = [Rz(phi) y]x R``, ``dR/dpsi = [Rz(phi) Ry(alpha) x]x R``, so the
    columns are ``z``, ``Rz y`` and ``Rz Ry x``; E is singular at alpha = +-pi/2 (gimbal lock).
    """
    cf, sf = math.cos(phi), math.sin(phi)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array([[0.0, -sf, cf * ca], [0.0, cf, sf * ca], [1.0, 0.0, -sa]])


def euler_rate_matrix_inverse(phi: float, alpha: float) -> FloatArray:
    """``E^-1`` (3,3) of :func:`euler_rate_matrix`: ZYX angle rates from the angular velocity.

    ``dalpha = -sin(phi) w_x + cos(phi) w_y``, ``dpsi = (cos(phi) w_x + sin(phi) w_y) / cos(alpha)`` and
    ``dphi = w_z + sin(alpha) dpsi``: infinite at alpha = +-pi/2 (gimbal lock).
    """
    cf, sf = math.cos(phi), math.sin(phi)
    ca, sa = math.cos(alpha), math.sin(alpha)
    inv_ca = 1.0 / ca if ca != 0.0 else math.inf
    return np.array([[sa * cf * inv_ca, sa * sf * inv_ca, 1.0], [-sf, cf, 0.0], [cf * inv_ca, sf * inv_ca, 0.0]])


def euler_rate_matrix_derivative(theta: ArrayLike, rate: ArrayLike) -> FloatArray:
    """``d(E(theta) rate)/dtheta`` (3,3) for ``theta = (phi, alpha, psi)`` (E does not depend on psi)."""
    t = np.asarray(theta, dtype=np.float64)
    r = np.asarray(rate, dtype=np.float64)
    phi, alpha, v1, v2 = float(t[0]), float(t[1]), float(r[1]), float(r[2])
    cf, sf = math.cos(phi), math.sin(phi)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return np.array(
        [
            [-cf * v1 - sf * ca * v2, -cf * sa * v2, 0.0],
            [-sf * v1 + cf * ca * v2, -sf * sa * v2, 0.0],
            [0.0, -ca * v2, 0.0],
        ]
    )


def rotation_angle_between(R_a: FloatArray, R_b: FloatArray) -> float:
    """The angle (rad, in [0, pi]) of ``R_a R_b^T``: the geodesic distance between two rotations.

    ``theta = 2 asin(|R_a - R_b|_F / sqrt 8)``, accurate for tiny angles (where ``acos`` of the trace
    loses half the digits).
    """
    d = float(np.linalg.norm(R_a - R_b)) / math.sqrt(8.0)
    return 2.0 * math.asin(min(1.0, d))


def wrap_angle(a: FloatArray | float) -> FloatArray | float:
    """Angles wrapped into [-pi, pi)."""
    return (
        (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi
        if isinstance(a, np.ndarray)
        else (a + math.pi) % (2.0 * math.pi) - math.pi
    )
