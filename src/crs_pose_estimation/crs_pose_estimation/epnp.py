"""EPnP (Lepetit, Moreno-Noguer & Fua 2009) through OpenCV: ``cv2.solvePnP(..., flags=cv2.SOLVEPNP_EPNP)``.

The paper's servo runs used EPnP from Corke's toolbox; here OpenCV's implementation sits behind the same
interface as POSIT. EPnP handles planar as well as general configurations; collinear points are rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike

from crs_common.se3 import make_T
from crs_common.validation import FloatArray
from crs_vision_sim.camera import PinholeCamera

from .errors import BehindCameraError, DegenerateConfigurationError, EstimationError
from .geometry import prepare, sym3_eigvals


@dataclass(frozen=True)
class PnPResult:
    """An OpenCV solvePnP result in this package's terms."""

    T_camera_object: FloatArray
    reprojection_rms: float  # px
    n_points: int


#: the object points (bytes of the usable (M, 3) array) last found not collinear: the check is skipped for the same
#: points (one model per estimator; a race only repeats the check)
_NOT_COLLINEAR: list[bytes | None] = [None]


def _check_not_collinear(P: FloatArray, name: str) -> None:
    key = P.tobytes()
    if key == _NOT_COLLINEAR[0]:
        return
    Pc = P - P.mean(axis=0)
    ev = sym3_eigvals(Pc.T @ Pc)
    if not ev[2] > 0 or math.sqrt(max(ev[1], 0.0) / ev[2]) < 1e-3:
        raise DegenerateConfigurationError(
            f"{name}: expected object points not all on one line, got {len(P)} collinear points"
        )
    _NOT_COLLINEAR[0] = key


def solve_pnp_opencv(
    object_points: ArrayLike, image_points: ArrayLike, camera: PinholeCamera, flags: int, name: str
) -> PnPResult:
    """``cv2.solvePnP`` with ``flags`` on the usable points, validated like the other estimators."""
    P, uv, _ = prepare(object_points, image_points, 4, name)
    _check_not_collinear(P, name)
    K = camera.K
    ok, rvec, tvec = cv2.solvePnP(P, uv, K, None, flags=flags)
    if not ok:
        raise EstimationError(f"{name}: cv2.solvePnP reported failure on {len(P)} points")
    R = cv2.Rodrigues(rvec)[0]
    t = tvec.reshape(3)
    P_c = P @ R.T + t
    if not math.isfinite(np.vdot(P_c, P_c)):  # a NaN or infinity in R or t reaches P_c (inf * 0 is NaN too)
        raise EstimationError(f"{name}: cv2.solvePnP returned a non-finite pose")
    if not P_c[:, 2].min() > camera.min_depth:
        raise BehindCameraError(
            f"{name}: expected every object point in front of the camera, got depths "
            f"{np.round(P_c[:, 2], 4).tolist()} m"
        )
    h = P_c @ K.T  # (fx X + u0 Z, fy Y + v0 Z, Z): eq. (2) after the division by Z
    res = h[:, :2] / h[:, 2:] - uv
    return PnPResult(make_T(R, t, check=False), math.sqrt(float(np.vdot(res, res)) / len(P)), len(P))


def epnp_solve(object_points: ArrayLike, image_points: ArrayLike, camera: PinholeCamera) -> PnPResult:
    """EPnP on the usable points (4 or more, not collinear) with diagnostics."""
    return solve_pnp_opencv(object_points, image_points, camera, cv2.SOLVEPNP_EPNP, "epnp")


def epnp(object_points: ArrayLike, image_points: ArrayLike, camera: PinholeCamera) -> FloatArray:
    """``T_camera_object`` (4,4) by OpenCV's EPnP."""
    return epnp_solve(object_points, image_points, camera).T_camera_object
