"""``posit_ransac``: POSIT inside RANSAC, for images with gross outliers (mismatched features).

Hypotheses: POSIT (:func:`.posit.posit_solve`, stopped at a loose tolerance) on minimal sets of ``min_set``
usable points (4, the fewest POSIT takes; coplanar sets such as a face of the cube are skipped, POSIT cannot
use them). The sets are taken in a fixed pseudo-random order (seeded, so a run is reproducible) from all
``C(M, min_set)`` subsets of the M usable points. Consensus: a point is an inlier of a hypothesis when its
reprojection error (eq. (2)) is below ``threshold_px``; hypotheses are ranked by the MSAC cost ``sum_j
min(e_j^2, threshold^2)`` (an outlier costs threshold^2, an inlier its squared error). The number of
hypotheses adapts as in Fischler & Bolles: with an inlier ratio w it stops after ``log(1 - confidence) /
log(1 - w^min_set)`` of them (one hypothesis when every point agrees), at most ``max_hypotheses``.

Refit: refined POSIT (:func:`.refine.posit_refined_solve`, POSIT then Gauss-Newton on the reprojection
error) on the inliers; the inliers are then re-selected with the refitted pose and the refit repeated while
the set changes (at most 3 times). If fewer than ``min_set`` points agree with every hypothesis, the
estimator says it cannot (:class:`NotEnoughInliersError`), rather than return a pose of outliers.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crs_common.validation import FloatArray
from crs_vision_sim.camera import PinholeCamera

from .errors import EstimationError, NotEnoughPointsError
from .geometry import project_pixels, usable_mask
from .posit import posit_solve
from .refine import posit_refined_solve

DEFAULT_THRESHOLD_PX = 8.0  # as cv2.solvePnPRansac's reprojectionError
DEFAULT_CONFIDENCE = 0.999
DEFAULT_MAX_HYPOTHESES = 100
DEFAULT_MIN_SET = 4
_REFITS = 3
#: A hypothesis only has to pick the inliers (the refit is exact): a loose POSIT stop test, few iterations.
_HYPOTHESIS_TOLERANCE = 1e-5
_HYPOTHESIS_ITERATIONS = 30


class NotEnoughInliersError(NotEnoughPointsError):
    """Fewer points agree with the best hypothesis than a minimal set: the image cannot be trusted."""

    def __init__(self, needed: int, received: int, threshold_px: float) -> None:
        super().__init__(needed, received, "posit_ransac")
        self.args = (
            f"posit_ransac: expected at least {needed} inliers (reprojection error below {threshold_px:g} px), "
            f"got {received}",
        )


@dataclass(frozen=True)
class RansacResult:
    """The robust pose, which points it trusts, and what it cost."""

    T_camera_object: FloatArray  # (4,4)
    inliers: NDArray[np.bool_]  # (N,) over all object points (False for NaN rows and outliers)
    n_inliers: int
    n_points: int  # usable (non-NaN) points
    hypotheses: int  # minimal-set POSIT solves tried (degenerate sets included)
    reprojection_rms: float  # px, of the returned pose over the inliers
    iterations: int  # POSIT + refinement iterations of the final refit


_ORDERS: dict[tuple[int, int, int], tuple[tuple[int, ...], ...]] = {}


def _subset_order(m: int, k: int, seed: int) -> tuple[tuple[int, ...], ...]:
    """All k-subsets of range(m) in a seeded pseudo-random order (cached per (m, k, seed))."""
    key = (m, k, seed)
    order = _ORDERS.get(key)
    if order is None:
        subsets = list(itertools.combinations(range(m), k))
        perm = np.random.default_rng(seed).permutation(len(subsets))
        order = tuple(subsets[i] for i in perm)
        _ORDERS[key] = order
    return order


def _errors(T: FloatArray, P: FloatArray, uv: FloatArray, camera: PinholeCamera) -> FloatArray:
    """Reprojection errors (M,) px of the points under ``T``; inf for a point behind the camera."""
    proj, P_c = project_pixels(T[:3, :3], T[:3, 3], P, camera)
    e = np.sqrt(np.sum((proj - uv) ** 2, axis=1))
    e[P_c[:, 2] <= camera.min_depth] = np.inf
    return e


def posit_ransac_solve(
    object_points: ArrayLike,
    image_points: ArrayLike,
    camera: PinholeCamera,
    *,
    threshold_px: float = DEFAULT_THRESHOLD_PX,
    confidence: float = DEFAULT_CONFIDENCE,
    max_hypotheses: int = DEFAULT_MAX_HYPOTHESES,
    min_set: int = DEFAULT_MIN_SET,
    seed: int = 0,
) -> RansacResult:
    """Robust ``T_camera_object`` from the usable image points (N,2) px; see the module docstring.

    Raises :class:`NotEnoughPointsError` below ``min_set`` usable points and :class:`NotEnoughInliersError`
    when no hypothesis has ``min_set`` inliers (or none could be solved).
    """
    if not (math.isfinite(threshold_px) and threshold_px > 0):
        raise EstimationError(f"posit_ransac threshold_px: expected a finite value > 0 px, got {threshold_px}")
    if not 0.0 < confidence < 1.0:
        raise EstimationError(f"posit_ransac confidence: expected a value in (0, 1), got {confidence}")
    if int(max_hypotheses) < 1:
        raise EstimationError(f"posit_ransac max_hypotheses: expected >= 1, got {max_hypotheses}")
    if int(min_set) < 4:
        raise EstimationError(f"posit_ransac min_set: expected >= 4 (POSIT needs 4 non-coplanar points), got {min_set}")
    P_all = np.asarray(object_points, dtype=np.float64)
    uv_all, mask = usable_mask(image_points, len(P_all))
    idx = np.flatnonzero(mask)
    m = len(idx)
    if m < min_set:
        raise NotEnoughPointsError(min_set, m, "posit_ransac")
    P, uv = P_all[idx], uv_all[idx]
    thr2 = threshold_px * threshold_px
    best_cost = math.inf
    best_inliers: NDArray[np.bool_] | None = None
    needed = float(max_hypotheses)
    hypotheses = 0
    log_fail = math.log(1.0 - confidence)
    for subset in _subset_order(m, int(min_set), int(seed)):
        if hypotheses >= min(needed, max_hypotheses):
            break
        hypotheses += 1
        sel = np.zeros(m, dtype=bool)
        sel[list(subset)] = True
        uv_sub = np.full_like(uv, np.nan)
        uv_sub[sel] = uv[sel]
        try:
            T = posit_solve(
                P, uv_sub, camera, tolerance=_HYPOTHESIS_TOLERANCE, max_iterations=_HYPOTHESIS_ITERATIONS,
                raise_on_failure=False, diagnostics=False,
            ).T_camera_object
        except EstimationError:  # coplanar set, no convergence, behind the camera: no hypothesis
            continue
        e = _errors(T, P, uv, camera)
        cost = float(np.sum(np.minimum(e * e, thr2)))
        inliers = e < threshold_px
        if int(inliers.sum()) < min_set or cost >= best_cost:
            continue
        best_cost, best_inliers = cost, inliers
        w = float(inliers.sum()) / m
        needed = 1.0 if w >= 1.0 else min(float(max_hypotheses), math.ceil(log_fail / math.log(1.0 - w**min_set)))
    if best_inliers is None:
        raise NotEnoughInliersError(int(min_set), 0, threshold_px)
    inliers = best_inliers
    rr = None
    for _ in range(_REFITS):
        uv_in = np.where(inliers[:, None], uv, np.nan)
        try:
            rr = posit_refined_solve(P, uv_in, camera)
        except EstimationError as exc:
            raise NotEnoughInliersError(int(min_set), int(inliers.sum()), threshold_px) from exc
        new = _errors(rr.T_camera_object, P, uv, camera) < threshold_px
        if np.array_equal(new, inliers) or int(new.sum()) < min_set:
            break
        inliers = new
    assert rr is not None
    full = np.zeros(len(P_all), dtype=bool)
    full[idx[inliers]] = True
    return RansacResult(
        rr.T_camera_object, full, int(inliers.sum()), m, hypotheses, rr.reprojection_rms,
        rr.start_iterations + rr.iterations,
    )  # fmt: skip


def posit_ransac(object_points: ArrayLike, image_points: ArrayLike, camera: PinholeCamera) -> FloatArray:
    """``T_camera_object`` (4,4) by :func:`posit_ransac_solve` with its defaults."""
    return posit_ransac_solve(object_points, image_points, camera).T_camera_object
