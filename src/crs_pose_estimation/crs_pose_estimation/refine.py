"""Refined POSIT: POSIT's pose as the start of Gauss-Newton / Levenberg-Marquardt on the reprojection error.

The cost is ``sum_j |uv_j - pi(R P_j + t)|^2`` (px^2), the negative log-likelihood of the pose under
independent Gaussian pixel noise, so its minimiser is the maximum-likelihood pose (as ViSP's
``DEMENTHON_VIRTUAL_VS``). Steps are taken in ``d = [dt; dw]`` (left perturbation in the camera frame,
see :mod:`.geometry`): ``(J^T J + lambda diag(J^T J)) d = -J^T r``, ``R <- exp([dw]x) R``, ``t <- t + dt``.
Pure Gauss-Newton (lambda = 0) first; lambda grows only when a step would raise the cost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypedDict, Unpack

import numpy as np
from numpy.typing import ArrayLike

from crs_common.se3 import make_T, rotvec_to_matrix
from crs_common.validation import FloatArray
from crs_vision_sim.camera import PinholeCamera

from .errors import BehindCameraError, ConvergenceError, EstimationError
from .geometry import pose_jacobian, prepare
from .posit import POSIT_MAX_ITERATIONS, POSIT_TOLERANCE, posit_solve

#: Stop when a step moves the pose by less than this (m and rad) or lowers the cost by less than 1e-14 of
#: itself (a large-residual fit, e.g. with an outlier, converges only linearly); fail after the cap.
REFINE_STEP_TOLERANCE = 1e-10
REFINE_MAX_ITERATIONS = 20


@dataclass(frozen=True)
class RefinementResult:
    """The refined pose and its diagnostics."""

    T_camera_object: FloatArray  # (4,4)
    iterations: int  # Gauss-Newton / LM steps taken (not counting the start's own iterations)
    reprojection_rms: float  # px, at the returned pose
    initial_rms: float  # px, at the start pose
    n_points: int
    start_iterations: int = 0  # iterations of the start solve (POSIT) when known


def _residual(
    R: FloatArray, t: FloatArray, P: FloatArray, uv: FloatArray, camera: PinholeCamera
) -> tuple[FloatArray, FloatArray]:
    P_c = P @ R.T + t
    u0, v0 = camera.principal_point
    r = np.empty((len(P), 2))
    r[:, 0] = u0 + camera.fx * P_c[:, 0] / P_c[:, 2] - uv[:, 0]
    r[:, 1] = v0 + camera.fy * P_c[:, 1] / P_c[:, 2] - uv[:, 1]
    return r.reshape(-1), P_c


def refine_pose(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: PinholeCamera,
    T_camera_object: ArrayLike,
    *,
    max_iterations: int = REFINE_MAX_ITERATIONS,
    step_tolerance: float = REFINE_STEP_TOLERANCE,
) -> RefinementResult:
    """Minimise the reprojection error from ``T_camera_object``; see the module docstring.

    Needs 3 or more usable points (6 equations for 6 unknowns; 4 or more for a unique pose). Raises
    :class:`ConvergenceError` when the step is still above ``step_tolerance`` after ``max_iterations``
    and :class:`BehindCameraError` when the start or the result has points at z <= 0.
    """
    P, uv, _ = prepare(object_points, image_points, 3, "refinement")
    T0 = np.asarray(T_camera_object, dtype=np.float64)
    if T0.shape != (4, 4) or not np.isfinite(T0).all():
        raise EstimationError(f"refinement start T_camera_object: expected a finite (4, 4) transform, got {T0.shape}")
    R, t = T0[:3, :3].copy(), T0[:3, 3].copy()
    r, P_c = _residual(R, t, P, uv, camera)
    if (P_c[:, 2] <= camera.min_depth).any():
        raise BehindCameraError("refinement: expected the start pose to put every point in front of the camera")
    cost = float(r @ r)
    initial_rms = math.sqrt(cost / len(P))
    lam = 0.0
    iterations = 0
    converged = False
    while iterations < max_iterations:
        iterations += 1
        J = pose_jacobian(P_c, camera, t=t)
        H = J.T @ J
        g = J.T @ r
        while True:
            Hd = H + lam * np.diag(np.diag(H)) if lam > 0 else H
            try:
                d = np.asarray(-np.linalg.solve(Hd, g), dtype=np.float64)
            except np.linalg.LinAlgError as exc:
                raise EstimationError("refinement: singular normal equations (points do not fix the pose)") from exc
            R_new = rotvec_to_matrix(d[3:]) @ R
            t_new = t + d[:3]
            r_new, P_c_new = _residual(R_new, t_new, P, uv, camera)
            cost_new = float(r_new @ r_new)
            if (P_c_new[:, 2] > camera.min_depth).all() and cost_new <= cost * (1.0 + 1e-12) + 1e-24:
                break
            lam = max(1e-3, 10.0 * lam)
            if lam > 1e8:
                d = np.zeros(6)
                R_new, t_new, r_new, P_c_new, cost_new = R, t, r, P_c, cost
                break
        decrease = cost - cost_new
        R, t, r, P_c, cost = R_new, t_new, r_new, P_c_new, cost_new
        lam = lam / 10.0 if lam > 1e-3 else 0.0
        if float(np.abs(d).max()) < step_tolerance or 0.0 <= decrease <= 1e-14 * cost:
            converged = True
            break
    if not converged:
        raise ConvergenceError(
            f"refinement: expected a step below {step_tolerance:g} within {max_iterations} iterations, "
            f"got {float(np.abs(d).max()):.3g}"
        )
    U, _, Vt = np.linalg.svd(R)  # remove round-off drift of the repeated products
    R = U @ Vt
    if (P_c[:, 2] <= camera.min_depth).any():
        raise BehindCameraError("refinement: expected every point in front of the camera in the result")
    return RefinementResult(make_T(R, t, check=False), iterations, math.sqrt(cost / len(P)), initial_rms, len(P))


class PositRefinedOptions(TypedDict, total=False):
    """The keyword options of :func:`posit_refined_solve` (POSIT's tolerance and iterations, refinement's)."""

    tolerance: float
    max_iterations: int
    refine_iterations: int


def posit_refined_solve(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: PinholeCamera,
    *,
    tolerance: float = POSIT_TOLERANCE,
    max_iterations: int = POSIT_MAX_ITERATIONS,
    refine_iterations: int = REFINE_MAX_ITERATIONS,
) -> RefinementResult:
    """POSIT (:func:`.posit.posit_solve`) then :func:`refine_pose`; errors as both."""
    start = posit_solve(object_points, image_points, camera, tolerance=tolerance, max_iterations=max_iterations)
    res = refine_pose(object_points, image_points, camera, start.T_camera_object, max_iterations=refine_iterations)
    return RefinementResult(
        res.T_camera_object, res.iterations, res.reprojection_rms, res.initial_rms, res.n_points, start.iterations
    )


def posit_refined(
    object_points: ArrayLike, image_points: ArrayLike, camera: PinholeCamera, **options: Unpack[PositRefinedOptions]
) -> FloatArray:
    """``T_camera_object`` (4,4): the maximum-likelihood pose, started from POSIT.

    ``options``: those of :func:`posit_refined_solve`, which this calls.
    """
    return posit_refined_solve(object_points, image_points, camera, **options).T_camera_object
