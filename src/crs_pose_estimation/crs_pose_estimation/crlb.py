"""The Cramér-Rao lower bound of the pose given the points, the camera and the pixel noise.

With independent Gaussian pixel noise of standard deviation sigma (px) on u and v, the Fisher information
of the pose is ``F = J^T J / sigma^2``, J (2N,6) the Jacobian of the pixels of the visible points w.r.t.
``d = [dt; dw]`` (translation of the object in the camera frame, m, and a rotation vector, rad, applied on
the left in the camera frame: ``R = exp([dw]x) R_true``). Any unbiased estimator has covariance
``>= F^-1`` (6,6) in that parametrisation; so its translation RMSE is at least ``sqrt(trace F^-1[:3,:3])``
m and its rotation-angle RMSE (the angle of ``R_est R_true^T``) at least ``sqrt(trace F^-1[3:,3:])`` rad.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from crs_common.validation import FloatArray
from crs_vision_sim.camera import PinholeCamera

from .errors import BehindCameraError, DegenerateConfigurationError, EstimationError, NotEnoughPointsError
from .geometry import check_object_points, pose_jacobian


def cramer_rao_bound(
    T_camera_object: ArrayLike,
    object_points: ArrayLike,
    camera: PinholeCamera,
    sigma_px: float,
    visible: ArrayLike | None = None,
) -> FloatArray:
    """``F^-1`` (6,6) over ``[t_x, t_y, t_z, w_x, w_y, w_z]`` (m^2, rad^2; camera frame), see the module.

    ``visible`` (N,) bool selects the measured points; by default the points the camera sees
    (in front and inside the image).
    """
    if not (math.isfinite(sigma_px) and sigma_px > 0):
        raise EstimationError(f"sigma_px: expected a finite pixel noise > 0, got {sigma_px}")
    T = np.asarray(T_camera_object, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise EstimationError(f"T_camera_object: expected a finite (4, 4) transform, got shape {T.shape}")
    P = check_object_points(object_points)
    P_c = P @ T[:3, :3].T + T[:3, 3]
    if visible is None:
        mask = camera.visible(P_c)
    else:
        mask = np.asarray(visible, dtype=bool)
        if mask.shape != (len(P),):
            raise EstimationError(f"visible: expected a ({len(P)},) mask, got {mask.shape}")
        if (P_c[mask, 2] <= camera.min_depth).any():
            raise BehindCameraError("cramer_rao_bound: a point marked visible is behind the camera")
    if int(mask.sum()) < 3:
        raise NotEnoughPointsError(3, int(mask.sum()), "cramer_rao_bound")
    J = pose_jacobian(P_c[mask], camera, t=T[:3, 3])
    F = J.T @ J / sigma_px**2
    if np.linalg.cond(F) > 1e14:
        raise DegenerateConfigurationError("cramer_rao_bound: the Fisher information is singular (pose not observable)")
    C = np.linalg.inv(F)
    return np.asarray(0.5 * (C + C.T), dtype=np.float64)


def translation_rmse_bound(crlb: ArrayLike) -> float:
    """Lower bound (m) on the RMSE of the translation: ``sqrt(trace C[:3,:3])``."""
    C = np.asarray(crlb, dtype=np.float64)
    return math.sqrt(float(np.trace(C[:3, :3])))


def rotation_rmse_bound(crlb: ArrayLike) -> float:
    """Lower bound (rad) on the RMSE of the rotation angle: ``sqrt(trace C[3:,3:])``."""
    C = np.asarray(crlb, dtype=np.float64)
    return math.sqrt(float(np.trace(C[3:, 3:])))
