"""POSIT, DeMenthon & Davis' pose from orthography and scaling with iterations: the paper's eqs. (8)-(14).

With normalised image coordinates ``x_j = (u_j - u0)/fx``, ``y_j = (v_j - v0)/fy`` and the pose
``P_c = R P_o + t`` whose rotation rows are ``i, j, k`` (eq. (8)), perspective projection is exactly

    P_j . I + x0 = x_j (1 + eps_j),   P_j . J + y0 = y_j (1 + eps_j),   eps_j = P_j . k / Z0    (10)-(12)

with ``I = i / Z0``, ``J = j / Z0``, ``(x0, y0) = (t_x, t_y) / Z0`` and ``Z0 = t_z`` the depth of the object
origin. With ``eps = 0`` these are the scaled orthographic projection (SOP, eq. (3)). Each iteration solves
the two linear least-squares problems for ``[I; x0]`` and ``[J; y0]`` (4 unknowns each, so 4 or more
non-coplanar points), takes the scales ``S1 = |I|``, ``S2 = |J|`` (eq. (13)), ``i = I/S1``, ``j = J/S2``,
``k = i x j`` (eq. (14)), ``Z0 = 1/S`` with ``S = (S1 + S2)/2`` (f = 1 in normalised coordinates) and the
translation ``t = Z0 [x0, y0, 1]`` (eq. (9)), then recomputes ``eps``; it stops when
``max_j |eps_j(n) - eps_j(n-1)| < tolerance``. The rotation ``[i; j; k]`` is finally projected onto SO(3).

The one liberty taken with the paper: the image ``(x0, y0)`` of the reference point (the object origin)
is solved for, as a fourth unknown, instead of being measured; so the reference point need not be a
visible feature (the cube's origin is its centre). With exact features the fixed point is the exact pose.

The iteration is a fixed-point map ``w -> F(w)`` on ``w = k / Z0`` (``eps = P_o w``); with
``accelerate=True`` (default) each new ``w`` mixes the last two updates (Anderson acceleration, depth 1):
the same fixed point and the same stop test, in about 40 % fewer iterations (the plain iteration
converges slowly, oscillating, for objects near the edge of the field of view). ``accelerate=False``
is the paper's plain iteration.

Implementation note (speed): ``[I; x0] = B (x (1 + eps))`` with ``B`` the pseudo-inverse of ``[P_o 1]``
and ``eps = P_o w`` (``w = k / Z0``), so each iteration is ``c + M w`` with the (8,3) matrix
``M = [B diag(x) P_o; B diag(y) P_o]`` fixed per image: the loop works on 3-vectors only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crs_robot_sim.validation import FloatArray
from crs_vision_sim.camera import PinholeCamera

from .errors import BehindCameraError, ConvergenceError, DegenerateConfigurationError, EstimationError
from .geometry import check_not_coplanar, make_transform, orthonormal_rows, prepare

#: Default stop test on ``max |eps(n) - eps(n-1)|`` (dimensionless) and the iteration cap.
POSIT_TOLERANCE = 1e-9
POSIT_MAX_ITERATIONS = 200


@dataclass(frozen=True)
class PositResult:
    """What POSIT found: the pose, how many iterations it took and how well it reprojects."""

    T_camera_object: FloatArray  # (4,4)
    iterations: int  # eps updates performed (the SOP solve with eps = 0 is iteration 1)
    eps_change: float  # max |eps(n) - eps(n-1)| at the last iteration
    reprojection_rms: float  # px, of the returned pose over the usable points
    n_points: int  # usable points
    converged: bool


_OBJECT_MATRICES: dict[bytes, FloatArray] = {}
_CACHE_SIZE = 256


def _object_matrix(P: FloatArray, mask: NDArray[np.bool_]) -> FloatArray:
    """``B = ([P 1]^T [P 1])^-1 [P 1]^T`` (4, M) for the visible points, after the coplanarity check.

    DeMenthon & Davis precompute this "object matrix" once per object; here it is cached per set of
    visible points (keyed by the points' bytes, so a different model never reuses a stale matrix).
    """
    key = P.tobytes() + mask.tobytes()
    cached = _OBJECT_MATRICES.get(key)
    if cached is None:
        check_not_coplanar(P, "posit")
        A = np.empty((len(P), 4))
        A[:, :3] = P
        A[:, 3] = 1.0
        cached = np.asarray(np.linalg.solve(A.T @ A, A.T), dtype=np.float64)
        if len(_OBJECT_MATRICES) >= _CACHE_SIZE:
            _OBJECT_MATRICES.pop(next(iter(_OBJECT_MATRICES)))
        _OBJECT_MATRICES[key] = cached
    return cached


def posit_solve(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: PinholeCamera,
    *,
    tolerance: float = POSIT_TOLERANCE,
    max_iterations: int = POSIT_MAX_ITERATIONS,
    accelerate: bool = True,
    raise_on_failure: bool = True,
) -> PositResult:
    """POSIT (eqs. (8)-(14)) on the usable image points: ``T_camera_object`` and its diagnostics.

    Needs 4 or more visible, non-coplanar points (NaN rows are skipped). Raises
    :class:`NotEnoughPointsError`, :class:`DegenerateConfigurationError`, :class:`BehindCameraError`
    (a point at z <= 0 in the result), or :class:`ConvergenceError` when the eps change is still above
    ``tolerance`` after ``max_iterations`` (with ``raise_on_failure=False`` a non-converged result is
    returned with ``converged=False`` instead; the other errors are always raised).
    """
    if not (tolerance > 0 and math.isfinite(tolerance)):
        raise EstimationError(f"posit tolerance: expected a finite value > 0, got {tolerance}")
    if int(max_iterations) < 1:
        raise EstimationError(f"posit max_iterations: expected >= 1, got {max_iterations}")
    P, uv, mask = prepare(object_points, image_points, 4, "posit")
    n = len(P)
    u0, v0 = camera.principal_point
    fx, fy = camera.fx, camera.fy
    xy = (uv - (u0, v0)) / (fx, fy)  # normalised image coordinates (x_j, y_j)
    B = _object_matrix(P, mask)  # (4, n) pseudo-inverse of [P 1], DeMenthon's precomputed object matrix
    c = (B @ xy).T.reshape(8)  # [I; x0; J; y0] of the SOP solve (eps = 0)
    M = np.concatenate([B @ (xy[:, :1] * P), B @ (xy[:, 1:] * P)])  # (8, 3): [I; x0; J; y0] = c + M w
    sol = c.tolist()
    w0 = w1 = w2 = 0.0  # w = k / Z0 that went into this solve, eps = P w (eps(0) = 0)
    prev: tuple[float, float, float, float, float, float] | None = None  # last (F(w), F(w) - w) for acceleration
    change = math.inf
    iterations = 0
    converged = False
    while True:
        iterations += 1
        Ix, Iy, Iz, _, Jx, Jy, Jz, _ = sol
        s1 = math.sqrt(Ix * Ix + Iy * Iy + Iz * Iz)
        s2 = math.sqrt(Jx * Jx + Jy * Jy + Jz * Jz)
        if not (s1 > 0 and s2 > 0 and math.isfinite(s1 + s2)):
            raise DegenerateConfigurationError(f"posit: the SOP solve gave a zero scale (S1 = {s1}, S2 = {s2})")
        ix, iy, iz = Ix / s1, Iy / s1, Iz / s1
        jx, jy, jz = Jx / s2, Jy / s2, Jz / s2
        kx, ky, kz = iy * jz - iz * jy, iz * jx - ix * jz, ix * jy - iy * jx
        nk = math.sqrt(kx * kx + ky * ky + kz * kz)
        if not nk > 1e-9:
            raise DegenerateConfigurationError("posit: i and j came out parallel (degenerate image)")
        h = 0.5 * (s1 + s2) / nk  # eps_j = P_j . k / Z0 with 1/Z0 = S = (S1 + S2)/2 (eqs. (12)-(13))
        f0, f1, f2 = kx * h, ky * h, kz * h  # F(w): the w of the new eps
        g0, g1, g2 = f0 - w0, f1 - w1, f2 - w2
        change = float(np.abs(P @ (g0, g1, g2)).max())  # max_j |eps_j(n) - eps_j(n-1)|
        if change < tolerance:
            converged = True
            break
        if iterations >= max_iterations:
            break
        if accelerate and prev is not None:
            # Anderson mixing of the last two eps updates (type II, depth 1): same fixed point, fewer iterations
            pf0, pf1, pf2, pg0, pg1, pg2 = prev
            d0, d1, d2 = g0 - pg0, g1 - pg1, g2 - pg2
            dd = d0 * d0 + d1 * d1 + d2 * d2
            gamma = (g0 * d0 + g1 * d1 + g2 * d2) / dd if dd > 0 else 0.0
            w0, w1, w2 = f0 - gamma * (f0 - pf0), f1 - gamma * (f1 - pf1), f2 - gamma * (f2 - pf2)
        else:
            w0, w1, w2 = f0, f1, f2
        prev = (f0, f1, f2, g0, g1, g2)
        sol = (c + M @ (w0, w1, w2)).tolist()
    if not converged and raise_on_failure:
        raise ConvergenceError(
            f"posit: expected max|eps(n) - eps(n-1)| < {tolerance:g} within {max_iterations} iterations, "
            f"got {change:.3g} after {iterations}"
        )
    # The pose of the last linear solve: the one whose eps changed by less than the tolerance.
    x0, y0 = sol[3], sol[7]
    z0 = 2.0 / (s1 + s2)
    R = orthonormal_rows((ix, iy, iz), (jx, jy, jz))
    t = np.array([x0 * z0, y0 * z0, z0])
    P_c = P @ R.T + t
    if (P_c[:, 2] <= camera.min_depth).any():
        raise BehindCameraError(
            f"posit: expected every object point in front of the camera in the solved pose, got depths "
            f"{np.round(P_c[:, 2], 4).tolist()} m"
        )
    r = (P_c[:, :2] / P_c[:, 2:] - xy) * (fx, fy)
    rms = math.sqrt(float(np.einsum("ij,ij->", r, r)) / n)
    return PositResult(make_transform(R, t), iterations, change, rms, n, converged)


def posit(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: PinholeCamera,
    *,
    tolerance: float = POSIT_TOLERANCE,
    max_iterations: int = POSIT_MAX_ITERATIONS,
) -> FloatArray:
    """``T_camera_object`` (4,4) by POSIT; see :func:`posit_solve` for the method, the errors and diagnostics."""
    return posit_solve(
        object_points, image_points, camera, tolerance=tolerance, max_iterations=max_iterations
    ).T_camera_object
