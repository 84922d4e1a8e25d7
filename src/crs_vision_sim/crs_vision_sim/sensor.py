"""Simulated image features: the object projected from a camera pose, with optional pixel noise.

This is the vision_sim node's core and what the ROS-free closed-loop check uses, so both see the same images.
:func:`image_features` checks its inputs on every call; :class:`FeatureProjector` checks the camera, object
points and model once and then projects trusted poses (the closed loop's, computed from the kinematics) with
no per-call re-validation. Both take one vectorised projection when every point is in front of the camera
and inside the image (the common case) and fall back to the masked :meth:`PinholeCamera.features` otherwise;
the two paths give bit-identical pixels (the same floating-point operations in the same order).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from crs_common.se3 import check_transform
from crs_common.validation import FloatArray, as_float_array

from .camera import PROJECTION_MODELS, CameraError, PinholeCamera, ProjectionModel
from .object_model import CUBE_POINTS


def _check_noise(pixel_noise: float, rng: np.random.Generator | None) -> None:
    if not (np.isfinite(pixel_noise) and pixel_noise >= 0):
        raise CameraError(f"pixel_noise: expected a finite standard deviation >= 0 px, got {pixel_noise}")
    if pixel_noise > 0 and rng is None:
        raise CameraError("rng: expected a numpy Generator when pixel_noise > 0, got None")


class FeatureProjector:
    """:func:`image_features` for one camera, object and model, validated once at construction (the one
    implementation: :func:`image_features` is a checked pose and one :meth:`project`).

    :meth:`project` trusts its pose (a finite rigid 4x4 float array, e.g. from the forward kinematics); the
    noise arguments are checked here. It is the hot path of the ROS-free closed loop.
    """

    def __init__(self, camera: PinholeCamera, object_points: ArrayLike = CUBE_POINTS,
                 model: ProjectionModel = "perspective", pixel_noise: float = 0.0,
                 rng: np.random.Generator | None = None) -> None:  # fmt: skip
        if not isinstance(camera, PinholeCamera):
            raise CameraError(f"camera: expected a PinholeCamera, got {type(camera).__name__}")
        if model not in PROJECTION_MODELS:
            raise CameraError(f"projection model: expected one of {PROJECTION_MODELS}, got {model!r}")
        _check_noise(pixel_noise, rng)
        self.camera = camera
        self.points = as_float_array(object_points, (None, 3), "points (N, 3), m", CameraError).copy()
        self.model: ProjectionModel = model
        self.pixel_noise = float(pixel_noise)
        self.rng = rng
        self._intrinsics = _intrinsics(camera)

    def project(self, T_camera_object: FloatArray) -> FloatArray:
        """Pixels (N,2) of the object seen from the trusted pose ``T_camera_object``, NaN rows for hidden points."""
        T = T_camera_object
        P_c = np.asarray(self.points @ T[:3, :3].T + T[:3, 3], dtype=np.float64)  # as transform_points
        return _features(self.camera, self._intrinsics, P_c, self.model, float(T[2, 3]), self.pixel_noise, self.rng)


#: (u0, v0, fx, fy, width, height, min_depth, [fx, fy], [u0, v0]): the camera's numbers, the last two as arrays
_Intrinsics = tuple[float, float, float, float, int, int, float, FloatArray, FloatArray]


def _intrinsics(camera: PinholeCamera) -> _Intrinsics:
    u0, v0 = camera.principal_point
    fx, fy = camera.fx, camera.fy
    return (float(u0), float(v0), fx, fy, camera.width, camera.height, camera.min_depth, np.array([fx, fy]),
            np.array([float(u0), float(v0)]))  # fmt: skip


def _features(
    camera: PinholeCamera,
    intrinsics: _Intrinsics,
    P_c: FloatArray,
    model: ProjectionModel,
    reference_depth: float,
    pixel_noise: float,
    rng: np.random.Generator | None,
) -> FloatArray:
    """Checked inputs: the lean projection when it applies, else the masked general path; then the noise."""
    uv = _lean_features(intrinsics, P_c, model == "perspective", reference_depth)
    if uv is None:
        uv = camera.features(P_c, model=model, reference_depth=reference_depth)
    if pixel_noise > 0:
        assert rng is not None  # checked by the callers
        uv = uv + rng.normal(0.0, pixel_noise, size=uv.shape)  # NaN rows stay NaN
    return uv


def _lean_features(
    intrinsics: _Intrinsics, P_c: FloatArray, perspective: bool, reference_depth: float
) -> FloatArray | None:
    """The common case of :meth:`PinholeCamera.features`: every point in front of the camera and in the image.

    Returns None when some point is not (the caller then takes the masked general path). The pixels are
    computed with the operations of :meth:`PinholeCamera._pixels` (``u0 + fx * (X / Z)``, on both columns at
    once; IEEE products and sums commute), so they are bit-identical to the general path's.
    """
    _, _, _, _, width, height, min_depth, focal, centre = intrinsics
    if not np.minimum.reduce(P_c[:, 2]) >= min_depth:  # also False for a NaN depth (NaN propagates)
        return None
    uv = P_c[:, :2] / P_c[:, 2:]
    uv *= focal
    uv += centre
    (u_min, v_min), (u_max, v_max) = np.minimum.reduce(uv).tolist(), np.maximum.reduce(uv).tolist()
    if not (u_min >= 0 and u_max < width and v_min >= 0 and v_max < height):  # NaN: False
        return None
    if perspective:
        return uv
    if not reference_depth >= min_depth:
        return None
    uv = P_c[:, :2] / reference_depth
    uv *= focal
    uv += centre
    return uv


def image_features(
    camera: PinholeCamera,
    T_camera_object: ArrayLike,
    object_points: ArrayLike = CUBE_POINTS,
    model: ProjectionModel = "perspective",
    pixel_noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> FloatArray:
    """Pixels (N,2) of the object points seen from the camera; NaN rows for points not visible.

    ``model`` is eq. (2) (perspective) or eq. (3) (scaled orthographic with the depth of the object
    origin as the one reference depth). Gaussian noise of standard deviation ``pixel_noise`` px is added
    to the visible points, drawn from ``rng`` (required when the noise is non-zero, for reproducibility).
    Visibility is decided on the noise-free perspective image.
    """
    T = check_transform(T_camera_object, "T_camera_object")
    return FeatureProjector(camera, object_points, model, pixel_noise, rng).project(T)
