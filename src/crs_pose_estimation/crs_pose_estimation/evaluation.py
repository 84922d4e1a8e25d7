"""Test scenes for the estimators: random poses in view and smooth trajectories.

Used by the benchmark (``scripts/bench_estimation.py``), the figures and the tests, so that all three
draw the same kind of scene (errors: :func:`crs_common.metrics.pose_error`). Poses are
``T_camera_object``; the camera is the paper's by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from crs_common.se3 import make_T, rotation_zyx
from crs_common.validation import FloatArray
from crs_vision_sim.camera import PinholeCamera
from crs_vision_sim.object_model import CUBE_POINTS

from .errors import EstimationError


def fully_visible(camera: PinholeCamera, T_camera_object: FloatArray, object_points: ArrayLike = CUBE_POINTS) -> bool:
    """True when every object point is in front of the camera and inside the image."""
    P = np.asarray(object_points, dtype=np.float64)
    return bool(camera.visible(P @ T_camera_object[:3, :3].T + T_camera_object[:3, 3]).all())


def random_pose(
    rng: np.random.Generator,
    camera: PinholeCamera,
    depth_range: tuple[float, float] = (0.3, 1.0),
    object_points: ArrayLike = CUBE_POINTS,
    max_tries: int = 1000,
) -> FloatArray:
    """A random ``T_camera_object``: uniform rotation, depth uniform in ``depth_range`` (m), the object's
    origin anywhere in the image such that every point is visible."""
    half_u = camera.width / 2 / camera.fx
    half_v = camera.height / 2 / camera.fy
    for _ in range(max_tries):
        z = rng.uniform(*depth_range)
        x = rng.uniform(-half_u, half_u) * z
        y = rng.uniform(-half_v, half_v) * z
        T = make_T(Rotation.random(random_state=rng).as_matrix(), np.array([x, y, z]), check=False)
        if fully_visible(camera, T, object_points):
            return T
    raise EstimationError(f"random_pose: no fully visible pose found in {max_tries} draws")


@dataclass(frozen=True)
class PoseTrajectory:
    """A smooth path of ``T_camera_object`` sampled at the camera's stamps."""

    stamps: FloatArray  # (K,) s
    poses: FloatArray  # (K,6) [x, y, z, phi, alpha, psi] m, rad (ZYX Euler angles of eq. (1))
    T_camera_object: FloatArray  # (K,4,4)


def sinusoidal_trajectory(
    centre: ArrayLike,
    amplitude: ArrayLike,
    frequency_hz: ArrayLike,
    phase: ArrayLike,
    duration: float = 6.0,
    rate_hz: float = 30.0,
) -> PoseTrajectory:
    """``pose(t) = centre + amplitude * sin(2 pi f t + phase)`` per component of [x y z phi alpha psi]."""
    c, a, f, p = (np.asarray(v, dtype=np.float64).reshape(6) for v in (centre, amplitude, frequency_hz, phase))
    stamps = np.arange(round(duration * rate_hz)) / rate_hz
    poses = c + a * np.sin(2.0 * np.pi * f * stamps[:, None] + p)
    Ts = np.stack([make_T(rotation_zyx(*w[3:]), w[:3], check=False) for w in poses])
    return PoseTrajectory(stamps, poses, Ts)


def random_smooth_trajectory(
    rng: np.random.Generator,
    camera: PinholeCamera,
    duration: float = 6.0,
    rate_hz: float = 30.0,
    object_points: ArrayLike = CUBE_POINTS,
    max_tries: int = 1000,
) -> PoseTrajectory:
    """A random sinusoidal path that keeps the whole object in view.

    Centre: depth 0.4-0.8 m, the origin within the middle of the image, ZYX angles with |alpha| <= 0.8
    rad (away from gimbal lock). Amplitudes up to 0.05 m laterally, 0.1 m in depth and 0.3 rad; frequencies
    0.05-0.2 Hz (periods 5-20 s), so speeds stay below ~0.13 m/s and ~0.4 rad/s, as in a servo run.
    """
    for _ in range(max_tries):
        z = rng.uniform(0.4, 0.8)
        centre = np.array(
            [
                rng.uniform(-0.25, 0.25) * z,
                rng.uniform(-0.2, 0.2) * z,
                z,
                rng.uniform(-math.pi, math.pi),
                rng.uniform(-0.8, 0.8),
                rng.uniform(-math.pi, math.pi),
            ]
        )
        amp = rng.uniform(0.0, 1.0, 6) * np.array([0.05, 0.05, 0.1, 0.3, 0.3, 0.3])
        freq = rng.uniform(0.05, 0.2, 6)
        phase = rng.uniform(0, 2 * math.pi, 6)
        traj = sinusoidal_trajectory(centre, amp, freq, phase, duration, rate_hz)
        if all(fully_visible(camera, T, object_points) for T in traj.T_camera_object):
            return traj
    raise EstimationError(f"random_smooth_trajectory: no fully visible path found in {max_tries} draws")

