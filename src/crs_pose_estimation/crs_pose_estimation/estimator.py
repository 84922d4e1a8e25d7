"""One interface for every estimator, so that the node can hold any of them and switch at run time.

``make_estimator(name, camera, object_points, **options)`` returns a :class:`PoseEstimator`:
``estimate(image_points, stamp) -> PoseEstimate`` (raises an :class:`EstimationError` subclass on failure,
never returns garbage) and ``reset(T_camera_object=None, stamp=None)``. Single-frame estimators (POSIT,
refined POSIT, EPnP, POSIT inside RANSAC) are always initialised and ignore ``reset``. The EKF becomes
uninitialised on ``reset()`` and then initialises itself from a robust single-frame solve of the next image
(``posit_ransac``: refined POSIT on the inliers; said so in the estimate's message); ``reset(T, stamp)``
starts it at T with zero rates.

Outliers: ``posit_ransac`` (:mod:`.ransac`) returns the points it trusts in ``PoseEstimate.inliers``; the
EKF gates each point by its innovation (per-point chi-square, :class:`.ekf.PoseEKF`) and returns the points
it used there too. The plain POSIT, refined POSIT and EPnP use every point (``inliers`` None).

An estimate is *flagged* (returned, but marked suspect, with the reason in ``message``) when its
reprojection RMS exceeds ``flag_reprojection_px`` (a gross outlier pulls a single-frame solve), or, for the
EKF, when the update was rejected by the NIS gate (the pose is then the prediction), or when the EKF was
re-initialised.

No permanent gate lock-out: after ``max_consecutive_rejections`` rejected updates in a row (the prediction
has drifted away from the images, so every later update would be rejected too), or when the prediction puts
the object behind the camera, the EKF re-initialises itself from a ``posit_ransac`` solve of the current
image and counts it in ``EkfEstimator.reinitialisations``. It does so only if that single-frame solve fits
its inliers (reprojection RMS at most ``flag_reprojection_px``, at least 4 inliers): during a burst of
outlier frames it keeps predicting (flagged) and re-initialises on the first clean frame. A single outlier
frame is just rejected; a single outlier point is left out by the per-point gate.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crs_common.validation import FloatArray
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS

from .ekf import PoseEKF
from .epnp import epnp_solve
from .errors import BehindCameraError, EstimationError, UnknownEstimatorError
from .geometry import check_object_points, pose_jacobian, project_pixels, usable_mask
from .posit import POSIT_MAX_ITERATIONS, POSIT_TOLERANCE, posit_solve
from .ransac import DEFAULT_THRESHOLD_PX, RansacResult, posit_ransac_solve
from .refine import REFINE_MAX_ITERATIONS, posit_refined_solve

ESTIMATOR_NAMES: tuple[str, ...] = ("posit", "posit_refined", "epnp", "ekf", "posit_ransac")
SINGLE_FRAME_NAMES: tuple[str, ...] = ("posit", "posit_refined", "epnp", "posit_ransac")

#: Default reprojection RMS (px) above which an estimate is flagged as suspect.
DEFAULT_FLAG_REPROJECTION_PX = 5.0
#: Default number of consecutive rejected EKF updates after which the filter re-initialises (gate lock-out).
DEFAULT_MAX_CONSECUTIVE_REJECTIONS = 5


@dataclass(frozen=True)
class PoseEstimate:
    """One estimate of ``T_camera_object`` from one image."""

    T_camera_object: FloatArray  # (4,4)
    stamp: float  # s, the image stamp passed in
    estimator: str
    n_points: int  # usable (non-NaN) points
    iterations: int  # solver iterations (0 where not meaningful)
    reprojection_rms: float  # px, of the returned pose over the usable points
    #: (6,6) over [x, y, z, phi, alpha, psi] (m, rad; ZYX Euler angles of T_camera_object) for the EKF, else None
    covariance: FloatArray | None
    nis: float | None  # EKF normalised innovation squared, else None
    flagged: bool
    message: str
    #: the same covariance over [x, y, z, w_x, w_y, w_z] (rotations about the fixed camera axes, the
    #: PoseWithCovariance convention; defined also at gimbal lock, where the ZYX one is not) for the EKF, else None
    covariance_fixed_axes: FloatArray | None = None
    #: (N,) the points the estimate trusts (posit_ransac's consensus, the EKF's gate), None: every usable point
    inliers: NDArray[np.bool_] | None = None

    @property
    def n_inliers(self) -> int:
        return self.n_points if self.inliers is None else int(np.count_nonzero(self.inliers))


@runtime_checkable
class PoseEstimator(Protocol):
    """What the pose_estimator node holds: see the module docstring."""

    name: str

    @property
    def initialised(self) -> bool: ...

    def estimate(self, image_points: ArrayLike, stamp: float) -> PoseEstimate: ...

    def estimate_pose(self, image_points: ArrayLike, stamp: float) -> tuple[FloatArray, Callable[[], PoseEstimate]]:
        """:meth:`estimate` in two steps: the pose now, the rest of the estimate (what only diagnostics need) when
        the returned function is called; see :meth:`SingleFrameEstimator.estimate_pose`."""
        ...

    def reset(self, T_camera_object: ArrayLike | None = None, stamp: float | None = None) -> None: ...


def _check_stamp(stamp: float) -> float:
    try:
        s = float(stamp)
    except (TypeError, ValueError) as exc:
        raise EstimationError(f"stamp: expected a time in seconds, got {stamp!r}") from exc
    if not math.isfinite(s):
        raise EstimationError(f"stamp: expected a finite time in seconds, got {s}")
    return s


def _reprojection_rms(
    T_camera_object: FloatArray, object_rows: list[list[float]], image_rows: list[list[float]], camera: PinholeCamera
) -> float:
    """RMS (px) over the visible points (NaN rows skipped) of the pixels of eq. (2) from ``T_camera_object`` minus
    the image points: POSIT's own reprojection RMS (``posit_solve(diagnostics=True)``), the same operations on
    floats in the same order, for a pose it returned (so every depth is above the camera's minimum)."""
    (r00, r01, r02, x0), (r10, r11, r12, y0), (r20, r21, r22, z0), _ = T_camera_object.tolist()
    u0, v0 = camera.principal_point
    fx, fy = camera.fx, camera.fy
    sq = 0.0
    n = 0
    for (px, py, pz), (u, v) in zip(object_rows, image_rows, strict=True):
        if u != u:  # NaN: not visible
            continue
        zc = r20 * px + r21 * py + r22 * pz + z0
        du = u0 + fx * ((r00 * px + r01 * py + r02 * pz + x0) / zc) - u
        dv = v0 + fy * ((r10 * px + r11 * py + r12 * pz + y0) / zc) - v
        sq += du * du + dv * dv
        n += 1
    return math.sqrt(sq / n)


def _flag(rms: float, threshold: float) -> tuple[bool, str]:
    if rms > threshold:
        return True, f"reprojection rms {rms:.3g} px above {threshold:g} px (outlier or wrong correspondence?)"
    return False, ""


@dataclass(frozen=True)
class SingleFrameOptions:
    """The options of the single-frame estimators (each field names the estimators that read it)."""

    tolerance: float = POSIT_TOLERANCE  #: posit, posit_refined: POSIT's convergence tolerance
    max_iterations: int = POSIT_MAX_ITERATIONS  #: posit, posit_refined: POSIT's iteration cap
    refine_iterations: int = REFINE_MAX_ITERATIONS  #: posit_refined: Levenberg-Marquardt iteration cap
    flag_reprojection_px: float = DEFAULT_FLAG_REPROJECTION_PX  #: all: RMS (px) above which an estimate is flagged
    ransac_threshold_px: float = DEFAULT_THRESHOLD_PX  #: posit_ransac: the consensus threshold, px
    ransac_seed: int = 0  #: posit_ransac: seed of the minimal-set order


class SingleFrameEstimator:
    """POSIT, refined POSIT, EPnP or POSIT in RANSAC behind :class:`PoseEstimator`; always initialised.

    ``options`` are the keywords of :class:`SingleFrameOptions`. ``posit_ransac``'s minimal-set order is
    seeded (``ransac_seed``), so the same image gives the same estimate.
    """

    def __init__(
        self, name: str, camera: PinholeCamera, object_points: ArrayLike = CUBE_POINTS, **options: Any
    ) -> None:
        if name not in SINGLE_FRAME_NAMES:
            raise UnknownEstimatorError(
                f"single-frame estimator: expected one of {', '.join(SINGLE_FRAME_NAMES)}, got {name!r}"
            )
        o = SingleFrameOptions(**options)
        self.name = name
        self.camera = camera
        self.object_points = check_object_points(object_points)
        self._object_rows: list[list[float]] = self.object_points.tolist()
        self.tolerance = o.tolerance
        self.max_iterations = o.max_iterations
        self.refine_iterations = o.refine_iterations
        self.flag_reprojection_px = float(o.flag_reprojection_px)
        self.ransac_threshold_px = float(o.ransac_threshold_px)
        self.ransac_seed = int(o.ransac_seed)

    @property
    def initialised(self) -> bool:
        return True

    def reset(self, T_camera_object: ArrayLike | None = None, stamp: float | None = None) -> None:
        """No state to reset."""

    def estimate_pose(self, image_points: ArrayLike, stamp: float) -> tuple[FloatArray, Callable[[], PoseEstimate]]:
        """:meth:`estimate` in two steps, for a caller that has a use for the pose before the rest (a node that
        publishes it): ``T_camera_object`` (the same floats as :meth:`estimate`'s, every failure raised here) and a
        function that returns the whole :class:`PoseEstimate`. For POSIT the reprojection RMS (and so the flag) is
        left to that function (:func:`_reprojection_rms`); the other estimators solve everything at once."""
        if self.name != "posit":
            est = self.estimate(image_points, stamp)
            return est.T_camera_object, lambda: est
        s = _check_stamp(stamp)
        r = posit_solve(self.object_points, image_points, self.camera, tolerance=self.tolerance,
                        max_iterations=self.max_iterations, diagnostics=False)  # fmt: skip
        T = r.T_camera_object

        def finish() -> PoseEstimate:
            rms = _reprojection_rms(T, self._object_rows, np.asarray(image_points).tolist(), self.camera)
            flagged, message = _flag(rms, self.flag_reprojection_px)
            return PoseEstimate(T, s, self.name, r.n_points, r.iterations, rms, None, None, flagged, message)

        return T, finish

    def estimate(self, image_points: ArrayLike, stamp: float) -> PoseEstimate:
        s = _check_stamp(stamp)
        inliers = None
        if self.name == "posit_ransac":
            ra = posit_ransac_solve(
                self.object_points, image_points, self.camera, threshold_px=self.ransac_threshold_px,
                seed=self.ransac_seed,
            )  # fmt: skip
            T, its, rms, n, inliers = ra.T_camera_object, ra.iterations, ra.reprojection_rms, ra.n_points, ra.inliers
        elif self.name == "posit":
            r = posit_solve(
                self.object_points,
                image_points,
                self.camera,
                tolerance=self.tolerance,
                max_iterations=self.max_iterations,
            )
            T, its, rms, n = r.T_camera_object, r.iterations, r.reprojection_rms, r.n_points
        elif self.name == "posit_refined":
            rr = posit_refined_solve(
                self.object_points,
                image_points,
                self.camera,
                tolerance=self.tolerance,
                max_iterations=self.max_iterations,
                refine_iterations=self.refine_iterations,
            )
            T, its, rms, n = rr.T_camera_object, rr.start_iterations + rr.iterations, rr.reprojection_rms, rr.n_points
        else:
            e = epnp_solve(self.object_points, image_points, self.camera)
            T, its, rms, n = e.T_camera_object, 0, e.reprojection_rms, e.n_points
        flagged, message = _flag(rms, self.flag_reprojection_px)
        if inliers is not None and not message:
            message = f"posit_ransac: {int(inliers.sum())} of {n} points agree (inliers)"
        return PoseEstimate(T, s, self.name, n, its, rms, None, None, flagged, message, inliers=inliers)


class EkfEstimator:
    """:class:`.ekf.PoseEKF` behind :class:`PoseEstimator`, (re-)initialising itself from ``posit_ransac``.

    ``reinitialisations`` counts the re-initialisations after a gate lock-out or a prediction behind the
    camera (not the first initialisation, nor explicit resets); see the module docstring.
    """

    name = "ekf"

    def __init__(
        self,
        camera: PinholeCamera,
        object_points: ArrayLike = CUBE_POINTS,
        *,
        flag_reprojection_px: float = DEFAULT_FLAG_REPROJECTION_PX,
        initial_covariance_scale: float = 4.0,
        max_consecutive_rejections: int = DEFAULT_MAX_CONSECUTIVE_REJECTIONS,
        **ekf_options: Any,
    ) -> None:
        if isinstance(max_consecutive_rejections, bool) or not (
            isinstance(max_consecutive_rejections, int) and max_consecutive_rejections >= 2
        ):
            raise EstimationError(
                "EkfEstimator max_consecutive_rejections: expected an integer >= 2 (a single outlier frame is "
                f"rejected, not a reason to re-initialise), got {max_consecutive_rejections!r}"
            )
        self.camera = camera
        self.object_points = check_object_points(object_points)
        self.filter = PoseEKF(camera, self.object_points, **ekf_options)
        self.flag_reprojection_px = float(flag_reprojection_px)
        self.initial_covariance_scale = float(initial_covariance_scale)
        self.max_consecutive_rejections = max_consecutive_rejections
        self.reinitialisations = 0

    @property
    def initialised(self) -> bool:
        return self.filter.initialised

    def reset(self, T_camera_object: ArrayLike | None = None, stamp: float | None = None) -> None:
        self.filter.reset(T_camera_object, stamp)

    def _initialise(
        self, image_points: ArrayLike, stamp: float, reason: str = "", solved: RansacResult | None = None
    ) -> PoseEstimate:
        """``posit_ransac`` on this image; the pose covariance from the Fisher information of its inliers (scaled).

        The covariance ``sigma^2 (J^T J)^-1`` is over the translation and rotations about the fixed camera
        axes (J of :func:`.geometry.pose_jacobian`), defined at every attitude (also at gimbal lock).
        ``reason`` (a re-initialisation) is said in the message and flags the estimate; ``solved`` is this
        image's refined-POSIT result when already computed.
        """
        rr = posit_ransac_solve(self.object_points, image_points, self.camera) if solved is None else solved
        T = rr.T_camera_object
        _, P_c = project_pixels(T[:3, :3], T[:3, 3], self.object_points[rr.inliers], self.camera)
        J = pose_jacobian(P_c, self.camera, t=T[:3, 3])
        C = self.filter.pixel_sigma**2 * np.linalg.inv(J.T @ J) * self.initial_covariance_scale
        self.filter.reset(T, stamp, pose_covariance=C, covariance_rotation="fixed_axes")
        flagged, message = _flag(rr.reprojection_rms, self.flag_reprojection_px)
        note = f"initialised from posit_ransac ({rr.n_inliers} of {rr.n_points} points)"
        if reason:
            self.reinitialisations += 1
            flagged = True
            note = (
                f"re-initialised from posit_ransac ({reason}; re-initialisation {self.reinitialisations}; "
                f"{rr.n_inliers} of {rr.n_points} points)"
            )
        C_euler, C_fixed = self.filter.pose_covariances()
        return PoseEstimate(
            T, stamp, self.name, rr.n_points, rr.iterations, rr.reprojection_rms,
            C_euler, None, flagged, note + ("; " + message if message else ""), C_fixed, rr.inliers,
        )  # fmt: skip

    def _try_reinitialise(self, image_points: ArrayLike, stamp: float, reason: str) -> PoseEstimate | str:
        """Re-initialise from this image if its posit_ransac solve fits its inliers; else why not (filter unchanged)."""
        try:
            rr = posit_ransac_solve(self.object_points, image_points, self.camera)
        except EstimationError as exc:
            return f"re-initialisation failed: {exc}"
        if not rr.reprojection_rms <= self.flag_reprojection_px:
            return (
                f"re-initialisation refused: single-frame reprojection rms {rr.reprojection_rms:.3g} px above "
                f"{self.flag_reprojection_px:g} px (outlier frame?)"
            )
        return self._initialise(image_points, stamp, reason, rr)

    def estimate_pose(self, image_points: ArrayLike, stamp: float) -> tuple[FloatArray, Callable[[], PoseEstimate]]:
        """:meth:`estimate` as :meth:`SingleFrameEstimator.estimate_pose` returns it (the EKF's update is one step)."""
        est = self.estimate(image_points, stamp)
        return est.T_camera_object, lambda: est

    def estimate(self, image_points: ArrayLike, stamp: float) -> PoseEstimate:
        s = _check_stamp(stamp)
        if not self.filter.initialised:
            return self._initialise(image_points, s)
        f = self.filter
        try:
            T = f.update(image_points, s)
        except BehindCameraError as exc:  # the prediction is not a physical pose: the filter is lost
            out = self._try_reinitialise(image_points, s, f"prediction behind the camera: {exc}")
            if isinstance(out, str):
                raise BehindCameraError(f"{exc}; {out}") from exc
            return out
        note = ""
        if f.rejected and f.consecutive_rejections >= self.max_consecutive_rejections:
            out = self._try_reinitialise(
                image_points, s, f"gate lock-out: {f.consecutive_rejections} consecutive rejected updates"
            )
            if not isinstance(out, str):
                return out
            note = "; " + out
        mask = f.point_mask  # the points the update used (per-point gate), all of them usable
        if mask.all():  # every point used: every point usable (the usual frame, no second check)
            n_usable = len(mask)
        else:
            _, usable = usable_mask(image_points, len(self.object_points))
            n_usable = int(np.count_nonzero(usable))
            if not mask.any():
                mask = usable
        uv_hat, _ = project_pixels(T[:3, :3], T[:3, 3], self.object_points[mask], self.camera)
        res = uv_hat - np.asarray(image_points, dtype=np.float64)[mask]
        rms = math.sqrt(float(np.einsum("ij,ij->", res, res)) / len(res))
        gated = f"; {f.gated_points} of {n_usable} points gated out as outliers" if f.gated_points else ""
        if f.rejected and math.isinf(f.nis):
            flagged, message = (
                True,
                f"update rejected: only {f.n_points} of {n_usable} points pass the per-point gate; pose predicted"
                f" ({f.consecutive_rejections} in a row){note}",
            )
        elif f.rejected:
            flagged, message = (
                True,
                f"update rejected: NIS {f.nis:.3g} above the chi-square gate ({2 * f.n_points} dof); pose predicted"
                f" ({f.consecutive_rejections} in a row){gated}{note}",
            )
        else:
            flagged, message = _flag(rms, self.flag_reprojection_px)
            message = (message + gated).lstrip("; ")
        C_euler, C_fixed = f.pose_covariances(T)
        return PoseEstimate(
            T, s, self.name, n_usable, 1, rms, C_euler, f.nis, flagged, message, C_fixed, mask.copy(),
        )  # fmt: skip


def make_estimator(
    name: str, camera: PinholeCamera, object_points: ArrayLike = CUBE_POINTS, **options: Any
) -> PoseEstimator:
    """The estimator called ``name`` (one of :data:`ESTIMATOR_NAMES`) with its options.

    Options: POSIT-based ``tolerance``, ``max_iterations``, ``refine_iterations``; the EKF's
    :class:`.ekf.PoseEKF` keywords and ``max_consecutive_rejections``, ``initial_covariance_scale``
    (:class:`EkfEstimator`); all: ``flag_reprojection_px``.
    """
    if name not in ESTIMATOR_NAMES:
        raise UnknownEstimatorError(f"estimator: expected one of {ESTIMATOR_NAMES}, got {name!r}")
    try:
        if name == "ekf":
            return EkfEstimator(camera, object_points, **options)
        return SingleFrameEstimator(name, camera, object_points, **options)
    except TypeError as exc:
        raise EstimationError(f"estimator {name!r}: unexpected option(s) {sorted(options)}: {exc}") from exc
