"""Pinhole camera of the paper: perspective projection (eq. (2)) and scaled orthographic projection (eq. (3)).

Points are given in ``camera_optical_frame`` (z forward, x right, y down), metres; image points are
pixels ``(u, v)`` with the principal point included, ``u`` along the image width.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crs_common.validation import CrsValueError, FloatArray, as_float_array

ProjectionModel = Literal["perspective", "scaled_orthographic"]
PROJECTION_MODELS: tuple[str, ...] = ("perspective", "scaled_orthographic")


class CameraError(CrsValueError):
    """Invalid camera parameters or points (wrong shape, NaN, behind the camera)."""


@dataclass(frozen=True)
class CameraInfoFields:
    """The ``sensor_msgs/CameraInfo`` fields of a camera, as plain arrays (row-major, as the message)."""

    width: int
    height: int
    distortion_model: str
    d: FloatArray  # (5,) plumb_bob, all zero
    k: FloatArray  # (9,)
    r: FloatArray  # (9,) identity (monocular)
    p: FloatArray  # (12,) [K | 0]


@dataclass(frozen=True)
class PinholeCamera:
    """The paper's camera by default: f = 6 mm, pixels 10 um square, 1280 x 1024, principal point (640, 512).

    ``fx = f / pixel_size_x`` and ``fy = f / pixel_size_y`` in pixels (600 px for the defaults).
    """

    focal_length: float = 0.006  # m
    pixel_size: tuple[float, float] = (1e-5, 1e-5)  # m per pixel in x and y
    resolution: tuple[int, int] = (1280, 1024)  # width, height in pixels
    principal_point: tuple[float, float] = (640.0, 512.0)  # (u0, v0) px
    min_depth: float = 1e-6  # m; points at z below this are "behind the camera"

    def __post_init__(self) -> None:
        values = [self.focal_length, *self.pixel_size, *self.resolution, *self.principal_point, self.min_depth]
        if len(self.pixel_size) != 2 or len(self.resolution) != 2 or len(self.principal_point) != 2:
            raise CameraError(
                "pixel_size, resolution and principal_point: expected 2 values each, got "
                f"{len(self.pixel_size)}, {len(self.resolution)}, {len(self.principal_point)}"
            )
        if not all(np.isfinite(v) for v in values):
            raise CameraError(f"camera parameters: expected finite values, got {values}")
        if self.focal_length <= 0 or min(self.pixel_size) <= 0 or min(self.resolution) <= 0:
            raise CameraError(
                "camera parameters: expected focal_length, pixel_size and resolution > 0, got "
                f"{self.focal_length}, {self.pixel_size}, {self.resolution}"
            )

    @property
    def fx(self) -> float:
        """Focal length in pixels along u."""
        return self.focal_length / self.pixel_size[0]

    @property
    def fy(self) -> float:
        """Focal length in pixels along v."""
        return self.focal_length / self.pixel_size[1]

    @property
    def width(self) -> int:
        return int(self.resolution[0])

    @property
    def height(self) -> int:
        return int(self.resolution[1])

    @property
    def K(self) -> FloatArray:
        """Intrinsic matrix (3,3), pixels."""
        u0, v0 = self.principal_point
        return np.array([[self.fx, 0.0, u0], [0.0, self.fy, v0], [0.0, 0.0, 1.0]])

    # -- projection -------------------------------------------------------------------------------

    def _points(self, points_c: ArrayLike) -> FloatArray:
        return as_float_array(points_c, (None, 3), "points in the camera frame (N, 3), m", CameraError)

    def _require_in_front(self, P: FloatArray, depth: FloatArray) -> None:
        behind = np.flatnonzero(depth < self.min_depth)
        if behind.size:
            raise CameraError(
                f"points in the camera frame: expected z >= {self.min_depth} m (in front of the camera), "
                f"got z = {depth[behind[:4]].tolist()} for point(s) {behind[:4].tolist()}"
            )

    def project(self, points_c: ArrayLike) -> FloatArray:
        """Perspective projection of eq. (2): ``u = u0 + fx X/Z``, ``v = v0 + fy Y/Z`` (N,2) px.

        Raises :class:`CameraError` for a point behind the camera; use :meth:`features` for a masked
        projection of a scene in which some points may not be visible.
        """
        P = self._points(points_c)
        self._require_in_front(P, P[:, 2])
        return self._pixels(P[:, :2] / P[:, 2:3])

    def project_sop(self, points_c: ArrayLike, reference_depth: float | None = None) -> FloatArray:
        """Scaled orthographic projection of eq. (3) with one reference depth for all points.

        ``u = u0 + fx X / Z_ref``, ``v = v0 + fy Y / Z_ref``; ``Z_ref`` defaults to the mean depth of the
        points (the object's centroid depth). The vision node passes the depth of the object origin.
        """
        P = self._points(points_c)
        z_ref = float(np.mean(P[:, 2])) if reference_depth is None else float(reference_depth)
        if not np.isfinite(z_ref) or z_ref < self.min_depth:
            raise CameraError(f"reference depth: expected a finite depth >= {self.min_depth} m, got {z_ref}")
        return self._pixels(P[:, :2] / z_ref)

    def _pixels(self, xy_normalised: FloatArray) -> FloatArray:
        u0, v0 = self.principal_point
        return np.column_stack([u0 + self.fx * xy_normalised[:, 0], v0 + self.fy * xy_normalised[:, 1]])

    def in_image(self, uv: ArrayLike) -> NDArray[np.bool_]:
        """Mask (N,) of pixel coordinates inside the image, ``0 <= u < width`` and ``0 <= v < height``."""
        px = as_float_array(uv, (None, 2), "image points (N, 2), px", CameraError, allow_nan=True)
        with np.errstate(invalid="ignore"):
            return np.asarray((px[:, 0] >= 0) & (px[:, 0] < self.width) & (px[:, 1] >= 0) & (px[:, 1] < self.height))

    def visible(self, points_c: ArrayLike) -> NDArray[np.bool_]:
        """Mask (N,) of points in front of the camera whose perspective image falls inside the image."""
        P = self._points(points_c)
        front = P[:, 2] >= self.min_depth
        uv = np.full((len(P), 2), np.nan)
        uv[front] = self._pixels(P[front, :2] / P[front, 2:3])
        return np.asarray(front & self.in_image(uv))

    def features(
        self,
        points_c: ArrayLike,
        model: ProjectionModel = "perspective",
        reference_depth: float | None = None,
    ) -> FloatArray:
        """Image features (N,2) px of a scene, NaN rows for points not visible (behind or outside).

        ``model`` picks eq. (2) or eq. (3); visibility is always decided by the perspective image (a
        point behind the camera is never seen, whatever the model).
        """
        if model not in PROJECTION_MODELS:
            raise CameraError(f"projection model: expected one of {PROJECTION_MODELS}, got {model!r}")
        P = self._points(points_c)
        mask = self.visible(P)
        out = np.full((len(P), 2), np.nan)
        if model == "perspective":
            out[mask] = self._pixels(P[mask, :2] / P[mask, 2:3])
        else:
            z_ref = float(np.mean(P[:, 2])) if reference_depth is None else float(reference_depth)
            if z_ref >= self.min_depth:
                out[mask] = self.project_sop(P[mask], z_ref)
            else:
                out[:] = np.nan
        return out

    def normalise(self, uv: ArrayLike) -> FloatArray:
        """Pixels to normalised image coordinates ``((u - u0)/fx, (v - v0)/fy)``; NaN rows stay NaN."""
        px = as_float_array(uv, (None, 2), "image points (N, 2), px", CameraError, allow_nan=True)
        u0, v0 = self.principal_point
        return np.column_stack([(px[:, 0] - u0) / self.fx, (px[:, 1] - v0) / self.fy])

    # -- ROS message fields -----------------------------------------------------------------------

    def camera_info(self) -> CameraInfoFields:
        """The ``sensor_msgs/CameraInfo`` fields: K, P = [K | 0], R = I, plumb_bob with zero distortion."""
        K = self.K
        return CameraInfoFields(
            width=self.width,
            height=self.height,
            distortion_model="plumb_bob",
            d=np.zeros(5),
            k=K.reshape(-1).copy(),
            r=np.eye(3).reshape(-1),
            p=np.hstack([K, np.zeros((3, 1))]).reshape(-1),
        )

    @classmethod
    def from_camera_info(cls, k: ArrayLike, width: int, height: int, focal_length: float = 0.006) -> PinholeCamera:
        """A camera with the intrinsics of a CameraInfo ``k`` (9,): pixel sizes follow from f / fx."""
        Km = as_float_array(k, (9,), "CameraInfo k (9,)", CameraError).reshape(3, 3)
        if Km[0, 0] <= 0 or Km[1, 1] <= 0:
            raise CameraError(f"CameraInfo k: expected fx, fy > 0, got {Km[0, 0]}, {Km[1, 1]}")
        return cls(
            focal_length=focal_length,
            pixel_size=(focal_length / Km[0, 0], focal_length / Km[1, 1]),
            resolution=(int(width), int(height)),
            principal_point=(float(Km[0, 2]), float(Km[1, 2])),
        )
