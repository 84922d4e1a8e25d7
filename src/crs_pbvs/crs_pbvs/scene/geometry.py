"""The 3D scene of a servo run as plain geometry in ``base_link`` (no rclpy, no messages).

Everything a viewer draws is a :class:`Primitive`: a named set of points in ``base_link`` (m) with a
drawing kind and an RGBA colour. The arm is the polyline through the DH frame origins ``T_base_i`` of
``crs_robot_sim.kinematics.link_frames`` (frames 0..5, so its end is the ``tool0`` origin); a camera
frustum is the pyramid from the optical centre to the image corners back-projected to ``depth`` m
(``X = (u - u0) Z / fx``, ``Y = (v - v0) Z / fy``, optical frame: z forward, x right, y down); a cube is
its 12 edges. ``crs_pbvs.scene.markers`` turns primitives into ``visualization_msgs/MarkerArray``,
``crs_pbvs.scene.figure`` into a matplotlib picture: one geometry for every viewer.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from crs_common.se3 import check_transform
from crs_common.validation import CrsValueError, FloatArray, as_float_array
from crs_robot_sim.kinematics import link_frames
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_EDGES, CUBE_POINTS, transform_points

Kind = Literal["line_strip", "line_list", "sphere_list"]
RGBA = tuple[float, float, float, float]

#: Colours (r, g, b, a in 0..1) of the scene's parts; the desired frustum is ghosted (low alpha).
COLOURS: dict[str, RGBA] = {
    "arm": (0.85, 0.55, 0.10, 1.0),
    "joints": (0.25, 0.25, 0.25, 1.0),
    "camera": (0.10, 0.45, 0.95, 1.0),
    "camera_desired": (0.10, 0.80, 0.30, 0.35),
    "cube_true": (0.55, 0.55, 0.55, 1.0),
    "cube_estimate": (0.95, 0.15, 0.15, 1.0),
    "camera_path": (0.10, 0.45, 0.95, 0.6),
}
FRUSTUM_DEPTH = 0.08  # m, how far the drawn frustum reaches in front of the optical centre


class SceneError(CrsValueError):
    """Invalid input to the scene geometry (wrong shapes, not a transform)."""


@dataclass(frozen=True)
class Primitive:
    """One drawable part: ``points`` (N,3) in base_link, m; ``line_list`` takes them in pairs."""

    name: str
    kind: Kind
    points: FloatArray
    colour: RGBA
    width: float = 0.005  # m, line width or sphere diameter


@dataclass
class SceneState:
    """What the scene shows at one instant; ``None`` parts are not drawn.

    ``q``: joint angles (5,) rad; ``T_tool0_camera``: the hand-eye transform; ``T_base_object``: the true
    object placement; ``T_base_cameradesired``: where the desired image was taken;
    ``T_base_object_estimate``: the estimated object pose in base_link (estimate ``T_camera_object``
    composed with the camera pose of the same image); ``camera_path``: camera origins so far (N,3).
    """

    q: FloatArray | None = None
    T_tool0_camera: FloatArray = field(default_factory=lambda: np.eye(4))
    T_base_object: FloatArray | None = None
    T_base_cameradesired: FloatArray | None = None
    T_base_object_estimate: FloatArray | None = None
    camera_path: FloatArray = field(default_factory=lambda: np.empty((0, 3)))


def arm_points(q: ArrayLike) -> FloatArray:
    """The DH frame origins (6,3) of ``T_base_i``, i = 0..5 (base to tool0), m."""
    return np.ascontiguousarray(link_frames(q)[:, :3, 3])


def frustum_segments(T_base_camera: ArrayLike, camera: PinholeCamera, depth: float = FRUSTUM_DEPTH) -> FloatArray:
    """The frustum as 8 segments (16,3) in base_link: 4 rays from the optical centre to the image corners at
    ``depth`` m, then the 4 sides of the image rectangle there."""
    T = check_transform(T_base_camera, "T_base_camera")
    if not depth > 0:
        raise SceneError(f"frustum depth: expected > 0 m, got {depth}")
    u0, v0 = camera.principal_point
    corners_px = np.array([[0.0, 0.0], [camera.width, 0.0], [camera.width, camera.height], [0.0, camera.height]])
    corners_c = np.column_stack([
        (corners_px[:, 0] - u0) * depth / camera.fx,
        (corners_px[:, 1] - v0) * depth / camera.fy,
        np.full(4, depth),
    ])
    corners = transform_points(T, corners_c)
    segments = np.empty((16, 3))
    segments[0:8:2] = T[:3, 3]  # the rays: origin, corner i
    segments[1:8:2] = corners
    segments[8::2] = corners  # the sides: corner i, corner i + 1
    segments[9::2] = corners[[1, 2, 3, 0]]
    return segments


def cube_segments(T_base_object: ArrayLike, object_points: ArrayLike = CUBE_POINTS) -> FloatArray:
    """The cube's 12 edges as segments (24,3) in base_link."""
    P = transform_points(check_transform(T_base_object, "T_base_object"), object_points)
    return np.asarray(P)[_EDGE_ENDS]


