"""Simulated image features: the object projected from a camera pose, with optional pixel noise.

This is the vision_sim node's core and what the ROS-free closed-loop check uses, so both see the same images.
:func:`image_features` checks its inputs on every call; :class:`FeatureProjector` checks the camera, object
points and model once and then projects trusted poses (the closed loop's, computed from the kinematics) with
no per-call re-validation. Both take a lean projection (on Python floats) when every point is in front of the
camera and inside the image (the common case) and fall back to the masked :meth:`PinholeCamera.features`
otherwise; the two paths give bit-identical pixels (the same floating-point operations in the same order).
"""

from __future__ import annotations

from array import array

import numpy as np
from numpy.typing import ArrayLike

from crs_common.se3 import Rows34, check_transform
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
        self._point_rows: list[list[float]] = self.points.tolist()

    def project(self, T_camera_object: FloatArray) -> FloatArray:
        """Pixels (N,2) of the object seen from the trusted pose ``T_camera_object``, NaN rows for hidden points."""
        T = T_camera_object
        P_c = np.asarray(self.points @ T[:3, :3].T + T[:3, 3], dtype=np.float64)  # as transform_points
        return _features(self.camera, self._intrinsics, P_c, self.model, float(T[2, 3]), self.pixel_noise, self.rng)

    def project_rows(self, T_rows: Rows34) -> list[float] | None:
        """The flat pixels ``[u0, v0, u1, ...]`` of :meth:`project` for a trusted pose given as the top three rows
        of ``T_camera_object`` in Python floats, all on floats (the camera-frame points too: :meth:`project`'s to
        rounding, a 3x3 product may sum in another order), when its lean case applies: no pixel noise, every
        point in front of the camera and in the image. None otherwise (then :meth:`project` is the way): a caller
        on its shortest path (vision_sim's features) with no NumPy call."""
        if self.pixel_noise > 0:
            return None
        (r00, r01, r02, tx), (r10, r11, r12, ty), (r20, r21, r22, tz) = T_rows
        P_c = [[x * r00 + y * r01 + z * r02 + tx, x * r10 + y * r11 + z * r12 + ty, x * r20 + y * r21 + z * r22 + tz]
               for x, y, z in self._point_rows]  # fmt: skip
        return _lean_pixels(self._intrinsics, P_c, self.model == "perspective", tz)


#: (u0, v0, fx, fy, width, height, min_depth): the camera's numbers as Python floats and ints
_Intrinsics = tuple[float, float, float, float, int, int, float]


def _intrinsics(camera: PinholeCamera) -> _Intrinsics:
    u0, v0 = camera.principal_point
    fx, fy = camera.fx, camera.fy
    return float(u0), float(v0), float(fx), float(fy), int(camera.width), int(camera.height), float(camera.min_depth)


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
    computed with the operations of :meth:`PinholeCamera._pixels` (``u0 + fx * (X / Z)``), on Python floats
    (a handful of points: cheaper than a dozen ufunc calls; IEEE quotients, products and sums, so they are
    bit-identical to the general path's).
    """
    rows = P_c.tolist()
    uv = _lean_pixels(intrinsics, rows, perspective, reference_depth)
    if uv is None:
        return None
    # (N, 2) float64 over a flat buffer of the values (writable; far cheaper than np.array of N pairs)
    return np.frombuffer(array("d", uv)).reshape(len(rows), 2)


def _lean_pixels(
    intrinsics: _Intrinsics, rows: list[list[float]], perspective: bool, reference_depth: float
) -> list[float] | None:
    """:func:`_lean_features` on the camera-frame points as rows of Python floats: the flat pixels
    ``[u0, v0, u1, ...]``, or None when some point is behind the minimum depth or outside the image."""
    u0, v0, fx, fy, width, height, min_depth = intrinsics
    uv: list[float] = []  # u, v of each point in turn
    for x, y, z in rows:
        if not z >= min_depth or z == 0.0:  # also for a NaN depth; z = 0 (a min_depth <= 0): the general path
            return None
        u, v = u0 + fx * (x / z), v0 + fy * (y / z)
        if not (0 <= u < width and 0 <= v < height):  # NaN: False
            return None
        uv += (u, v)
    if not perspective:
        if not reference_depth >= min_depth:
            return None
        uv = []
        for x, y, _ in rows:
            uv += (u0 + fx * (x / reference_depth), v0 + fy * (y / reference_depth))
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
