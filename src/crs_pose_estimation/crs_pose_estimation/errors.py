"""The errors of the pose estimators: one base, :class:`EstimationError`, a ``CrsValueError`` (so a ``ValueError``).

Every message says what was expected and what was received, so that a node can put it in a diagnostics
entry verbatim.
"""

from __future__ import annotations

from crs_common.validation import CrsValueError


class EstimationError(CrsValueError):
    """Base of every error raised by ``crs_pose_estimation`` (bad input, failed solve, bad stamps)."""


class NotEnoughPointsError(EstimationError):
    """Fewer usable (finite, non-NaN) image points than the estimator needs."""

    def __init__(self, needed: int, received: int, estimator: str = "") -> None:
        self.needed = int(needed)
        self.received = int(received)
        who = f"{estimator}: " if estimator else ""
        super().__init__(f"{who}expected at least {self.needed} usable image points, got {self.received}")


class DegenerateConfigurationError(EstimationError):
    """The visible object points do not fix the pose (coplanar for POSIT, collinear, ...)."""


class ConvergenceError(EstimationError):
    """An iterative solve (POSIT, refinement) did not converge within its iteration cap."""


class BehindCameraError(EstimationError):
    """The solved pose puts some object points behind the camera (z <= 0): not a physical pose."""


class TimestampError(EstimationError):
    """A stamp that is not finite, or that does not move forward (dt <= 0) for a filter."""


class UnknownEstimatorError(EstimationError):
    """An estimator name that is not one of ``ESTIMATOR_NAMES``."""
