"""The known object: the cube of side 0.1 m centred on its frame (DESIGN.md section 2).

The paper's table is garbled (-0.5 for -0.05, a repeated vertex); these are the 8 vertices
``(+-0.05, +-0.05, +-0.05)`` m in the order (-,-,-) (-,+,-) (+,+,-) (+,-,-) (-,-,+) (-,+,+) (+,+,+) (+,-,+).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from crs_common.se3 import check_transform
from crs_common.validation import FloatArray, as_float_array

from .camera import CameraError

CUBE_SIDE = 0.1  # m
#: The default placement T_base_object [x y z (m), phi alpha psi (rad, ZYX Euler)] (DESIGN.md section 9).
DEFAULT_OBJECT_POSE = (-0.27, -0.01, 0.28, 0.0, 0.0, 0.0)

_SIGNS = np.array(
    [[-1, -1, -1], [-1, 1, -1], [1, 1, -1], [1, -1, -1], [-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1]],
    dtype=np.float64,
)
#: The object's vertices in the object frame (8,3), metres.
CUBE_POINTS: FloatArray = _SIGNS * (CUBE_SIDE / 2)
CUBE_POINTS.setflags(write=False)
#: The cube's 12 edges as index pairs into :data:`CUBE_POINTS` (bottom face, top face, verticals).
CUBE_EDGES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7),
)  # fmt: skip


def transform_points(T_a_b: ArrayLike, points_b: ArrayLike) -> FloatArray:
    """Points (N,3) given in frame b, expressed in frame a: ``P_a = R_a_b P_b + t_a_b`` (eq. (1))."""
    T = check_transform(T_a_b, "T_a_b")
    P = as_float_array(points_b, (None, 3), "points (N, 3), m", CameraError)
    return np.asarray(P @ T[:3, :3].T + T[:3, 3], dtype=np.float64)
