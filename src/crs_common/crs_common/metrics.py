"""The pose-error metric of the project: how far an estimated pose is from the true one.

Every evaluation (the estimator benchmark, the in-process graph, bag re-estimation, the command line)
reports the error of ``T_a_b_est`` against ``T_a_b_true`` with :func:`pose_error`: the Euclidean
distance of the translations (m) and the angle of ``R_est R_true^T`` (rad, in [0, pi]), the geodesic
distance on SO(3) (the same angle as that of ``R_true^T R_est``).
"""

from __future__ import annotations

import numpy as np

from crs_common.se3 import rotation_angle_between
from crs_common.validation import FloatArray


def pose_error(T_a_b_est: FloatArray, T_a_b_true: FloatArray) -> tuple[float, float]:
    """``(translation error (m), rotation error (rad))`` of two (4,4) poses of the same frames a, b."""
    translation = float(np.linalg.norm(T_a_b_est[:3, 3] - T_a_b_true[:3, 3]))
    return translation, rotation_angle_between(T_a_b_est[:3, :3], T_a_b_true[:3, :3])
