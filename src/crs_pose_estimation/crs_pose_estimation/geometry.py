"""Shared geometry of the estimators: input checks, the perspective projection of eq. (2) and its Jacobian.

Frames: object points ``P_o`` (N,3) m in the ``object`` frame; ``T_camera_object`` maps them into
``camera_optical_frame``: ``P_c = R P_o + t``. Pixels ``(u, v) = (u0 + fx X/Z, v0 + fy Y/Z)``.

Pose perturbations are taken on the left, in the camera frame: ``R(d) = exp([dw]x) R``, ``t(d) = t + dt``
with ``d = [dt; dw]`` (m, rad). This is the parametrisation of the refinement and of the Cramér-Rao bound;
the rotation error of an estimate is then the angle ``|log(R_est R_true^T)|`` = ``|dw|``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crs_common.validation import FloatArray
from crs_vision_sim.camera import PinholeCamera

from .errors import DegenerateConfigurationError, EstimationError, NotEnoughPointsError

#: Smallest ratio sigma_min / sigma_max of the centred object points accepted as "not coplanar".
COPLANARITY_TOLERANCE = 1e-3


def _numeric(value: ArrayLike, what: str, shape: str) -> FloatArray:
    """``value`` as a float64 array; a non-numeric one raises :class:`EstimationError` naming ``what``."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise EstimationError(f"{what}: expected a numeric array of shape {shape}, got {value!r:.80}") from exc


def check_object_points(object_points: ArrayLike) -> FloatArray:
    """The object model (N,3) m as a float array; finite values and N >= 1 required."""
    P = _numeric(object_points, "object points", "(N, 3)")
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 1:
        raise EstimationError(f"object points: expected shape (N, 3) m, got {P.shape}")
    if not np.isfinite(P).all():
        raise EstimationError("object points: expected finite values, got NaN or infinity")
    return P


def usable_mask(image_points: ArrayLike, n_points: int) -> tuple[FloatArray, NDArray[np.bool_]]:
    """Check image points (n_points, 2) px and return them with the mask of usable (finite) rows.

    A row is "not visible" when both coordinates are NaN; infinity anywhere, or a row with exactly one
    NaN coordinate, is malformed input and raises :class:`EstimationError`.
    """
    uv = _numeric(image_points, "image points", f"({n_points}, 2) px")
    if uv.shape != (n_points, 2):
        raise EstimationError(
            f"image points: expected shape ({n_points}, 2) px (one row per object point), got {uv.shape}"
        )
    finite = np.isfinite(uv)
    if finite.all():
        return uv, finite[:, 0]
    nan = np.isnan(uv)
    if np.isinf(uv).any():
        rows = np.flatnonzero(np.isinf(uv).any(axis=1))
        raise EstimationError(
            f"image points: expected finite pixels or NaN rows, got infinity in row(s) {rows.tolist()}"
        )
    half = nan[:, 0] != nan[:, 1]
    if half.any():
        raise EstimationError(
            "image points: expected each row either fully finite or fully NaN (not visible), got one NaN "
            f"coordinate in row(s) {np.flatnonzero(half).tolist()}"
        )
    return uv, ~nan[:, 0]


