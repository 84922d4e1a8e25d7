"""The rendered camera view: cube edges, current and desired features and their traces (OpenCV, no rclpy).

The cube is projected with :meth:`PinholeCamera.project`, the perspective of eq. (2) that the vision node
uses (``u = u0 + fx X/Z``, ``v = v0 + fy Y/Z``; OpenCV's pixel convention: integer coordinates are pixel
centres). Features are drawn where they were published (noise included): current ones as filled dots,
desired ones as rings, each point's path so far as a thin polyline. ``scale`` shrinks the image (0.5: a
1280 x 1024 camera gives 640 x 512), which keeps JPEG encoding and bags small. Drawing is sub-pixel
(``cv2`` ``shift``), so a dot's centroid is the feature to a small fraction of a pixel.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Literal

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from crs_common.se3 import check_transform
from crs_common.validation import FloatArray, as_float_array

from .camera import CameraError, PinholeCamera
from .object_model import CUBE_EDGES, CUBE_POINTS, transform_points

ImageFormat = Literal["jpeg", "png"]
IMAGE_FORMATS: tuple[str, ...] = ("jpeg", "png")
_SHIFT = 4  # fractional bits of cv2 drawing coordinates
_ONE = 1 << _SHIFT
# BGR colours
BACKGROUND = (40, 40, 40)
EDGE_COLOUR = (230, 230, 230)
CURRENT_COLOUR = (40, 40, 240)
DESIRED_COLOUR = (60, 220, 60)
TRACE_COLOUR = (60, 160, 240)
DOT_RADIUS = 5.0  # px of the output image


class RenderError(CameraError):
    """Invalid input to the renderer (shapes, scale, image format)."""


class FeatureTraces:
    """The last ``max_frames`` feature sets (N,2) px, NaN rows kept (a point out of view breaks its trace)."""

    def __init__(self, max_frames: int = 300) -> None:
        if max_frames < 1:
            raise RenderError(f"trace length: expected >= 1 frame, got {max_frames}")
        self._frames: deque[FloatArray] = deque(maxlen=int(max_frames))

    def add(self, uv: ArrayLike) -> None:
        self._frames.append(as_float_array(uv, (None, 2), "features (N, 2), px", RenderError, allow_nan=True))

    @property
    def frames(self) -> list[FloatArray]:
        return list(self._frames)


def _fixed(uv: FloatArray, scale: float) -> NDArray[np.int32]:
    return np.round(uv * scale * _ONE).astype(np.int32)


def render_view(
    camera: PinholeCamera,
    T_camera_object: ArrayLike | None,
    features: ArrayLike | None = None,
    desired: ArrayLike | None = None,
    traces: Sequence[ArrayLike] = (),
    *,
    object_points: ArrayLike = CUBE_POINTS,
    edges: Sequence[tuple[int, int]] = CUBE_EDGES,
    scale: float = 0.5,
) -> NDArray[np.uint8]:
    """The camera image (H*scale, W*scale, 3) BGR uint8.

    ``T_camera_object``: the true pose (cube edges; None: none drawn); ``features``/``desired``: (N,2) px
    with NaN rows for points not seen; ``traces``: earlier feature sets, oldest first.
    """
    if not (np.isfinite(scale) and 0 < scale <= 4):
        raise RenderError(f"scale: expected 0 < scale <= 4, got {scale}")
    width, height = round(camera.width * scale), round(camera.height * scale)
    image = np.empty((height, width, 3), np.uint8)
    image[:] = BACKGROUND
    if T_camera_object is not None:
        P_c = transform_points(check_transform(T_camera_object, "T_camera_object"), object_points)
        front = P_c[:, 2] >= camera.min_depth
        uv = np.full((len(P_c), 2), np.nan)
        if front.any():
            uv[front] = camera.project(P_c[front])
        for a, b in edges:
            if front[a] and front[b]:
                pa, pb = _fixed(uv[[a, b]], scale)
                cv2.line(image, tuple(int(v) for v in pa), tuple(int(v) for v in pb), EDGE_COLOUR, 1, cv2.LINE_AA,
                         _SHIFT)
    history = [as_float_array(t, (None, 2), "trace (N, 2), px", RenderError, allow_nan=True) for t in traces]
    if len(history) >= 2:
        stack = np.stack(history)  # (frames, N, 2)
        for j in range(stack.shape[1]):
            track = stack[:, j]
            ok = ~np.isnan(track[:, 0])
            # split at the gaps so that a point out of view is not joined across them
            for run in np.split(np.arange(len(track)), np.flatnonzero(np.diff(ok.astype(int)) != 0) + 1):
                if ok[run[0]] and len(run) >= 2:
                    cv2.polylines(image, [_fixed(track[run], scale)], False, TRACE_COLOUR, 1, cv2.LINE_AA, _SHIFT)
    r = round(DOT_RADIUS * _ONE)
    if desired is not None:
        d = as_float_array(desired, (None, 2), "desired features (N, 2), px", RenderError, allow_nan=True)
        for p in _fixed(d[~np.isnan(d[:, 0])], scale):
            cv2.circle(image, (int(p[0]), int(p[1])), r + _ONE, DESIRED_COLOUR, 2, cv2.LINE_AA, _SHIFT)
    if features is not None:
        f = as_float_array(features, (None, 2), "features (N, 2), px", RenderError, allow_nan=True)
        for p in _fixed(f[~np.isnan(f[:, 0])], scale):
            cv2.circle(image, (int(p[0]), int(p[1])), r, CURRENT_COLOUR, -1, cv2.LINE_AA, _SHIFT)
    return image


def encode_image(image: NDArray[np.uint8], image_format: str = "jpeg", jpeg_quality: int = 85) -> bytes:
    """The image compressed as ``jpeg`` or ``png`` (the ``sensor_msgs/CompressedImage`` ``data``)."""
    if image_format not in IMAGE_FORMATS:
        raise RenderError(f"image format: expected one of {', '.join(IMAGE_FORMATS)}, got {image_format!r}")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)] if image_format == "jpeg" else []
    ok, buffer = cv2.imencode(".jpg" if image_format == "jpeg" else ".png", image, params)
    if not ok:
        raise RenderError(f"cv2.imencode failed for a {image.shape} image as {image_format}")
    return buffer.tobytes()
