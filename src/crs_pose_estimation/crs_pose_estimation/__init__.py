"""POSIT, refined POSIT, EPnP and EKF pose estimators, the Cramér-Rao bound, and the pose_estimator node.

Every module here except ``pose_estimator_node`` is plain NumPy/SciPy/OpenCV and never imports rclpy.
All estimators return ``T_camera_object`` (4,4): the pose of the object frame in ``camera_optical_frame``.
"""

from .crlb import cramer_rao_bound, rotation_rmse_bound, translation_rmse_bound
from .ekf import STATE_NAMES, PoseEKF
from .epnp import PnPResult, epnp, epnp_solve, solve_pnp_opencv
from .errors import (
    BehindCameraError,
    ConvergenceError,
    DegenerateConfigurationError,
    EstimationError,
    NotEnoughPointsError,
    TimestampError,
    UnknownEstimatorError,
)
from .estimator import (
    ESTIMATOR_NAMES,
    EkfEstimator,
    PoseEstimate,
    PoseEstimator,
    SingleFrameEstimator,
    make_estimator,
)
from .posit import PositResult, posit, posit_solve
from .refine import RefinementResult, posit_refined, posit_refined_solve, refine_pose

__all__ = [
    "ESTIMATOR_NAMES",
    "STATE_NAMES",
    "BehindCameraError",
    "ConvergenceError",
    "DegenerateConfigurationError",
    "EkfEstimator",
    "EstimationError",
    "NotEnoughPointsError",
    "PnPResult",
    "PoseEKF",
    "PoseEstimate",
    "PoseEstimator",
    "PositResult",
    "RefinementResult",
    "SingleFrameEstimator",
    "TimestampError",
    "UnknownEstimatorError",
    "cramer_rao_bound",
    "epnp",
    "epnp_solve",
    "make_estimator",
    "posit",
    "posit_refined",
    "posit_refined_solve",
    "posit_solve",
    "refine_pose",
    "rotation_rmse_bound",
    "solve_pnp_opencv",
    "translation_rmse_bound",
]
