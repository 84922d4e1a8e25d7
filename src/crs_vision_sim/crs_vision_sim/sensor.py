"""Simulated image features: the object projected from a camera pose, with optional pixel noise.

This is the vision_sim node's core and what the ROS-free closed-loop check uses, so both see the same images.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from crs_common.se3 import check_transform
from crs_common.validation import FloatArray

from .camera import CameraError, PinholeCamera, ProjectionModel
from .object_model import CUBE_POINTS, transform_points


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
    if not (np.isfinite(pixel_noise) and pixel_noise >= 0):
        raise CameraError(f"pixel_noise: expected a finite standard deviation >= 0 px, got {pixel_noise}")
    P_c = transform_points(T, object_points)
    uv = camera.features(P_c, model=model, reference_depth=float(T[2, 3]))
    if pixel_noise > 0:
        if rng is None:
            raise CameraError("rng: expected a numpy Generator when pixel_noise > 0, got None")
        noise = rng.normal(0.0, pixel_noise, size=uv.shape)
        uv = uv + noise  # NaN rows stay NaN
    return uv