def prepare(
    object_points: ArrayLike, image_points: ArrayLike, min_points: int, estimator: str
) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Validated ``(P_o usable (M,3), uv usable (M,2), mask (N,))``; raises when M < ``min_points``."""
    P = check_object_points(object_points)
    uv, mask = usable_mask(image_points, len(P))
    n = int(np.count_nonzero(mask))
    if n < min_points:
        raise NotEnoughPointsError(min_points, n, estimator)
    if n == len(P):
        return P, uv, mask
    return P[mask], uv[mask], mask


def check_not_coplanar(P_o: FloatArray, estimator: str, tolerance: float = COPLANARITY_TOLERANCE) -> None:
    """Raise :class:`DegenerateConfigurationError` unless the points span 3-D space.

    The test is ``sigma_3 / sigma_1 >= tolerance`` for the singular values of the centred points
    (eigenvalues of their 3x3 scatter matrix, in closed form).
    """
    Pc = P_o - P_o.mean(axis=0)
    ev = sym3_eigvals(Pc.T @ Pc)
    ratio = math.sqrt(max(ev[0], 0.0) / ev[2]) if ev[2] > 0 else 0.0
    if ratio < tolerance:
        raise DegenerateConfigurationError(
            f"{estimator}: expected non-coplanar visible object points (sigma_min/sigma_max >= {tolerance:g}), "
            f"got {ratio:.3g} for {len(P_o)} points"
        )


def sym3_eigvals(S: FloatArray) -> tuple[float, float, float]:
    """Eigenvalues (ascending) of a symmetric 3x3 matrix by the trigonometric (Smith 1961) formula."""
    a, b, c, d, e, f = (float(S[0, 0]), float(S[1, 1]), float(S[2, 2]), float(S[0, 1]), float(S[0, 2]), float(S[1, 2]))
    p1 = d * d + e * e + f * f
    q = (a + b + c) / 3.0
    p2 = (a - q) ** 2 + (b - q) ** 2 + (c - q) ** 2 + 2.0 * p1
    if p2 <= 1e-300:
        return q, q, q
    p = math.sqrt(p2 / 6.0)
    a1, b1, c1 = (a - q) / p, (b - q) / p, (c - q) / p
    r = 0.5 * (
        a1 * (b1 * c1 - f * f / (p * p))
        - d / p * (d / p * c1 - f * e / (p * p))
        + e / p * (d * f / (p * p) - b1 * e / p)
    )
    r = max(-1.0, min(1.0, r))
    phi = math.acos(r) / 3.0
    l3 = q + 2.0 * p * math.cos(phi)
    l1 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return l1, 3.0 * q - l1 - l3, l3


def project_pixels(
    R: FloatArray, t: FloatArray, P_o: FloatArray, camera: PinholeCamera
) -> tuple[FloatArray, FloatArray]:
    """Pixels (M,2) of ``P_c = R P_o + t`` by eq. (2), and the camera-frame points (M,3); no depth check."""
    P_c = P_o @ R.T + t
    u0, v0 = camera.principal_point
    inv_z = 1.0 / P_c[:, 2]
    uv = np.empty((len(P_c), 2))
    uv[:, 0] = u0 + camera.fx * P_c[:, 0] * inv_z
    uv[:, 1] = v0 + camera.fy * P_c[:, 1] * inv_z
    return uv, P_c


def pose_jacobian(
    P_c: FloatArray, camera: PinholeCamera, R: FloatArray | None = None, t: FloatArray | None = None
) -> FloatArray:
    """Jacobian (2M,6) of the pixels ``[u_1, v_1, u_2, ...]`` w.r.t. ``d = [dt; dw]`` (left, camera frame).

    ``du/dP_c = fx [1/Z, 0, -X/Z^2]``, ``dv/dP_c = fy [0, 1/Z, -Y/Z^2]``, ``dP_c/ddt = I`` and
    ``dP_c/ddw = -[R P_o]x = -[P_c - t]x``. ``P_c`` are the camera-frame points; pass ``t`` (3,) to
    get the rotation columns about the camera origin (``R`` is unused and kept for symmetry).
    """
    X, Y, Z = P_c[:, 0], P_c[:, 1], P_c[:, 2]
    inv_z = 1.0 / Z
    fx, fy = camera.fx, camera.fy
    q = P_c if t is None else P_c - t  # rotated object points R P_o
    qx, qy, qz = q[:, 0], q[:, 1], q[:, 2]
    # dp/d(dw) = -[q]x = [[0, qz, -qy], [-qz, 0, qx], [qy, -qx, 0]]
    a = fx * inv_z
    b = -fx * X * inv_z * inv_z
    c = fy * inv_z
    d = -fy * Y * inv_z * inv_z
    J = np.empty((len(P_c), 2, 6))
    J[:, 0, 0] = a
    J[:, 0, 1] = 0.0
    J[:, 0, 2] = b
    J[:, 0, 3] = b * qy
    J[:, 0, 4] = a * qz - b * qx
    J[:, 0, 5] = -a * qy
    J[:, 1, 0] = 0.0
    J[:, 1, 1] = c
    J[:, 1, 2] = d
    J[:, 1, 3] = -c * qz + d * qy
    J[:, 1, 4] = -d * qx
    J[:, 1, 5] = c * qx
    return J.reshape(-1, 6)


def orthonormal_rows(i: tuple[float, float, float], j: tuple[float, float, float]) -> FloatArray:
    """The rotation nearest (Frobenius) to ``[i; j; i x j]`` for two unit, non-parallel rows i and j.

    The nearest orthonormal pair is symmetric about the bisector: with ``m = (i + j)/|i + j|`` and
    ``d = (i - j)/|i - j|``, ``i' = (m + d)/sqrt 2``, ``j' = (m - d)/sqrt 2``, ``k' = i' x j'``; it equals the
    SVD projection of :func:`crs_common.se3.project_to_so3` (the third row is already orthogonal to the first two).
    """
    return np.array(orthonormal_rows_flat(*i, *j)).reshape(3, 3)


def orthonormal_rows_flat(
    ix: float, iy: float, iz: float, jx: float, jy: float, jz: float
) -> tuple[float, float, float, float, float, float, float, float, float]:
    """:func:`orthonormal_rows` of the rows ``i = (ix, iy, iz)``, ``j = (jx, jy, jz)`` as nine floats, row by row
    (for callers that go on in plain floats)."""
    mx, my, mz = ix + jx, iy + jy, iz + jz
    dx, dy, dz = ix - jx, iy - jy, iz - jz
    cm = 1.0 / math.sqrt(2.0 * (mx * mx + my * my + mz * mz))  # (m / |m|) / sqrt 2
    cd = 1.0 / math.sqrt(2.0 * (dx * dx + dy * dy + dz * dz))
    mx, my, mz, dx, dy, dz = mx * cm, my * cm, mz * cm, dx * cd, dy * cd, dz * cd
    ax, ay, az = mx + dx, my + dy, mz + dz
    bx, by, bz = mx - dx, my - dy, mz - dz
    return ax, ay, az, bx, by, bz, ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