def scene_primitives(state: SceneState, camera: PinholeCamera | None = None) -> list[Primitive]:
    """Every drawable part of ``state`` (see :data:`COLOURS` for the names)."""
    cam = camera or PinholeCamera()
    T_tool0_camera = check_transform(state.T_tool0_camera, "T_tool0_camera")
    parts: list[Primitive] = []
    if state.q is not None:
        frames = link_frames(state.q)
        origins = np.ascontiguousarray(frames[:, :3, 3])
        parts.append(Primitive("arm", "line_strip", origins, COLOURS["arm"], 0.02))
        parts.append(Primitive("joints", "sphere_list", origins, COLOURS["joints"], 0.03))
        parts.append(Primitive("camera", "line_list", frustum_segments(frames[-1] @ T_tool0_camera, cam),
                               COLOURS["camera"], 0.003))
    if state.T_base_cameradesired is not None:
        desired = _kept(("camera_desired", cam), state.T_base_cameradesired, lambda T: frustum_segments(T, cam))
        parts.append(Primitive("camera_desired", "line_list", desired, COLOURS["camera_desired"], 0.003))
    if state.T_base_object is not None:
        parts.append(Primitive("cube_true", "line_list", _kept(("cube_true",), state.T_base_object, cube_segments),
                               COLOURS["cube_true"], 0.004))
    if state.T_base_object_estimate is not None:
        parts.append(Primitive("cube_estimate", "line_list", cube_segments(state.T_base_object_estimate),
                               COLOURS["cube_estimate"], 0.002))
    path = as_float_array(state.camera_path, (None, 3), "camera_path (N, 3), m", SceneError)
    if len(path) >= 2:
        parts.append(Primitive("camera_path", "line_strip", path, COLOURS["camera_path"], 0.002))
    return parts


_EDGE_ENDS = np.array([k for edge in CUBE_EDGES for k in edge])  # the ends of each edge in turn

#: segments of the parts drawn the same in every drawing of a run (the desired frustum, the true cube), by input
_KEPT: dict[tuple[object, ...], FloatArray] = {}
_KEPT_MAX = 64


def _kept(key: tuple[object, ...], T: ArrayLike, make: Callable[[ArrayLike], FloatArray]) -> FloatArray:
    """``make(T)``, kept (read-only) for a float64 (4, 4) ``T`` of the same bytes under the same ``key``: ``make``
    is a pure function of ``T`` (and of what ``key`` names), so the kept result is the one it would compute again.
    Any other ``T`` goes to ``make`` as it is (its checks and errors)."""
    if not (type(T) is np.ndarray and T.dtype == np.float64 and T.shape == (4, 4)):
        return make(T)
    k = (*key, T.tobytes())
    segments = _KEPT.get(k)
    if segments is None:
        segments = make(T)
        segments.setflags(write=False)
        if len(_KEPT) >= _KEPT_MAX:
            _KEPT.clear()
        _KEPT[k] = segments
    return segments


class CameraPath:
    """The camera origins so far, one kept every ``min_step`` m of motion, at most ``max_points`` (oldest
    dropped)."""

    def __init__(self, min_step: float = 0.001, max_points: int = 5000) -> None:
        if not min_step >= 0 or max_points < 2:
            raise SceneError(f"camera path: expected min_step >= 0 m and max_points >= 2, got {min_step}, {max_points}")
        self.min_step = float(min_step)
        self.max_points = int(max_points)
        self._buffer = np.empty((min(self.max_points, 256) * 2, 3))  # rows [start, end) are the path
        self._start = self._end = 0

    def add(self, position: ArrayLike) -> None:
        p = as_float_array(position, (3,), "camera position (3,), m", SceneError)
        if self._end > self._start and float(np.linalg.norm(p - self._buffer[self._end - 1])) < self.min_step:
            return
        if self._end == len(self._buffer):  # full: move the kept rows to the front, or grow
            kept = self._buffer[self._start : self._end]
            if len(kept) * 2 > len(self._buffer):
                self._buffer = np.empty((min(len(self._buffer) * 2, 2 * self.max_points + 2), 3))
            self._buffer[: len(kept)] = kept.copy()
            self._start, self._end = 0, len(kept)
        self._buffer[self._end] = p
        self._end += 1
        if self._end - self._start > self.max_points:
            self._start += 1

    @property
    def points(self) -> FloatArray:
        """The kept camera origins (N,3), oldest first (a copy)."""
        return self._buffer[self._start : self._end].copy()
